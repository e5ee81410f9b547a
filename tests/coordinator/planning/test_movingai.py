"""The MovingAI oracle: our grid planner reproduces known optimal lengths on real maps."""


import numpy as np
import pytest

from reformation.coordinator.planning.movingai import check_lengths as check
from reformation.coordinator.planning.movingai import parse_map, parse_scen
from reformation.protocol.errors import ScenarioError
from tests.shared_data import MOVINGAI

DATA = MOVINGAI

TINY_MAP = """type octile
height 3
width 4
map
.@..
..T.
G..S
"""


def test_parse_map_keeps_file_rows():
    blocked = parse_map(TINY_MAP)
    assert blocked.shape == (3, 4)
    assert blocked.tolist() == [[False, True, False, False],
                                [False, False, True, False],
                                [False, False, False, False]]


def test_parse_map_errors_name_the_field():
    with pytest.raises(ScenarioError, match="map row 1"):
        parse_map(TINY_MAP.replace("..T.", "..X."), "tiny.map")
    with pytest.raises(ScenarioError, match="grid rows"):
        parse_map(TINY_MAP.replace("height 3", "height 5"))


def test_parse_scen_and_tiny_oracle():
    # (0,0) -> (3,0) by hand: (0,1) 1, diagonal to (1,2) sqrt 2 ((1,1) and (0,2) free), (2,2) 1;
    # the tree at (2,1) forbids both diagonals around it, so (3,2) 1, (3,1) 1, (3,0) 1: 5 + sqrt 2
    scen = "version 1\n0\ttiny.map\t4\t3\t0\t0\t3\t0\t6.41421356\n0\ttiny.map\t4\t3\t0\t2\t3\t2\t3.00000000\n"
    lines = parse_scen(scen)
    assert tuple(lines[0]) == ("tiny.map", 4, 3, 0, 0, 3, 0, pytest.approx(6.41421356))
    checked, mismatches = check(TINY_MAP, scen)
    assert checked == 2 and mismatches == []
    wrong = scen.replace("3.00000000", "2.90000000")
    assert [ln.optimal_length for ln, _ in check(TINY_MAP, wrong)[1]] == [2.9]


@pytest.mark.parametrize("name, stride", [
    ("random-32-32-10", 1),
    ("random-64-64-20", 1),
    ("den520d", 1),
    ("ost003d", 1),
    ("brc202d", 1),
])
def test_shared_benchmarks_agree(name, stride):
    map_text = (DATA / f"{name}.map").read_text()
    scen_text = (DATA / f"{name}-random-1.scen").read_text()
    checked, mismatches = check(map_text, scen_text, stride=stride)
    assert checked >= 90
    assert mismatches == []


def test_corner_cutting_would_be_caught():
    """The oracle can fail: allowing corner cutting gives shorter lengths on real maps."""
    from scipy.sparse.csgraph import dijkstra

    from reformation.coordinator.planning.geodesic import grid_graph

    blocked = parse_map((DATA / "random-32-32-10.map").read_text())
    lines = parse_scen((DATA / "random-32-32-10-random-1.scen").read_text())
    # corner-cutting graph: every diagonal between free cells
    h, w = blocked.shape
    free = ~blocked
    idx = np.arange(h * w).reshape(h, w)
    rows, cols, vals = [], [], []
    for dy, dx in ((1, 1), (1, -1), (-1, 1), (-1, -1)):
        ys, xs = np.nonzero(free)
        ok = (ys + dy >= 0) & (ys + dy < h) & (xs + dx >= 0) & (xs + dx < w)
        ys, xs = ys[ok], xs[ok]
        ok = free[ys + dy, xs + dx]
        rows.append(idx[ys[ok], xs[ok]])
        cols.append(idx[ys[ok] + dy, xs[ok] + dx])
        vals.append(np.full(ok.sum(), np.sqrt(2)))
    from scipy.sparse import coo_matrix

    g = grid_graph(blocked).tocoo()
    cut = coo_matrix((np.concatenate([g.data] + vals), (np.concatenate([g.row] + rows),
                     np.concatenate([g.col] + cols))), shape=g.shape).tocsr()
    shorter = 0
    for ln in lines[:100]:
        d = dijkstra(cut, indices=idx[ln.sy, ln.sx])[idx[ln.gy, ln.gx]]
        shorter += d < ln.optimal_length - 1e-6
    assert shorter > 10


def test_the_scenario_loader_reads_a_map_with_the_same_parser_flipped(tmp_path):
    from reformation.coordinator.scenarios.movingai import read_map, rows_to_blocked

    path = DATA / "random-32-32-10.map"
    assert (read_map(str(path)) == parse_map(path.read_text())[::-1]).all()
    assert (rows_to_blocked("s", "map.rows", [".@", ".."]) == [[False, False], [False, True]]).all()
    bad = tmp_path / "bad.map"
    bad.write_text(TINY_MAP.replace("G..S", "G..SS"))
    with pytest.raises(ScenarioError, match="map row 2"):
        read_map(str(bad))
