"""``reform bench execution``: its instance families are valid, and each one's smallest size executes
through the simulator with message delays, jitter and stalls: complete, 0 contacts, makespan <= 2 x LB."""

from __future__ import annotations

import argparse

import numpy as np
import pytest

from reformation.bench import execution
from reformation.bench.execution_families import SIZES, generate, problems
from reformation.bench.simulate import SimConfig, simulate
from tests.shared_data import MOVINGAI

needs_maps = pytest.mark.skipif(not (MOVINGAI / "random-32-32-10.map").is_file(),
                                reason="shared MovingAI maps not present")

# The one-lane door: robots follow about two cells apart (a follower may enter a cell only once the
# leader reported leaving the leg into it), so the door takes ~2 cells per robot, not the 1 the bound allows.
RATIO = {"door": 2.5, "movingai": 2.5}   # movingai: the bottleneck LB is below the min-sum plan the robots set out on


def _params():
    out = []
    for family, sizes in SIZES.items():
        marks = [needs_maps] if family == "movingai" else []
        for seed in (0, 1):
            m = list(marks)
            out.append(pytest.param(family, sizes[0], seed, marks=m, id=f"{family}-{sizes[0]}-s{seed}"))
    return out


@pytest.mark.parametrize("family,size,seed", _params())
def test_smallest_size_executes_under_delays(family, size, seed):
    inst = generate(family, size, seed)
    cfg = SimConfig()
    assert cfg.latency_s > 0 and cfg.jitter > 0 and cfg.stall_rate > 0     # the unreliable bus is on
    res = simulate(inst.grid, inst.radius, inst.starts, inst.targets, inst.assignment, cfg,
                   execution._sim_rng(family, size, seed), inst.lower_bound_s)
    assert res.complete, f"{inst.name}: targets {res.unfilled} never filled"
    assert res.contacts == 0, f"{inst.name}: {res.contacts} contacts (min separation {res.min_separation_m:.3f} m)"
    bound = RATIO.get(family, 2.0)
    assert res.makespan_s <= bound * inst.lower_bound_s, \
        f"{inst.name}: makespan {res.makespan_s:.1f} s > {bound} x LB {inst.lower_bound_s:.1f} s"


@pytest.mark.parametrize("family", [pytest.param(f, marks=[needs_maps] if f == "movingai" else []) for f in SIZES])
def test_generators_are_valid_and_seeded(family):
    sizes = SIZES[family]
    for size in sizes:
        for seed in (0, 1):
            inst = generate(family, size, seed)
            assert problems(inst) == [], (inst.name, problems(inst))
            assert inst.family == family
            assert len(inst.targets) <= len(inst.starts)
            assert sorted(inst.assignment.values()) == list(range(len(inst.targets)))
            if family == "lattice":
                assert len(inst.targets) == size * size and len(inst.starts) > size * size
                d = np.hypot(*(inst.targets[:, None] - inst.targets[None]).transpose(2, 0, 1))
                np.fill_diagonal(d, np.inf)
                assert d.min() == pytest.approx(3 * inst.radius)
    again = generate(family, sizes[0], 0)
    first = generate(family, sizes[0], 0)
    assert np.array_equal(again.starts, first.starts) and np.array_equal(again.targets, first.targets)
    assert again.assignment == first.assignment


def test_one_lane_openings_and_forced_exchange():
    inst = generate("door", 8, 0)
    blocked = inst.grid.blocked
    cols = inst.notes["door_cols"]
    assert cols and all((~blocked[:, ix]).sum() == 1 and not blocked[inst.notes["lane"], ix] for ix in cols)
    assert (inst.starts[:, 0] < min(cols)).all() and (inst.targets[:, 0] > max(cols) + 1).all()
    cor = generate("corridor", 4, 0)
    lane_cells = {tuple(c) for c in cor.grid.cells_of(cor.targets).tolist()}
    assert all(iy == cor.notes["lane"] for _, iy in lane_cells)
    assert all((~cor.grid.blocked[:, ix]).sum() == 1 for ix, _ in lane_cells)
    ex = generate("exchange", 4, 0)
    k = 4
    west = ex.grid.cells_of(ex.starts)[:, 0] < ex.grid.nx // 2
    assert west[:k].all() and not west[k:].any()
    assert all((r < k) != (t < k) for r, t in ex.assignment.items())    # every robot crosses to the other room


def test_quick_subset_and_summary():
    todo = execution.tasks(quick=True, seed0=0)
    assert 25 <= len(todo) <= 35
    assert {f for f, _, _ in todo} == set(SIZES)
    full = execution.tasks(quick=False, seed0=0)
    assert len(full) >= 1000
    fake = [dict(family="door", size=8, seed=s, robots=8, complete=s != 2, contacts=int(s == 1),
                 ratio=1.5 if s != 2 else float("inf"), waiting_s=1.0, wall_s=0.1, sim_s=0.1, unfilled=[])
            for s in range(4)]
    rows, total, flagged = execution.summarise(fake)
    (row,) = rows
    assert row["instances"] == 4 and row["complete_pct"] == 75.0 and row["contacts"] == 1
    assert [r["seed"] for r in flagged] == [1, 2]
    parser = argparse.ArgumentParser()
    execution.configure(parser)
    args = parser.parse_args(["--quick", "--workers", "1", "--case", "movingai:random:50:3"])
    assert execution._parse_case(args.case[0]) == ("movingai", "random:50", 3)
    assert execution._parse_case("door:32:7") == ("door", 32, 7)


