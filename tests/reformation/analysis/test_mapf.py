"""Plans and runs in Kei18's MAPF format (mapf-visualizer, lacam3): ``reform export --format mapf-visualizer``
and ``reform plan --format mapf-visualizer``.

``check_files`` is an independent reading of the two files by the format's rules, as mapf-visualizer
reads them (its ``src/main.cpp`` keeps only lines holding ``:(`` and takes tuples by the regex
``\\((\\d+),(\\d+)\\),``; ``src/graph.cpp`` reads ``height``, ``width``, ``map`` and treats ``@``/``T``
as obstacles, so an agent on one would be a null vertex there). mapf-visualizer itself (openFrameworks)
cannot be built on this machine (docs/analysis.md).
"""

from __future__ import annotations

import re

import numpy as np
import pytest

from reformation.analysis import mapf
from reformation.cli import main
from reformation.protocol.errors import ValidationError
from reformation.protocol.map import Grid
from tests.reformation.analysis.cases import crossing_run, write_messages
from tests.shared_data import MOVINGAI

HEADER = ["agents", "map_file", "solver", "solved", "soc", "makespan", "comp_time", "starts", "goals", "solution"]
TUPLE = re.compile(r"\((\d+),(\d+)\),")


def read_map(path) -> list[str]:
    lines = path.read_text().splitlines()
    assert lines[0] == "type octile"
    height, width = int(lines[1].split()[1]), int(lines[2].split()[1])
    assert lines[1].startswith("height ") and lines[2].startswith("width ") and lines[3] == "map"
    rows = lines[4:]
    assert len(rows) == height and all(len(r) == width and set(r) <= set(".@") for r in rows)
    return rows


def tuples(text: str) -> list[tuple[int, int]]:
    """Cells of a ``(x,y),(x,y),`` list; the whole text must be such tuples, each closed by a comma."""
    assert re.fullmatch(r"(\(\d+,\d+\),)+", text), text[:80]
    return [(int(x), int(y)) for x, y in TUPLE.findall(text)]


def check_files(txt_path, map_path) -> dict:
    """The solution file by the rules; returns its header values and configurations."""
    rows = read_map(map_path)
    lines = txt_path.read_text().splitlines()
    head = dict(line.split("=", 1) for line in lines[: len(HEADER)])
    assert list(head) == HEADER and head["solution"] == ""
    assert head["map_file"] == map_path.name
    n = int(head["agents"])
    configs = []
    for t, line in enumerate(lines[len(HEADER):]):
        step, _, rest = line.partition(":")
        assert step == str(t)
        configs.append(tuples(rest))
        assert len(configs[-1]) == n
    assert configs[0] == tuples(head["starts"]) and configs[-1] == tuples(head["goals"])
    assert int(head["makespan"]) == len(configs) - 1
    for t, config in enumerate(configs):
        for i, (x, y) in enumerate(config):
            assert rows[y][x] == ".", f"agent {i} at step {t} on ({x},{y}): {rows[y][x]!r}"
            if t:
                px, py = configs[t - 1][i]
                assert abs(x - px) <= 1 and abs(y - py) <= 1, f"agent {i} jumps at step {t}"
    return {"head": head, "configs": configs, "rows": rows}


def vertex_and_swap(configs) -> tuple[int, int]:
    """Counted here, independently of mapf.conflicts."""
    vertex = sum(len(c) - len(set(c)) for c in configs)
    swap = 0
    for a, b in zip(configs, configs[1:]):
        moves = {(u, v) for u, v in zip(a, b) if u != v}
        swap += sum(1 for u, v in moves if (v, u) in moves) // 2
    return vertex, swap


