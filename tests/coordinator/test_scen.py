"""MovingAI ``.scen`` files as scenarios: ``reform plan movingai:MAP --scen F --agents N``.

The oracle is independent of the planner: the map is read here with a few lines of its own, the
distances are a plain Dijkstra written here (8-connected, unit and sqrt 2 steps, no corner cutting,
as the MovingAI files define ``optimal_length``), and the minimum-sum assignment is scipy's
``linear_sum_assignment`` over that matrix. The ``.scen`` file is drawn fresh by each test, so the
project has never seen it.
"""

from __future__ import annotations

import heapq
import json
import math
import random

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from reformation.cli import main
from reformation.coordinator.scenario import load_scenario
from reformation.coordinator.scenarios.load import scen_spec
from reformation.protocol.errors import ScenarioError
from tests.shared_data import MOVINGAI

MAP = MOVINGAI / "random-64-64-20.map"
pytestmark = pytest.mark.skipif(not MAP.is_file(), reason=f"shared MovingAI maps not found at {MOVINGAI}")
SQRT2 = math.sqrt(2.0)


def read_rows(path) -> list[str]:
    """The map's rows as in the file (row 0 on top); '.' and 'G' free."""
    lines = path.read_text().splitlines()
    at = next(i for i, line in enumerate(lines) if line.strip() == "map")
    height = int(next(line.split()[1] for line in lines if line.startswith("height")))
    return lines[at + 1: at + 1 + height]


def free(rows, x, y) -> bool:
    return 0 <= y < len(rows) and 0 <= x < len(rows[0]) and rows[y][x] in ".G"


def dijkstra(rows, start) -> dict[tuple[int, int], float]:
    """Octile distances from ``start`` (x, y) to every reachable cell; a diagonal needs both sides free."""
    dist = {start: 0.0}
    heap = [(0.0, start)]
    while heap:
        d, (x, y) = heapq.heappop(heap)
        if d > dist[(x, y)]:
            continue
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                if (dx, dy) == (0, 0) or not free(rows, x + dx, y + dy):
                    continue
                if dx and dy and not (free(rows, x + dx, y) and free(rows, x, y + dy)):
                    continue
                nd = d + (SQRT2 if dx and dy else 1.0)
                if nd < dist.get((x + dx, y + dy), math.inf) - 1e-12:
                    dist[(x + dx, y + dy)] = nd
                    heapq.heappush(heap, (nd, (x + dx, y + dy)))
    return dist


def fresh_scen(path, rows, count: int, seed: int) -> list[tuple[int, int, int, int, int]]:
    """Write a new .scen of ``count`` lines with distinct starts and distinct goals in one component;
    returns (bucket, sx, sy, gx, gy) per line."""
    rng = random.Random(seed)
    height, width = len(rows), len(rows[0])
    cells = [(x, y) for y in range(height) for x in range(width) if free(rows, x, y)]
    reach: dict = {}
    while len(reach) <= len(cells) // 2:          # a cell of the big component
        reach = dijkstra(rows, rng.choice(cells))
    component = sorted(reach)
    starts = rng.sample(component, count)
    goals = rng.sample(component, count)
    out = ["version 1"]
    lines = []
    for k, (s, g) in enumerate(zip(starts, goals)):
        bucket = k % 3
        length = dijkstra(rows, s)[g]
        out.append(f"{bucket}\t{MAP.name}\t{width}\t{height}\t{s[0]}\t{s[1]}\t{g[0]}\t{g[1]}\t{length:.8f}")
        lines.append((bucket, *s, *g))
    path.write_text("\n".join(out) + "\n")
    return lines


def centre(x, y, height) -> tuple[float, float]:
    """MovingAI cell (x, y), row 0 on top -> metres, origin lower-left (docs/scenarios.md)."""
    return x + 0.5, height - 1 - y + 0.5


def plan_json(capsys, *args) -> dict:
    code = main(["plan", f"movingai:{MAP}", *args, "--json"])
    out = capsys.readouterr().out
    assert code == 0, out
    return json.loads(out)


