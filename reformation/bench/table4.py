"""``reform bench table4``: the paper's Table 4 reproduced in one run.

Nine rows: the built-ins paper-1, paper-2, paper-3 in Table 1's three sizes.
Each row plans with the paper's method (experimental group, E), its control
group (C) and the optimal method, through ``coordinator.planning.pipeline.plan``
(which times ``planning_seconds`` and validates every plan), and reports
T_E, T_C, eta_T = (1 - T_E / T_C) * 100, L_E, L_C, mu_L = (L_E / L_C - 1) * 100
(eq. 18-19; L is the mean path length), the optimal method's T and L, and the
paper's published figures beside them. Markdown goes to stdout, a progress bar
to stderr; ``--csv`` / ``--json`` write the rows to files.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

SIZES = ((26, 29), (36, 39), (46, 50))
LAYOUTS = (1, 2, 3)

# Table 4 of the paper: (scenario, n_z targets, n_d robots) -> T_E s, T_C s, eta_T %, L_E m, L_C m, mu_L %
PAPER_TABLE4: dict[tuple[int, int, int], tuple[float, float, float, float, float, float]] = {
    (1, 26, 29): (157.87, 10411.32, 98.48, 82.02, 76.76, 6.86),
    (1, 36, 39): (146.22, 18084.22, 99.19, 53.99, 48.46, 11.41),
    (1, 46, 50): (180.62, 48507.11, 99.63, 72.12, 71.83, 0.41),
    (2, 26, 29): (99.27, 10883.12, 99.09, 48.42, 44.42, 8.99),
    (2, 36, 39): (89.16, 17526.31, 99.49, 38.17, 32.93, 15.91),
    (2, 46, 50): (141.45, 30387.53, 99.53, 37.98, 36.47, 4.16),
    (3, 26, 29): (100.32, 7728.40, 98.70, 43.12, 39.64, 8.79),
    (3, 36, 39): (134.15, 16490.06, 99.19, 49.82, 48.22, 3.34),
    (3, 46, 50): (146.56, 24878.76, 99.41, 51.60, 50.76, 1.66),
}
PAPER_FIELDS = ("T_E", "T_C", "eta_T", "L_E", "L_C", "mu_L")

# --quick: a smoke run (3 populations x 20 individuals x 50 generations; 5 iterations x 20 ants)
QUICK_PARAMS = {"ga": {"populations": 3, "individuals": 20, "generations": 50},
                "aco": {"iterations": 5, "ants": 20}}

COLUMNS = ("scenario", "n_z", "n_d", "T_E", "T_C", "eta_T", "L_E", "L_C", "mu_L", "T_opt", "L_opt",
           "curved_E", "curved_C", "paper_T_E", "paper_T_C", "paper_eta_T", "paper_L_E", "paper_L_C",
           "paper_mu_L")


def configure(parser: argparse.ArgumentParser) -> None:
    parser.description = ("The paper's Table 4 in one run: paper method (E) vs control group (C) vs optimal "
                          "on paper-1..3 in the sizes 26x29, 36x39, 46x50, beside the published figures.")
    parser.add_argument("--quick", action="store_true",
                        help="shrink the GA and ant colony parameters for a smoke run")
    parser.add_argument("--seed", type=int, default=0, help="seed of the paper and control methods (default 0)")
    parser.add_argument("--csv-out", metavar="FILE", help="also write the rows as CSV to FILE")
    parser.add_argument("--json-out", metavar="FILE", help="also write the rows and parameters as JSON to FILE")
    parser.add_argument("--only", action="append", default=[], metavar="NAME",
                        help="run only this row, e.g. paper-2:36x39 (repeatable)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")


def row_names(only: list[str]) -> list[tuple[int, int, int, str]]:
    from reformation.protocol.errors import ScenarioError

    rows = [(k, t, r, f"paper-{k}:{t}x{r}") for k in LAYOUTS for t, r in SIZES]
    if not only:
        return rows
    wanted = {name.strip() for name in only}
    unknown = sorted(wanted - {name for *_, name in rows})
    if unknown:
        raise ScenarioError("--only", unknown[0], "not a Table 4 row; rows are paper-K:TxR with K in 1..3 "
                            "and TxR in 26x29, 36x39, 46x50")
    return [row for row in rows if row[3] in wanted]


def measure_row(layout: int, n_z: int, n_d: int, name: str, seed: int, params: dict | None, step) -> dict:
    """Plan one row with the three methods; ``step(label)`` is called before each."""
    from reformation.coordinator.planning.pipeline import plan
    from reformation.coordinator.planning.types import Method
    from reformation.coordinator.scenario import load_scenario

    problem = load_scenario(name).problem()
    step(f"{name} paper")
    paper = plan(problem, Method.PAPER, seed=seed, params=params)
    step(f"{name} control")
    control = plan(problem, Method.CONTROL, seed=seed, params=params)
    step(f"{name} optimal")
    optimal = plan(problem, Method.OPTIMAL)
    t_e, t_c = paper.planning_seconds, control.planning_seconds
    l_e, l_c = paper.mean_length, control.mean_length
    published = dict(zip(PAPER_FIELDS, PAPER_TABLE4[(layout, n_z, n_d)]))
    row = {
        "scenario": name, "n_z": n_z, "n_d": n_d,
        "T_E": t_e, "T_C": t_c, "eta_T": (1.0 - t_e / t_c) * 100.0,
        "L_E": l_e, "L_C": l_c, "mu_L": (l_e / l_c - 1.0) * 100.0,
        "T_opt": optimal.planning_seconds, "L_opt": optimal.mean_length,
        "curved_E": sum(a.curved for a in paper.assignment),
        "curved_C": sum(a.curved for a in control.assignment),
    }
    row.update({f"paper_{k}": v for k, v in published.items()})
    return row


class _Bar:
    """A one-line progress bar on stderr, weighted by each step's expected work."""

    def __init__(self, total: float, enabled: bool):
        self.total, self.done, self.enabled = total, 0.0, enabled
        self.started = time.perf_counter()
        self.weight = 0.0

    def step(self, label: str, weight: float) -> None:
        self.done += self.weight
        self.weight = weight
        self._draw(label)

    def finish(self) -> None:
        self.done = self.total
        self._draw("done")
        if self.enabled:
            sys.stderr.write("\n")
            sys.stderr.flush()

    def _draw(self, label: str) -> None:
        if not self.enabled:
            return
        frac = min(self.done / self.total, 1.0) if self.total else 1.0
        width = 30
        fill = int(round(frac * width))
        elapsed = time.perf_counter() - self.started
        sys.stderr.write(f"\r[{'#' * fill}{'.' * (width - fill)}] {frac * 100:5.1f}%  "
                         f"{elapsed:6.1f} s  {label:<28}")
        sys.stderr.flush()


