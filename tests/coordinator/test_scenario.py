"""Scenarios: every bad input names file, field and reason; built-ins and generators are right and reproducible."""

from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np
import pytest

from reformation.coordinator.scenario import (
    DEFAULT_SCENARIO,
    Scenario,
    builtin_names,
    load_scenario,
    scenario_from_text,
    write_scenario,
)
from reformation.coordinator.scenarios.generators import lattice_layout
from reformation.coordinator.scenarios.load import positions_equal
from reformation.coordinator.scenarios.model import dilate
from reformation.protocol.errors import ScenarioError
from tests.shared_data import MOVINGAI

REPO = Path(__file__).resolve().parents[2]


GOOD = """\
name = "tiny"
[map]
size = [10.0, 6.0]
resolution = 1.0
robot_radius = 0.5
obstacles = [[4.0, 0.0, 6.0, 4.0]]
[robots]
positions = [[1.5, 1.5], [1.5, 4.5], [8.5, 1.5]]
[targets]
positions = [[8.5, 4.5], [2.5, 2.5]]
"""


def write(tmp_path: Path, text: str, name: str = "s.toml") -> str:
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return str(path)


def replace(old: str, new: str) -> str:
    assert old in GOOD
    return GOOD.replace(old, new)


def error_of(tmp_path: Path, text: str) -> ScenarioError:
    path = write(tmp_path, text)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert info.value.source == path
    assert str(info.value).startswith(f"{path}: {info.value.field}: ")
    return info.value


def test_good_file_loads(tmp_path):
    scn = load_scenario(write(tmp_path, GOOD))
    assert isinstance(scn, Scenario)
    assert scn.name == "tiny" and scn.size == (10.0, 6.0)
    assert scn.robots.shape == (3, 2) and scn.targets.shape == (2, 2) and scn.obstacles.shape == (1, 4)
    assert scn.blocked is None
    grid = scn.grid()
    assert grid.blocked.shape == (6, 10)
    # the obstacle [4, 6] x [0, 4] grown by 0.5 m blocks columns 3..6 and rows 0..4
    assert grid.blocked[0:5, 3:7].all() and not grid.blocked[5, :].any() and not grid.blocked[:, 2].any()
    problem = scn.problem()
    assert np.array_equal(problem.robots, scn.robots) and problem.robot_radius == 0.5
    other = scn.problem(robots=[[0.5, 0.5], [9.5, 5.5]])
    assert other.robots.shape == (2, 2) and np.array_equal(other.targets, scn.targets)


def test_name_defaults_to_file_stem(tmp_path):
    scn = load_scenario(write(tmp_path, GOOD.replace('name = "tiny"\n', ""), name="my-map.toml"))
    assert scn.name == "my-map"