def test_export_of_a_recorded_run_is_valid_and_counts_its_conflicts(tmp_path, capsys):
    src = tmp_path / "crossing.mcap"
    with open(src, "wb") as f:
        write_messages(f, crossing_run())
    assert main(["export", str(src), "--format", "mapf-visualizer", "--out", str(tmp_path / "out")]) == 0
    said = capsys.readouterr().out
    got = check_files(tmp_path / "out" / "crossing.txt", tmp_path / "out" / "crossing.map")
    configs, rows = got["configs"], got["rows"]
    assert len(rows) == 30 and len(rows[0]) == 30
    # the crossing's map: obstacle [12, 5] - [14, 8] grown by 0.5 m, cells ix 11..14, iy 4..8 -> rows 21..25
    assert rows[29 - 4][11] == "@" and rows[29 - 8][14] == "@" and rows[29 - 3][11] == "."
    # every robot an agent (robot 3 is the spare), x = column, y = row from the top
    assert got["head"]["agents"] == "4"
    assert configs[0] == [(0, 23), (5, 28), (20, 9), (15, 9)]
    assert configs[-1] == [(10, 23), (5, 18), (20, 9), (15, 9)]          # the spare's goal: its final cell
    # robot 0 and 1 cross in cell (5, 6) at t = 5 s (one step a second at 1 m/s, 1 m cells); the spare
    # drives over robot 2's cell twice
    assert vertex_and_swap(configs) == (3, 0)
    assert "3 vertex and 0 swap conflicts" in said and "vertex t=5 agents 0,1 at (5,23)" in said


def test_conflicts_finds_vertex_and_swap():
    configs = (((0, 0), (1, 0), (3, 3)), ((1, 0), (0, 0), (3, 3)), ((1, 0), (1, 0), (3, 3)))
    found = mapf.conflicts(configs)
    assert [(c.kind, c.t, c.a, c.b) for c in found] == [("swap", 0, 0, 1), ("vertex", 2, 0, 1)]
    assert vertex_and_swap(configs) == (1, 1)


def test_validate_names_the_agent_the_step_and_the_reason():
    free = np.zeros((3, 4), dtype=bool)
    free[1, 2] = True                                   # row 1, column 2 blocked
    ok = mapf.MapfSolution("m.map", "s", 0.0, (((0, 0), (3, 2)), ((1, 1), (3, 1))))
    mapf.validate(ok, free)
    with pytest.raises(ValidationError, match=r"agent 0 from step 0 to 1: \(0, 0\) -> \(2,0\) is more than one"):
        mapf.validate(mapf.MapfSolution("m.map", "s", 0.0, (((0, 0), (3, 2)), ((2, 0), (3, 2)))), free)
    with pytest.raises(ValidationError, match=r"agent 1 at step 1: cell \(2,1\) is blocked"):
        mapf.validate(mapf.MapfSolution("m.map", "s", 0.0, (((0, 0), (3, 2)), ((0, 0), (2, 1)))), free)
    with pytest.raises(ValidationError, match="off the 4x3 map"):
        mapf.validate(mapf.MapfSolution("m.map", "s", 0.0, (((0, 3),),)), free)


def test_a_skipped_step_is_cut_finer():
    """A robot recorded 3 cells apart within one step still moves a cell at a time; the spare's goal is its cell."""
    grid = Grid(blocked=np.zeros((4, 8), dtype=bool), resolution=1.0)
    fast = (np.array([0.0, 1.0, 4.0]), np.array([[0.5, 0.5], [3.5, 0.5], [6.5, 0.5]]))
    still = (np.array([0.0]), np.array([[0.5, 3.5]]))
    configs = mapf.sample_configs([fast, still], grid, step_s=1.0)
    xs = [c[0][0] for c in configs]
    assert xs == [0, 1, 2, 3, 4, 5, 6] and all(c[0][1] == 3 and c[1] == (0, 0) for c in configs)
    sol = mapf.MapfSolution("m.map", "s", 0.0, configs)
    assert (sol.makespan, sol.soc) == (6, 6)
    mapf.validate(sol, grid.blocked[::-1])


def test_round_trip_through_the_text():
    sol = mapf.MapfSolution("m.map", "reformation-optimal", 12.4, (((0, 0), (2, 1)), ((1, 0), (2, 1))))
    back = mapf.parse(mapf.render(sol))
    assert back.configs == sol.configs and back.map_file == "m.map" and back.comp_time_ms == 12.0
    assert mapf.render(sol).splitlines()[-2:] == ["0:(0,0),(2,1),", "1:(1,0),(2,1),"]


