"""What a process that watches a run (the dashboard, the Foxglove bridge) needs: its bus and its run."""

from __future__ import annotations


def watcher_config(args):
    """The bus config of a watcher: the bus options given, or with none at all the router ``reform run``
    starts on the well-known loopback port."""
    from reformation.protocol.bus import BusConfig, bus_config_from_args
    from reformation.protocol.endpoints import DEFAULT_PORT, default_endpoint, port_is_free
    from reformation.protocol.errors import BusError

    cfg = bus_config_from_args(args)
    if not (cfg.connect or cfg.listen or cfg.config_file or args.mode):
        if port_is_free(DEFAULT_PORT):
            raise BusError(f"no router on {default_endpoint()} (is `reform run` running?); "
                           "give --connect ENDPOINT, as `reform run` prints it")
        cfg = BusConfig(mode="client", connect=(default_endpoint(),))
    return cfg


def pick_run(cfg, run: str | None, wait_s: float) -> str:
    """``run``, or the only run seen on the bus within ``wait_s`` wall seconds; BusError if none or several."""
    from reformation.protocol.errors import BusError
    from reformation.tui.sources import discover_runs

    if run is not None:
        return run
    runs = discover_runs(cfg, wait_s=wait_s)
    if not runs:
        hint = (f"; looked on {', '.join(cfg.connect)}: give --connect ENDPOINT (`reform run` prints its bus"
                " endpoint)" if cfg.connect else "; give --run and --connect")
        raise BusError(f"no run seen on the bus within {wait_s:g} s{hint}")
    if len(runs) > 1:
        raise BusError(f"several runs on the bus: {', '.join(runs)}; pick one with --run")
    return runs[0]