@pytest.mark.parametrize(
    "text, field, words",
    [
        (replace("[1.5, 4.5]", "[4.5, 2.5]"), "robots.positions[1]", "map.obstacles[0]"),
        (replace("[1.5, 4.5]", "[3.2, 2.5]"), "robots.positions[1]", "obstacle"),   # only in the grown margin
        (replace("[8.5, 4.5]", "[5.0, 1.0]"), "targets.positions[0]", "obstacle"),
        (replace("[8.5, 1.5]]", "[12.0, 1.5]]"), "robots.positions[2]", "outside the map"),
        (replace("[2.5, 2.5]]", "[2.5, -0.1]]"), "targets.positions[1]", "outside the map"),
        (replace("[1.5, 1.5], [1.5, 4.5], [8.5, 1.5]", "[1.5, 1.5]"), "robots", "1 robots for 2 targets"),
        (replace("[1.5, 4.5]", "[1.5, 1.5]"), "robots.positions[1]", "duplicate"),
        (replace("[1.5, 4.5]", "[1.5, 2.2]"), "robots.positions[1]", "overlaps robots.positions[0]"),
        (replace("[2.5, 2.5]]", "[8.5, 4.5]]"), "targets.positions[1]", "duplicate"),
        (replace("[[8.5, 4.5], [2.5, 2.5]]", "[]"), "targets", "no targets"),
        (replace("size = [10.0, 6.0]", 'size = "big"'), "map.size", "expected an array of 2 numbers"),
        (replace("resolution = 1.0", "resolution = true"), "map.resolution", "expected a number"),
        (replace("resolution = 1.0", "resolution = 0"), "map.resolution", "must be > 0"),
        (replace("robot_radius = 0.5", "robot_radius = -1"), "map.robot_radius", "must be >= 0"),
        (replace("[1.5, 4.5]", '[1.5, "a"]'), "robots.positions[1][1]", "expected a number"),
        (replace("[1.5, 4.5]", "[1.5, 4.5, 2.0]"), "robots.positions[1]", "array of 2 numbers"),
        (replace("positions = [[1.5, 1.5], [1.5, 4.5], [8.5, 1.5]]", "positions = 3"), "robots.positions",
         "expected an array"),
        (replace("[4.0, 0.0, 6.0, 4.0]", "[6.0, 0.0, 4.0, 4.0]"), "map.obstacles[0]", "x0 < x1"),
        (replace("[4.0, 0.0, 6.0, 4.0]", "[40.0, 0.0, 60.0, 4.0]"), "map.obstacles[0]", "outside the map"),
        (replace('name = "tiny"', "name = 3"), "name", "expected a string"),
        (replace('name = "tiny"', 'nmae = "tiny"'), "nmae", "unknown key"),
        (replace("resolution = 1.0", "resolution = 1.0\nradius = 2"), "map.radius", "unknown key"),
        (replace("[robots]", "[robots]\ncolour = 1"), "robots.colour", "unknown key"),
        (replace("robot_radius = 0.5\n", ""), "map.robot_radius", "missing"),
        (replace("size = [10.0, 6.0]\n", ""), "map.size", "missing"),
        (GOOD.split("[targets]")[0], "targets", "missing"),
        (replace("[robots]\n", "[robots]\ngenerate = {kind = \"normal\", count = 3}\n"), "robots", "exactly one"),
        (replace("[robots]", "[map]\n[robots]"), "line 7", "invalid TOML"),
    ],
)
def test_bad_input_names_file_field_and_reason(tmp_path, text, field, words):
    err = error_of(tmp_path, text)
    assert err.field.startswith(field), (err.field, str(err))
    assert words in err.reason, str(err)


def test_invalid_toml_names_the_line(tmp_path):
    err = error_of(tmp_path, GOOD.replace("resolution = 1.0", "resolution = = 1.0"))
    assert err.field == "line 4" and "invalid TOML" in err.reason


def test_unknown_key_inside_generator(tmp_path):
    text = replace("positions = [[1.5, 1.5], [1.5, 4.5], [8.5, 1.5]]",
                   'generate = {kind = "normal", count = 3, seed = 1, sigma = 2}')
    err = error_of(tmp_path, text)
    assert err.field == "robots.generate.sigma" and "unknown key" in err.reason
    err = error_of(tmp_path, text.replace('"normal"', '"spiral"').replace(", sigma = 2", ""))
    assert err.field == "robots.generate.kind" and "unknown generator" in err.reason
    err = error_of(tmp_path, text.replace("count = 3, ", "").replace(", sigma = 2", ""))
    assert err.field == "robots.generate.count" and err.reason == "missing"
    err = error_of(tmp_path, text.replace("count = 3", "count = 2.5").replace(", sigma = 2", ""))
    assert err.field == "robots.generate.count" and "integer" in err.reason
    err = error_of(tmp_path, text.replace('kind = "normal", ', "").replace(", sigma = 2", ""))
    assert err.field == "robots.generate.kind" and err.reason == "missing"
    err = error_of(tmp_path, replace("positions = [[1.5, 1.5], [1.5, 4.5], [8.5, 1.5]]", "generate = 5"))
    assert err.field == "robots.generate" and "expected a table" in err.reason