def markdown(rows: list[dict], quick: bool, seed: int) -> str:
    head = ("| scenario | n_z x n_d | T_E (s) | T_C (s) | eta_T (%) | L_E (m) | L_C (m) | mu_L (%) "
            "| T_opt (s) | L_opt (m) | curved E/C | paper eta_T (%) | paper mu_L (%) |")
    lines = [f"Table 4 reproduced ({'--quick parameters' if quick else 'Table 2/3 defaults'}, seed {seed})", "",
             head, "|" + "---|" * (head.count("|") - 1)]
    for r in rows:
        lines.append(
            f"| {r['scenario'].split(':')[0]} | {r['n_z']} x {r['n_d']} | {r['T_E']:.3f} | {r['T_C']:.2f} "
            f"| {r['eta_T']:.2f} | {r['L_E']:.2f} | {r['L_C']:.2f} | {r['mu_L']:.2f} | {r['T_opt']:.4f} "
            f"| {r['L_opt']:.2f} | {r['curved_E']}/{r['curved_C']} | {r['paper_eta_T']:.2f} "
            f"| {r['paper_mu_L']:.2f} |")
    if rows:
        etas, mus = [r["eta_T"] for r in rows], [r["mu_L"] for r in rows]
        ok = sum(r["L_opt"] <= r["L_C"] + 1e-9 for r in rows)
        lines += ["",
                  f"eta_T {min(etas):.2f} .. {max(etas):.2f} %  (paper 98.48 .. 99.63 %);  "
                  f"mu_L {min(mus):.2f} .. {max(mus):.2f} %  (paper 0.41 .. 15.91 %)",
                  f"optimal mean length <= control's on {ok} of {len(rows)} rows; "
                  f"optimal vs paper method: {sum(r['L_opt'] <= r['L_E'] + 1e-9 for r in rows)} of {len(rows)}",
                  "T: wall seconds on this machine (planning only). eta_T follows the ratio of one colony "
                  "to one GA run: the paper's MATLAB colony took about (T_C - T_E) / (n_z n_d) = 10-21 s "
                  "a pair, the compiled one here a few milliseconds."]
    lines += ["", "Published (paper Table 4, MATLAB R2022a on an i7-7700HQ)", "",
              "| scenario | n_z x n_d | T_E (s) | T_C (s) | eta_T (%) | L_E (m) | L_C (m) | mu_L (%) |",
              "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['scenario'].split(':')[0]} | {r['n_z']} x {r['n_d']} | {r['paper_T_E']:.2f} "
                     f"| {r['paper_T_C']:.2f} | {r['paper_eta_T']:.2f} | {r['paper_L_E']:.2f} "
                     f"| {r['paper_L_C']:.2f} | {r['paper_mu_L']:.2f} |")
    return "\n".join(lines)


def _write_csv(path: str, rows: list[dict]) -> None:
    import csv

    with open(path, "w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=COLUMNS)
        writer.writeheader()
        writer.writerows(rows)


def run(args: argparse.Namespace) -> int:
    from reformation.coordinator.planning.paper import resolve_params, warm_up

    rows_wanted = row_names(args.only)
    warm_up()        # numba kernels load before the clock starts (compiled once, cached on disk)
    params = QUICK_PARAMS if args.quick else None
    # weights: the control group's pairs dominate; paper and optimal are small beside it
    work = [(name, t * r) for _, t, r, name in rows_wanted]
    bar = _Bar(sum(w + 2.0 for _, w in work), enabled=not args.no_progress)
    rows = []
    for (layout, n_z, n_d, name), (_, pairs) in zip(rows_wanted, work):
        weights = iter((1.0, float(pairs), 1.0))
        rows.append(measure_row(layout, n_z, n_d, name, args.seed, params,
                                lambda label, weights=weights: bar.step(label, next(weights))))
    bar.finish()
    try:
        print(markdown(rows, args.quick, args.seed), flush=True)
    except BrokenPipeError:                     # e.g. ``reform bench table4 | head``
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    try:
        if args.csv_out:
            _write_csv(args.csv_out, rows)
        if args.json_out:
            with open(args.json_out, "w", encoding="utf-8") as fh:
                json.dump({"quick": args.quick, "seed": args.seed, "params": resolve_params(params),
                           "rows": rows}, fh, indent=2)
                fh.write("\n")
    except OSError as exc:
        print(f"reform: error: cannot write {exc.filename}: {exc.strerror or exc}", file=sys.stderr)
        return 1
    return 0
