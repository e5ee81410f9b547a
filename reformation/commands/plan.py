"""``reform plan``: plan a scenario and print a summary or the JSON contract (docs/architecture.md, "Contracts").

Imports stay inside ``run`` so ``reform --help`` and a cold ``reform plan`` start fast.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

from reformation.commands.argtypes import add_planning_arguments, add_scen_arguments

DEFAULT_SCENARIO = "paper-1"   # mirrors coordinator.scenarios.model.DEFAULT_SCENARIO (kept import-free)


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", nargs="?", default=DEFAULT_SCENARIO, metavar="SCENARIO",
                        help="a .toml file, paper-1|paper-2|paper-3[:TxR] or movingai:<file.map>[:TxR] "
                             f"(default {DEFAULT_SCENARIO})")
    add_planning_arguments(parser)
    add_scen_arguments(parser)
    parser.add_argument("--json", action="store_true", help="print the JSON contract instead of a summary")
    parser.add_argument("--format", choices=("json", "mapf-visualizer"), default="json",
                        help="what --out writes: json (default) = the JSON contract to FILE; mapf-visualizer = "
                             "DIR/<scenario>.map and DIR/<scenario>.txt in Kei18's MAPF format (docs/analysis.md)")
    parser.add_argument("--out", metavar="FILE|DIR", help="also write the plan there (see --format)")
    parser.add_argument("--param", action="append", default=[], metavar="KEY=VALUE",
                        help="override a planner parameter (repeatable), e.g. --param ga.generations=200")


def parse_params(items: list[str]) -> dict:
    """``KEY=VALUE`` strings -> dict; VALUE is read as JSON (numbers, true/false) or kept as text."""
    from reformation.protocol.errors import ScenarioError

    params: dict = {}
    for item in items:
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ScenarioError("--param", item, "expected KEY=VALUE")
        try:
            params[key] = json.loads(value)
        except json.JSONDecodeError:
            params[key] = value
    return params


def _check_params(method, params: dict) -> None:
    """ScenarioError (exit 2) for a ``--param`` the method does not take, before any planning."""
    from reformation.coordinator.planning.types import Method
    from reformation.protocol.errors import PlanningError, ScenarioError

    try:
        if method is Method.OPTIMAL:
            from reformation.coordinator.planning.optimal import check_params

            check_params({k: v for k, v in params.items() if k != "objective"})
        else:
            from reformation.coordinator.planning.paper import params_of

            params_of({k: v for k, v in params.items() if k != "objective"})
    except PlanningError as exc:
        raise ScenarioError("reform plan", "--param", str(exc)) from None


def run(args: argparse.Namespace) -> int:
    from reformation.analysis.plan_json import plan_document, summary
    from reformation.commands.argtypes import check_objective, scenario_spec
    from reformation.coordinator.scenario import load_scenario
    from reformation.protocol.errors import ScenarioError

    check_objective(args.method, args.objective)
    params = parse_params(args.param)
    if args.objective != "sum" or "objective" not in params:
        params["objective"] = args.objective
    scn = load_scenario(scenario_spec(args, DEFAULT_SCENARIO))        # bad input fails here, before the planners load

    from reformation.coordinator.planning.pipeline import plan as make_plan  # validates the plan it returns
    from reformation.coordinator.planning.types import Method

    _check_params(Method(args.method), params)
    problem = scn.problem()
    result = make_plan(problem, Method(args.method), seed=args.seed, params=params)
    doc = plan_document(scn, result, args.seed)
    text = json.dumps(doc)
    if args.format == "mapf-visualizer":
        if not args.out:
            raise ScenarioError("reform plan", "--format mapf-visualizer", "give the directory: --out DIR")
        _write_mapf(scn, problem, result, args.out)
    elif args.out:
        try:
            with open(args.out, "w", encoding="utf-8") as fh:
                fh.write(text + "\n")
        except OSError as exc:
            print(f"reform: error: cannot write {args.out}: {exc.strerror or exc}", file=sys.stderr)
            return 1
    try:
        print(text if args.json else summary(doc), flush=True)
    except BrokenPipeError:                     # e.g. ``reform plan --json | head``
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    return 0


def _write_mapf(scn, problem, result, out_dir: str) -> None:
    """The plan as ``DIR/<scenario>.map`` and ``.txt``, with its conflicts (robots all set off at once) on stderr."""
    from reformation.analysis import mapf
    from reformation.protocol.errors import ReformError
    from reformation.protocol.messages import MAX_SPEED_MPS

    stem = mapf.file_stem(scn.name)
    sol = mapf.plan_solution(problem.grid, problem.robots, {a.robot: a.path for a in result.assignment},
                             map_file=f"{stem}.map", solver=f"reformation-{result.method.value}",
                             comp_time_ms=1000.0 * result.planning_seconds, speed=MAX_SPEED_MPS)
    mapf.validate(sol, problem.grid.blocked[::-1])
    try:
        map_path, txt_path = mapf.write_files(out_dir, stem, sol, problem.grid)
    except OSError as exc:
        raise ReformError(f"--out {out_dir}: cannot write: {exc.strerror or exc}") from None
    print(f"wrote {map_path} and {txt_path}: {sol.agents} agents, makespan {sol.makespan} steps, soc {sol.soc}; "
          f"{mapf.summary(mapf.conflicts(sol.configs))} (a plan has no timing: every robot sets off at step 0)",
          file=sys.stderr)