WALLED = """\
[map]
size = [12.0, 6.0]
resolution = 1.0
robot_radius = 0.0
obstacles = [[5.0, 0.0, 6.0, 6.0]]
[robots]
positions = [[1.5, 1.5], [2.5, 2.5], [9.5, 1.5]]
[targets]
positions = [TARGETS]
"""


def test_target_no_robot_can_reach(tmp_path):
    text = WALLED.replace("[9.5, 1.5]", "[3.5, 3.5]").replace("TARGETS", "[2.5, 4.5], [10.5, 3.5]")
    err = error_of(tmp_path, text)
    assert err.field == "targets.positions[1]" and "no robot can reach it" in err.reason


def test_region_with_more_targets_than_robots(tmp_path):
    text = WALLED.replace("TARGETS", "[0.5, 0.5], [10.5, 3.5], [10.5, 4.5]")
    err = error_of(tmp_path, text)
    assert err.field == "targets.positions[2]" and "holds 1 robot" in err.reason
    # with both targets in reach of enough robots it loads
    load_scenario(write(tmp_path, WALLED.replace("TARGETS", "[0.5, 0.5], [10.5, 3.5]")))


def test_diagonal_gap_is_not_a_passage(tmp_path):
    # two blocked cells touching at a corner: no corner cutting, so the right part is cut off
    text = """\
    [map]
    rows = ["..@...", "..@...", "@@@...", "...@@@", "...@..", "...@.."]
    resolution = 1.0
    robot_radius = 0.0
    [robots]
    positions = [[0.5, 5.5], [1.5, 5.5]]
    [targets]
    positions = [[5.5, 0.5]]
    """
    err = error_of(tmp_path, text)
    assert err.field == "targets.positions[0]" and "no robot can reach it" in err.reason


def test_inline_rows_orientation_and_round_trip(tmp_path):
    text = """\
    [map]
    rows = ["@...", "...."]
    resolution = 2.0
    robot_radius = 0.0
    [robots]
    positions = [[1.0, 1.0]]
    [targets]
    positions = [[7.0, 3.0]]
    """
    scn = load_scenario(write(tmp_path, text))
    assert scn.size == (8.0, 4.0)
    assert scn.blocked.shape == (2, 4) and scn.blocked[1, 0] and scn.blocked.sum() == 1  # top row is high y
    err = error_of(tmp_path, text.replace('"@...", "...."', '"@...", "..."'))
    assert err.field == "map.rows[1]"
    err = error_of(tmp_path, text.replace("[7.0, 3.0]", "[1.0, 3.0]"))
    assert err.field == "targets.positions[0]" and "blocked" in err.reason
    back = scenario_from_text(scn.to_toml())
    assert positions_equal(scn, back)


def test_dilate_matches_rectangle_growth():
    blocked = np.zeros((9, 9), dtype=bool)
    blocked[4, 4] = True
    assert dilate(blocked, 1).sum() == 9 and dilate(blocked, 2).sum() == 25
    assert dilate(blocked, 1)[3:6, 3:6].all()


def test_movingai_import_and_radius_growth(tmp_path):
    mapfile = tmp_path / "m.map"
    mapfile.write_text("type octile\nheight 3\nwidth 5\nmap\n.....\n..@..\n.....\n")
    base = """\
    [map]
    movingai = "m.map"
    resolution = 1.0
    robot_radius = RADIUS
    [robots]
    positions = [[0.5, 0.5], [4.5, 2.5]]
    [targets]
    positions = [[4.5, 0.5]]
    """
    scn = load_scenario(write(tmp_path, base.replace("RADIUS", "0.0")))
    assert scn.size == (5.0, 3.0) and scn.blocked.sum() == 1 and scn.grid().blocked.sum() == 1
    grown = load_scenario(write(tmp_path, base.replace("RADIUS", "0.4")))
    assert grown.grid().blocked.sum() == 9      # any radius > 0 grows a cell by one ring
    err = error_of(tmp_path, base.replace("RADIUS", "0.0").replace("m.map", "missing.map"))
    assert err.field == "map.movingai" and "cannot read" in err.reason