def test_the_simulated_run_ends_when_the_coordinator_has_shut_every_robot_down():
    """The core ends the run on the robots' reported states; robots stop once its Shutdown reaches them,
    and the run is judged on where they truly stand then (here the last robot was still settling the final
    centimetres onto its target point when the coordinator, within the tolerance, declared it complete)."""
    inst = generate("corridor", 6, 419)      # a seed where it happens (found by search; it moves with the rules)
    res = simulate(inst.grid, inst.radius, inst.starts, inst.targets, inst.assignment, SimConfig(),
                   execution._sim_rng("corridor", 6, 419), inst.lower_bound_s)
    assert res.phase == "complete" and res.complete and res.unfilled == [] and res.refused == 0


def test_the_live_timing_model_reports_as_the_process_does_and_completes():
    """--live-speed: a live run's latency and reach at x10, robots reporting only knots, changes and a
    heartbeat; a door case still completes without contact, as it does with a state every tick."""
    from dataclasses import replace

    live = SimConfig.live(10.0)
    assert live.knots_only and live.jitter == 0 and live.stall_rate == 0 and live.speed == 10.0
    assert live.latency_s == pytest.approx(0.03) and live.ahead_m > 1.5
    inst = generate("door", 8, 0)
    got = simulate(inst.grid, inst.radius, inst.starts, inst.targets, inst.assignment, live,
                   execution._sim_rng("door", 8, 0), inst.lower_bound_s)
    assert got.complete and got.contacts == 0, got
    every_tick = simulate(inst.grid, inst.radius, inst.starts, inst.targets, inst.assignment,
                          replace(live, knots_only=False), execution._sim_rng("door", 8, 0), inst.lower_bound_s)
    assert every_tick.complete and every_tick.contacts == 0


def test_both_modes_run_side_by_side_on_one_instance():
    """--execution central,negotiated: the same instance and disturbances in both modes, rows per mode."""
    args = argparse.ArgumentParser()
    execution.configure(args)
    ns = args.parse_args(["--execution", "central,negotiated"])
    assert ns.execution == ["central", "negotiated"]
    with pytest.raises(SystemExit):
        args.parse_args(["--execution", "central,telepathy"])
    rs = [execution.run_instance("corridor", 4, 0, {}, mode) for mode in ns.execution]
    assert [r["execution"] for r in rs] == ["central", "negotiated"]
    assert all(r["complete"] and r["contacts"] == 0 for r in rs)
    assert rs[1]["messages_per_robot_s"] and rs[1]["busiest_inbox_per_s"] > 0
    rows, total, _ = execution.summarise(rs)
    assert [row["execution"] for row in rows] == ["central", "negotiated"]
    assert total["instances"] == 2


def test_a_killed_coordinator_stops_central_execution_and_not_negotiated():
    """--kill-coordinator-at 0.3: at 0.3 x LB the coordinator dies for good. Central robots coast to the end
    of their grants and stand, so the instance that completes with a living coordinator never does;
    negotiating robots never needed it after the start and complete as they do with it, without contact."""
    args = argparse.ArgumentParser()
    execution.configure(args)
    ns = args.parse_args(["--execution", "central,negotiated", "--kill-coordinator-at", "0.3"])
    assert ns.kill_coordinator_at == 0.3
    with pytest.raises(SystemExit):
        args.parse_args(["--kill-coordinator-at", "-1"])
    alive = {m: execution.run_instance("corridor", 4, 0, {}, m) for m in ns.execution}
    killed = {m: execution.run_instance("corridor", 4, 0, {}, m, 0.0, 0.3) for m in ns.execution}
    lb = alive["central"]["lower_bound_s"]
    assert all(r["complete"] and r["contacts"] == 0 and r["coordinator_killed_s"] is None for r in alive.values())
    assert alive["central"]["makespan_s"] > 0.3 * lb       # it had work left when the coordinator died
    c = killed["central"]
    assert c["coordinator_killed_s"] == pytest.approx(0.3 * lb, abs=0.2)
    assert not c["complete"] and c["unfilled"] and c["contacts"] == 0
    n = killed["negotiated"]
    assert n["complete"] and n["contacts"] == 0 and n["coordinator_killed_s"] == pytest.approx(0.3 * lb, abs=0.2)
    assert n["makespan_s"] == alive["negotiated"]["makespan_s"]
    rows, _, _ = execution.summarise(list(killed.values()))
    assert [(r["execution"], r["kill_coordinator_at"], r["complete_pct"]) for r in rows] == [
        ("central", 0.3, 0.0), ("negotiated", 0.3, 100.0)]


def test_a_scenario_file_runs_in_every_mode_asked(capsys):
    """--scenario with --execution central,negotiated: one row per mode, each in its own mode."""
    args = argparse.ArgumentParser()
    execution.configure(args)
    ns = args.parse_args(["--scenario", "tests/fixtures/door-8.toml", "--execution", "central,negotiated",
                          "--json"])
    assert execution.run(ns) == 0
    import json

    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines() if line.strip()]
    assert [r["execution"] for r in rows] == ["central", "negotiated"]
    assert all(r["complete"] and r["contacts"] == 0 for r in rows)
    assert "step_backs" in rows[1] and rows[1]["messages"] > 0 and "step_backs" not in rows[0]