def test_plan_40_agents_is_the_min_sum_of_the_first_40_lines(tmp_path, capsys):
    rows = read_rows(MAP)
    scen = tmp_path / "never-seen.scen"
    lines = fresh_scen(scen, rows, 55, seed=21)
    doc = plan_json(capsys, "--scen", str(scen), "--agents", "40")
    first = lines[:40]
    height = len(rows)
    scn = load_scenario(scen_spec(str(MAP), str(scen), 40))
    assert scn.robots.tolist() == [list(centre(sx, sy, height)) for _, sx, sy, _, _ in first]
    assert scn.targets.tolist() == [list(centre(gx, gy, height)) for _, _, _, gx, gy in first]
    assert doc["n_robots"] == 40 and doc["n_targets"] == 40
    cost = np.empty((40, 40))
    for i, (_, sx, sy, _, _) in enumerate(first):
        d = dijkstra(rows, (sx, sy))
        cost[i] = [d[(gx, gy)] for _, _, _, gx, gy in first]
    r, c = linear_sum_assignment(cost)
    ours = sum(a["grid_length"] for a in doc["assignment"])
    assert ours == pytest.approx(cost[r, c].sum(), abs=1e-6)
    assert sorted(a["robot"] for a in doc["assignment"]) == list(range(40))
    for a in doc["assignment"]:               # each path runs from its robot's start to its target
        assert a["path"][0] == pytest.approx(scn.robots[a["robot"]].tolist())
        assert a["path"][-1] == pytest.approx(scn.targets[a["target"]].tolist())


def test_bucket_takes_only_that_buckets_lines(tmp_path):
    rows = read_rows(MAP)
    scen = tmp_path / "b.scen"
    lines = fresh_scen(scen, rows, 30, seed=5)
    scn = load_scenario(scen_spec(str(MAP), str(scen), 6, bucket=2))
    chosen = [ln for ln in lines if ln[0] == 2][:6]
    assert scn.robots.tolist() == [list(centre(sx, sy, len(rows))) for _, sx, sy, _, _ in chosen]


def _line(scen, number: int, **change) -> None:
    """Rewrite fields of line ``number`` (1-based, as the file counts) of a .scen file."""
    text = scen.read_text().splitlines()
    parts = text[number - 1].split("\t")
    names = ["bucket", "map", "width", "height", "sx", "sy", "gx", "gy", "length"]
    for key, value in change.items():
        parts[names.index(key)] = str(value)
    text[number - 1] = "\t".join(parts)
    scen.write_text("\n".join(text) + "\n")


def test_bad_lines_name_the_file_and_the_line(tmp_path, capsys):
    rows = read_rows(MAP)
    scen = tmp_path / "bad.scen"
    fresh_scen(scen, rows, 12, seed=3)
    blocked = next((x, y) for y in range(len(rows)) for x in range(len(rows[0])) if not free(rows, x, y))
    _line(scen, 5, gx=blocked[0], gy=blocked[1])
    with pytest.raises(ScenarioError) as err:
        load_scenario(scen_spec(str(MAP), str(scen), 10))
    assert err.value.source == str(scen) and err.value.field == "line 5"
    assert f"goal ({blocked[0]}, {blocked[1]}) is a blocked cell" in err.value.reason
    load_scenario(scen_spec(str(MAP), str(scen), 3))          # the bad line is not among the first 3
    fresh_scen(scen, rows, 12, seed=3)
    _line(scen, 8, width=32, height=32)
    assert main(["plan", f"movingai:{MAP}", "--scen", str(scen), "--agents", "12"]) == 2
    err_text = capsys.readouterr().err
    assert f"{scen}: line 8: map size 32x32, the map is 64x64" in err_text and "Traceback" not in err_text
    assert main(["plan", f"movingai:{MAP}", "--scen", str(scen), "--agents", "13"]) == 2
    assert "13 agents asked, the file has 12 lines" in capsys.readouterr().err


def test_options_that_do_not_fit(tmp_path, capsys):
    scen = tmp_path / "s.scen"
    fresh_scen(scen, read_rows(MAP), 4, seed=1)
    assert main(["plan", "paper-1", "--scen", str(scen), "--agents", "2"]) == 2
    assert "needs a MovingAI map" in capsys.readouterr().err
    assert main(["plan", f"movingai:{MAP}", "--scen", str(scen)]) == 2
    assert "--agents: missing" in capsys.readouterr().err
    assert main(["plan", f"movingai:{MAP}", "--agents", "2"]) == 2
    assert "applies only with --scen" in capsys.readouterr().err
    assert main(["plan", f"movingai:{MAP}", "--scen", str(tmp_path / "none.scen"), "--agents", "2"]) == 2
    assert "cannot read" in capsys.readouterr().err
