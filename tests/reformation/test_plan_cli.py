"""``reform plan``: the JSON contract (docs/architecture.md) and clean exit 2 for bad scenarios (real subprocesses)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from tests.shared_data import MOVINGAI

REPO = Path(__file__).resolve().parents[2]


def reform(*args: str, timeout: float = 120.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "reformation", *args], cwd=REPO, capture_output=True,
                          text=True, timeout=timeout)


def polyline(path: list[list[float]]) -> float:
    return sum(math.dist(a, b) for a, b in zip(path, path[1:]))


def check_contract(doc: dict, n_robots: int, n_targets: int, robots, targets) -> None:
    assert {"assignment", "total_length", "planning_seconds", "scenario", "method"} <= doc.keys()
    assert doc["n_robots"] == n_robots and doc["n_targets"] == n_targets
    rows = doc["assignment"]
    assert len(rows) == n_targets
    assert sorted(r["target"] for r in rows) == list(range(n_targets))
    assert len({r["robot"] for r in rows}) == n_targets
    for r in rows:
        assert {"robot", "target", "grid_length", "length", "path"} <= r.keys()
        path = r["path"]
        assert len(path) >= 2 and all(len(p) == 2 for p in path)
        assert math.dist(path[0], robots[r["robot"]]) < 1e-6
        assert math.dist(path[-1], targets[r["target"]]) < 1e-6
        assert r["length"] == pytest.approx(polyline(path), abs=1e-6)
        # cell-centre geodesic: within a cell diagonal of the straight distance or above it
        assert math.isfinite(r["grid_length"])
        assert r["grid_length"] >= math.dist(path[0], path[-1]) - 2 * math.sqrt(2) * doc["resolution"]
    assert doc["total_length"] == pytest.approx(sum(r["length"] for r in rows), rel=1e-9)
    assert doc["planning_seconds"] >= 0


@pytest.mark.processes
def test_plan_json_contract_on_the_default_scenario(tmp_path):
    from reformation.coordinator.scenario import load_scenario

    out = tmp_path / "plan.json"
    proc = reform("plan", "--json", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    scn = load_scenario("paper-1")
    assert doc["scenario"] == "paper-1:26x29" and doc["method"] == "optimal"
    check_contract(doc, 29, 26, scn.robots.tolist(), scn.targets.tolist())
    assert json.loads(out.read_text()) == doc
    assert doc["curved_paths"] + doc["straight_paths"] == 26 and doc["curved_paths"] > 0


@pytest.mark.processes
def test_plan_summary_and_small_crossing():
    from reformation.coordinator.scenario import load_scenario

    proc = reform("plan", "scenarios/small-crossing.toml")
    assert proc.returncode == 0, proc.stderr
    for word in ("small-crossing", "optimal", "planning", "total", "mean", "straight", "curved"):
        assert word in proc.stdout
    proc = reform("plan", "small-crossing", "--json")
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    scn = load_scenario("small-crossing")
    check_contract(doc, 6, 5, scn.robots.tolist(), scn.targets.tolist())
    by_robot = {r["robot"]: r for r in doc["assignment"]}
    assert 5 not in by_robot                                  # the spare stays put
    assert {0, 1} <= by_robot.keys()                          # both western robots cross the door
    for r in (0, 1, 4):
        assert by_robot[r]["curved"]


@pytest.mark.processes
def test_plan_paper_method_with_seed_and_params():
    args = ("plan", "small-crossing", "--method", "paper", "--seed", "3", "--json",
            "--param", "ga.generations=200")
    proc = reform(*args)
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    assert doc["method"] == "paper" and doc["seed"] == 3
    again = json.loads(reform(*args).stdout)
    assert [r["robot"] for r in again["assignment"]] == [r["robot"] for r in doc["assignment"]]


@pytest.mark.parametrize(
    "text, words",
    [
        ("[map]\nsize = [10.0, 5.0]\nresolution = 1.0\nrobot_radius = 0.5\n"
         "[robots]\npositions = [[1.5, 1.5], [12.0, 1.0]]\n[targets]\npositions = [[3.5, 3.5]]\n",
         "robots.positions[1]: (12, 1) is outside the map"),
        ("[map]\nsize = [10.0, 5.0]\nresolution = 1.0\nrobot_radius = 0.5\nbogus = 1\n"
         "[robots]\npositions = [[1.5, 1.5]]\n[targets]\npositions = [[3.5, 3.5]]\n",
         "map.bogus: unknown key"),
        ("[map\nsize = 1\n", "line 1: invalid TOML"),
    ],
)
@pytest.mark.processes
def test_bad_scenario_file_exits_2_without_traceback(tmp_path, text, words):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    proc = reform("plan", str(path), "--json")
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr and proc.stdout == ""
    assert f"{path}: {words}" in proc.stderr


@pytest.mark.processes
def test_bad_spec_exits_2():
    proc = reform("plan", "paper-7")
    assert proc.returncode == 2 and "Traceback" not in proc.stderr and "paper-7" in proc.stderr


def test_default_scenario_constant_matches():
    from reformation.commands import plan
    from reformation.coordinator.scenario import DEFAULT_SCENARIO

    assert plan.DEFAULT_SCENARIO == DEFAULT_SCENARIO


@pytest.mark.processes
def test_plan_movingai_spec():
    proc = reform("plan", f"movingai:{MOVINGAI / 'random-32-32-10.map'}:6x8", "--json")
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    assert doc["n_targets"] == 6 and doc["n_robots"] == 8 and len(doc["assignment"]) == 6


@pytest.mark.processes
def test_plan_objectives_in_the_json():
    from reformation.coordinator.scenario import load_scenario

    scn = load_scenario("paper-1:46x50")
    docs = {}
    for objective in ("sum", "makespan", "squares"):
        proc = reform("plan", "paper-1:46x50", "--objective", objective, "--json")
        assert proc.returncode == 0, proc.stderr
        doc = docs[objective] = json.loads(proc.stdout)
        assert doc["objective"] == objective and doc["params"]["objective"] == objective
        check_contract(doc, 50, 46, scn.robots.tolist(), scn.targets.tolist())
        assert doc["longest_grid_length"] == max(r["grid_length"] for r in doc["assignment"])
    grid_total = {o: sum(r["grid_length"] for r in d["assignment"]) for o, d in docs.items()}
    assert docs["makespan"]["longest_grid_length"] < docs["sum"]["longest_grid_length"]
    assert grid_total["sum"] < grid_total["makespan"] and grid_total["sum"] <= grid_total["squares"]
    summary = reform("plan", "paper-1:46x50", "--objective", "makespan")
    assert "objective makespan" in summary.stdout and "longest" in summary.stdout
    default = json.loads(reform("plan", "paper-1:46x50", "--json").stdout)
    assert default["objective"] == "sum"


@pytest.mark.processes
def test_objective_needs_the_optimal_method():
    proc = reform("plan", "small-crossing", "--method", "paper", "--objective", "makespan")
    assert proc.returncode == 2 and "Traceback" not in proc.stderr and "optimal" in proc.stderr


def test_method_and_objective_choices_match_the_planner():
    from reformation.commands import argtypes
    from reformation.coordinator.planning.types import Method, Objective

    assert argtypes.OBJECTIVES == tuple(o.value for o in Objective)
    assert argtypes.METHODS == tuple(m.value for m in Method)
