"""A whole run on this machine, as ``reform run`` starts it: the session, progress on stderr, the summary.

Ctrl-C (or SIGTERM) stops every child and still leaves a readable recording; a second Ctrl-C stops waiting.
"""

from __future__ import annotations

import json
import signal
import sys

from reformation.runtime.session import RunConfig, RunSession


def run_here(cfg: RunConfig, *, title: str, targets: int, radius_m: float, foxglove_port: int | None = None,
             json_out: bool = False) -> int:
    """Run ``cfg`` to its end and print its summary (JSON with ``json_out``); the run's exit status.
    ``title`` names the run on its first line; ``targets``: the scenario's target count (progress);
    ``radius_m``: its robots' radius, to judge contacts should the run end before its setup is recorded."""
    from reformation.analysis.summary import format_summary, summarize
    from reformation.runtime.foxglove_bridge import start_in_run

    run_id = cfg.run_id
    progress = Progress(sys.stderr, targets)
    session = RunSession(cfg, progress)
    interrupts = 0

    def on_sigint(signum, _frame):
        nonlocal interrupts
        interrupts += 1
        session.stop.set()
        if interrupts > 1:
            raise KeyboardInterrupt

    previous = signal.signal(signal.SIGINT, on_sigint)
    signal.signal(signal.SIGTERM, on_sigint)
    print(f"reform run {run_id}: {title}; recording {cfg.mcap_path}; bus {session.endpoint}", file=sys.stderr)
    outcome = None
    failed: list = []
    tui = None
    try:
        session.start()
        say_how_to_attach(session)
        if cfg.tui:
            tui = start_tui(session)
            progress.quiet = tui is not None
        if foxglove_port is not None:
            start_in_run(session, foxglove_port)
        outcome = session.follow()
        failed = session.failed_children() if outcome.exit_code not in (0, 130) else []
    finally:
        progress.end()
        if tui is not None and outcome is not None and outcome.exit_code != 130:
            print("run finished; quit the dashboard to see the summary", file=sys.stderr)
            try:
                tui.proc.wait()
            except KeyboardInterrupt:
                pass
        session.finish()
        signal.signal(signal.SIGINT, previous)
    for _name, _code, line in failed[:5]:
        print(f"reform run {run_id}: {line}", file=sys.stderr)
    if len(failed) > 5:
        print(f"reform run {run_id}: {len(failed) - 5} more children failed (logs in {session.procs.log_dir})",
              file=sys.stderr)
    if outcome.phase not in ("complete", "failed"):
        print(f"reform run {run_id}: {outcome.phase}: {outcome.detail}", file=sys.stderr)
    elif outcome.phase == "failed":
        print(f"reform run {run_id}: FAILED: {outcome.detail}", file=sys.stderr)
    if not cfg.mcap_path.exists():
        print(f"reform run {run_id}: no recording was written", file=sys.stderr)
        return outcome.exit_code or 1
    summary = summarize(cfg.mcap_path, radius_m=radius_m)
    summary["outcome"] = outcome.phase
    summary["detail"] = outcome.detail
    if json_out:
        print(json.dumps(summary))
    else:
        print(f"reform run {run_id}: {outcome.phase}\n{format_summary(summary)}")
    return outcome.exit_code


class Progress:
    """One status line on stderr: rewritten in place on a terminal, every few seconds otherwise."""

    def __init__(self, stream, total_targets: int):
        self.stream = stream
        self.tty = stream.isatty()
        self.total = total_targets
        self.last_line = 0.0
        self.last_phase = None
        self.quiet = False

    def __call__(self, st) -> None:
        import time

        if self.quiet:
            return
        now = time.monotonic()
        lost = f"  lost {st.lost}" if st.lost else ""
        if st.real_time_factor < 1.0:
            lost += f"  real-time factor {st.real_time_factor:.2f} (machine behind)"
        line = (f"[{st.phase.value:<11}] t = {st.t:7.1f} s  arrived {st.arrived}/{self.total}  "
                f"assigned {st.assigned}  robots {st.robots_known}/{st.robots_total}{lost}")
        if st.detail and st.phase.value not in ("executing",):
            line += f"  {st.detail}"
        if self.tty:
            self.stream.write("\r" + line[:150].ljust(150))
            self.stream.flush()
        elif st.phase != self.last_phase or now - self.last_line >= 2.0:
            self.stream.write(line + "\n")
            self.stream.flush()
            self.last_line = now
        self.last_phase = st.phase

    def end(self) -> None:
        if self.tty and self.last_phase is not None:
            self.stream.write("\n")
            self.stream.flush()


def say_how_to_attach(session) -> None:
    """Where the dashboard's credentials are, when the bus is secured."""
    import sys

    run_id = session.cfg.run_id
    if session.security is not None:
        print(f"reform run {run_id}: bus secured (per-run passwords, access control); dashboard: "
              f"reform tui --zenoh-config {session.security.config('observer')}", file=sys.stderr)
    elif not session.cfg.connect:
        print(f"reform run {run_id}: bus NOT secured (--insecure): any local process may join", file=sys.stderr)
    else:
        print(f"reform run {run_id}: joined {', '.join(session.cfg.connect)}: that router's own config decides "
              "who may join and publish", file=sys.stderr)


def start_tui(session):
    """The dashboard: ``reform tui --run ID --connect EP`` in the foreground."""
    return session.procs.start("tui", ["tui", "--run", session.cfg.run_id, *session.client_args()],
                               foreground=True)