@pytest.mark.parametrize("k", [1, 2, 3])
@pytest.mark.parametrize("targets, robots", [(26, 29), (36, 39), (46, 50)])
def test_builtins_have_table1_sizes_and_free_points(k, targets, robots):
    scn = load_scenario(f"paper-{k}:{targets}x{robots}")
    assert scn.name == f"paper-{k}:{targets}x{robots}"
    assert scn.size == (400.0, 100.0) and scn.resolution == 1.0 and scn.robot_radius == 0.5
    assert scn.robots.shape == (robots, 2) and scn.targets.shape == (targets, 2)
    grid = scn.grid()
    for pts in (scn.robots, scn.targets):
        cells = grid.cells_of(pts)
        assert not grid.blocked[cells[:, 1], cells[:, 0]].any()
        assert len({tuple(c) for c in cells.tolist()}) == len(pts)
        gaps = np.linalg.norm(pts[:, None] - pts[None], axis=2) + np.eye(len(pts)) * 1e9
        assert gaps.min() >= 2 * scn.robot_radius


def test_builtin_layouts_differ_as_in_the_paper():
    obstacles = {k: load_scenario(f"paper-{k}").obstacles for k in (1, 2, 3)}
    area = {k: ((o[:, 2] - o[:, 0]) * (o[:, 3] - o[:, 1])) for k, o in obstacles.items()}
    assert len(obstacles[2]) < len(obstacles[1]) < len(obstacles[3])
    assert area[2].mean() > area[1].mean() > area[3].mean()


def test_builtins_have_some_straight_segments_through_obstacles():
    scn = load_scenario("paper-1:46x50")
    grid = scn.grid()
    s = np.linspace(0.0, 1.0, 400)[:, None]
    hits = 0
    for target in scn.targets:
        robot = scn.robots[np.argmin(np.linalg.norm(scn.robots - target, axis=1))]
        cells = grid.cells_of(robot + s * (target - robot))
        hits += bool(grid.blocked[cells[:, 1], cells[:, 0]].any())
    assert 0 < hits < len(scn.targets) // 2


def test_builtins_are_deterministic_and_bare_name_is_26x29():
    a, b = load_scenario("paper-2"), load_scenario("paper-2:26x29")
    assert a.name == b.name == "paper-2:26x29" and a.source == "paper-2"
    assert positions_equal(a, b)
    assert DEFAULT_SCENARIO == "paper-1"
    assert "paper-3:46x50" in builtin_names() and len(builtin_names()) == 9
    other = load_scenario("paper-1:10x12")
    assert other.robots.shape == (12, 2) and other.targets.shape == (10, 2)


@pytest.mark.parametrize("spec, field", [("paper-1:30x20", "robots"), ("paper-4", "scenario"),
                                         ("paper-1:0x5", "targets"), ("nothing-here", "scenario"),
                                         ("missing.toml", "file")])
def test_bad_specs(spec, field):
    with pytest.raises(ScenarioError) as info:
        load_scenario(spec)
    assert info.value.source == spec and info.value.field == field


GENERATED = """\
[map]
size = [60.0, 30.0]
resolution = 1.0
robot_radius = 0.5
obstacles = [[20.0, 5.0, 30.0, 25.0]]
[robots]
generate = { kind = "normal", count = 40, mean = [25.0, 15.0], std = [12.0, 6.0], seed = SEED }
[targets]
generate = { kind = "lattice", count = 30, region = [2.0, 2.0, 58.0, 28.0] }
"""


def test_generators_are_seeded_and_reproducible():
    a = scenario_from_text(GENERATED.replace("SEED", "3"))
    b = scenario_from_text(GENERATED.replace("SEED", "3"))
    c = scenario_from_text(GENERATED.replace("SEED", "4"))
    assert np.array_equal(a.robots, b.robots) and np.array_equal(a.targets, b.targets)
    assert not np.array_equal(a.robots, c.robots)
    assert np.array_equal(a.targets, c.targets)            # the formation has no randomness
    grid = a.grid()
    for pts in (a.robots, a.targets):
        cells = grid.cells_of(pts)
        assert not grid.blocked[cells[:, 1], cells[:, 0]].any()
        assert len({tuple(c) for c in cells.tolist()}) == len(pts)