@pytest.mark.skipif(not (MOVINGAI / "random-32-32-10.map").is_file(), reason=f"no shared maps at {MOVINGAI}")
def test_plan_of_a_scen_file_in_the_format(tmp_path, capsys):
    m = MOVINGAI / "random-32-32-10.map"
    scen = MOVINGAI / "random-32-32-10-random-1.scen"
    out = tmp_path / "plan"
    assert main(["plan", f"movingai:{m}", "--scen", str(scen), "--agents", "30", "--format", "mapf-visualizer",
                 "--out", str(out)]) == 0
    said = capsys.readouterr().err
    (txt,) = out.glob("*.txt")
    got = check_files(txt, txt.with_suffix(".map"))
    lines = [ln.split("\t") for ln in scen.read_text().splitlines()[1:31]]
    assert got["configs"][0] == [(int(p[4]), int(p[5])) for p in lines]              # the file's starts, as given
    assert sorted(got["configs"][-1]) == sorted((int(p[6]), int(p[7])) for p in lines)   # its goals, assigned
    assert got["rows"] == (m.read_text().splitlines()[4:])
    vertex, swap = vertex_and_swap(got["configs"])
    assert f"{vertex} vertex and {swap} swap conflicts" in said


def test_export_csv_writes_the_analyze_tables(tmp_path, capsys):
    src = tmp_path / "crossing.mcap"
    with open(src, "wb") as f:
        write_messages(f, crossing_run())
    assert main(["export", str(src), "--format", "csv", "--out", str(tmp_path / "a")]) == 0
    assert main(["analyze", str(src), "--csv", str(tmp_path / "b")]) == 0
    capsys.readouterr()
    names = sorted(p.name for p in (tmp_path / "a").iterdir())
    assert names == ["channels.csv", "collisions.csv", "robots.csv", "step_backs.csv", "totals.csv", "yields.csv"]
    for name in names:
        assert (tmp_path / "a" / name).read_text() == (tmp_path / "b" / name).read_text()


@pytest.mark.processes
@pytest.mark.timeout(240)
@pytest.mark.skipif(not (MOVINGAI / "random-32-32-10.map").is_file(), reason=f"no shared maps at {MOVINGAI}")
def test_a_live_run_of_a_scen_file_exports_valid(tmp_path):
    """``reform run movingai:MAP --scen F --agents 12``: complete, and its export keeps the format's rules and
    MAPF's (point robots lock whole cells: no vertex or swap conflict, counted independently here)."""
    from tests.harness import cleanup, finish, new_run_id, reform

    run_id = new_run_id("scen")
    m, scen = MOVINGAI / "random-32-32-10.map", MOVINGAI / "random-32-32-10-random-1.scen"
    proc = reform("run", f"movingai:{m}", "--scen", str(scen), "--agents", "12", "--run", run_id, "--speed", "10",
                  "--out", str(tmp_path), "--json", "--timeout", "120")
    try:
        code, summary, err = finish(proc, 180.0)
        assert code == 0, err[-2000:]
    finally:
        cleanup([proc], [run_id])
    done = reform("export", str(tmp_path / f"{run_id}.mcap"), "--format", "mapf-visualizer", "--out",
                  str(tmp_path / "mapf"))
    out, err = done.communicate(timeout=120)
    assert done.returncode == 0, err.decode()[-2000:]
    got = check_files(tmp_path / "mapf" / f"{run_id}.txt", tmp_path / "mapf" / f"{run_id}.map")
    lines = [ln.split("\t") for ln in scen.read_text().splitlines()[1:13]]
    assert got["configs"][0] == [(int(p[4]), int(p[5])) for p in lines]
    assert sorted(got["configs"][-1]) == sorted((int(p[6]), int(p[7])) for p in lines)
    vertex, swap = vertex_and_swap(got["configs"])
    assert f"{vertex} vertex and {swap} swap conflicts" in out.decode()
    assert (vertex, swap) == (0, 0)