def test_normal_generator_redraws_out_of_obstacles():
    # the mean sits inside the obstacle: a plain normal would put about a third of the robots there
    scn = scenario_from_text(GENERATED.replace("SEED", "1"))
    inside = ((scn.robots[:, 0] > 19.5) & (scn.robots[:, 0] < 30.5)
              & (scn.robots[:, 1] > 4.5) & (scn.robots[:, 1] < 25.5))
    assert not inside.any() and len(scn.robots) == 40


def test_lattice_is_uniform_rows():
    pts = lattice_layout(26, (10.0, 10.0, 390.0, 90.0))
    assert pts.shape == (26, 2)
    rows = np.unique(pts[:, 1])
    assert len(rows) == 2
    xs = np.sort(pts[pts[:, 1] == rows[0], 0])
    assert np.allclose(np.diff(xs), np.diff(xs)[0])
    assert len(np.unique(lattice_layout(46, (0.0, 0.0, 400.0, 100.0))[:, 1])) == 3


def test_generator_that_cannot_fit(tmp_path):
    text = GENERATED.replace("SEED", "1").replace("count = 40", "count = 5000")
    err = error_of(tmp_path, text)
    assert err.field == "robots.generate" and "cannot place" in err.reason


def test_to_toml_round_trip_and_write(tmp_path):
    for spec in ("paper-3:36x39", str(REPO / "scenarios" / "example.toml")):
        scn = load_scenario(spec)
        path = tmp_path / "out.toml"
        write_scenario(scn, path)
        back = load_scenario(str(path))
        assert positions_equal(scn, back) and back.name == scn.name
        assert scn.text == scn.to_toml()


def test_shipped_scenarios_load():
    files = sorted((REPO / "scenarios").glob("*.toml"))
    assert {p.stem for p in files} >= {"small-crossing", "example"}
    for path in files:
        load_scenario(str(path))
    small = load_scenario("small-crossing")
    assert small.robots.shape == (6, 2) and small.targets.shape == (5, 2)


def test_movingai_spec_generates_reachable_points():
    scn = load_scenario(f"movingai:{MOVINGAI / 'random-32-32-10.map'}:8x10")
    assert scn.size == (32.0, 32.0) and scn.robot_radius == 0.0
    assert scn.robots.shape == (10, 2) and scn.targets.shape == (8, 2)
    assert scn.blocked is not None and scn.blocked.sum() > 0


def _same_partition(a: np.ndarray, b: np.ndarray) -> bool:
    free = a > 0
    if not ((b > 0) == free).all():
        return False
    pairs = np.unique(np.stack([a[free], b[free]]), axis=1)
    return len(np.unique(pairs[0])) == pairs.shape[1] == len(np.unique(pairs[1]))


def test_region_labels_match_ndimage():
    from scipy import ndimage

    from reformation.coordinator.scenarios.regions import label_free, largest_free_region

    rng = np.random.default_rng(5)
    for _ in range(200):
        ny, nx = rng.integers(1, 25, size=2)
        blocked = rng.random((ny, nx)) < rng.uniform(0.0, 0.8)
        ours, n_ours = label_free(blocked)
        ref, n_ref = ndimage.label(~blocked)
        assert n_ours == n_ref and _same_partition(ours, ref)
    maze = MOVINGAI / "den520d.map"
    from reformation.coordinator.scenarios.movingai import read_map

    blocked = read_map(str(maze))
    ours, n = label_free(blocked)
    ref, n_ref = ndimage.label(~blocked)
    assert n == n_ref and _same_partition(ours, ref)
    # diagonal-only contact does not connect
    diag = np.array([[False, True], [True, False]])
    assert label_free(diag)[1] == 2 and largest_free_region(diag).sum() == 1
