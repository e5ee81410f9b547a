"""Where scenarios come from: a TOML file, a built-in name, or ``movingai:<map>[:TxR]``."""

from __future__ import annotations

import os
import re
import tomllib
from importlib import resources
from pathlib import Path
from urllib.parse import parse_qs, quote, urlencode

import numpy as np

from reformation.coordinator.scenarios import builtins
from reformation.coordinator.scenarios.model import Scenario, expanded_grid
from reformation.coordinator.scenarios.parse import build_checked, scenario_from_data
from reformation.protocol.errors import ScenarioError

MOVINGAI_PREFIX = "movingai:"
MOVINGAI_DEFAULT_SIZE = (20, 24)       # targets x robots generated on an imported map
_SIZE_SUFFIX = re.compile(r":(\d+)x(\d+)$")
# The shipped scenario files, package data of coordinator.scenarios (the repository's
# scenarios/ is a link to this folder), for bare names such as "small-crossing".
SHIPPED_DIR = "shipped"


def _shipped_root():
    return resources.files("reformation.coordinator.scenarios") / SHIPPED_DIR


def shipped_names() -> list[str]:
    """Names of the scenario files shipped with the package (``small-crossing``, ...)."""
    return sorted(entry.name.removesuffix(".toml") for entry in _shipped_root().iterdir()
                  if entry.name.endswith(".toml") and entry.is_file())


def load_shipped(name: str) -> Scenario | None:
    """The shipped scenario ``name`` (with or without ``.toml``), or None if there is none."""
    resource = _shipped_root() / (name if name.endswith(".toml") else f"{name}.toml")
    if not resource.is_file():
        return None
    with resources.as_file(resource) as path:
        return load_file(str(path))


def scenario_from_text(text: str, source: str = "<text>", *, base_dir: str = ".") -> Scenario:
    """Parse TOML text; invalid TOML names the line."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        message = str(exc)
        line = re.search(r"line (\d+)", message)
        field = f"line {line.group(1)}" if line else "toml"
        raise ScenarioError(source, field, f"invalid TOML: {message}") from None
    stem = Path(source).stem if source not in ("<text>", "") else "scenario"
    return scenario_from_data(data, source, base_dir=base_dir, default_name=stem)


def load_file(path: str) -> Scenario:
    try:
        raw = Path(path).read_bytes()
    except OSError as exc:
        raise ScenarioError(path, "file", f"cannot read: {exc.strerror or exc}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError(path, "file", f"not UTF-8 text: {exc.reason} at byte {exc.start}") from None
    return scenario_from_text(text, path, base_dir=os.path.dirname(os.path.abspath(path)))


SCEN_KEYS = ("scen", "agents", "bucket")


def scen_spec(map_path: str, scen: str, agents: int, bucket: int | None = None) -> str:
    """The one-string spec of a MovingAI ``.scen`` scenario, as ``reform plan|run MAP --scen F --agents N``
    passes it on to the run's processes: ``movingai:<map>?scen=<file>&agents=N[&bucket=B]`` (absolute paths)."""
    query = {"scen": os.path.abspath(scen), "agents": str(agents)}
    if bucket is not None:
        query["bucket"] = str(bucket)
    return f"{MOVINGAI_PREFIX}{os.path.abspath(map_path)}?{urlencode(query, quote_via=quote, safe='/')}"


def _scen_query(spec: str, query: str) -> tuple[str, int, int | None]:
    """(scen path, agents, bucket or None) of a spec's ``?scen=...&agents=N[&bucket=B]``."""
    fields = parse_qs(query, keep_blank_values=True)
    unknown = sorted(set(fields) - set(SCEN_KEYS))
    if unknown:
        raise ScenarioError(spec, unknown[0], f"unknown key (allowed: {', '.join(SCEN_KEYS)})")
    for key in ("scen", "agents"):
        if key not in fields:
            raise ScenarioError(spec, f"--{key}", "missing (a .scen scenario needs --scen FILE and --agents N)")

    def whole(key: str) -> int:
        text = fields[key][-1]
        try:
            return int(text)
        except ValueError:
            raise ScenarioError(spec, f"--{key}", f"{text!r}: not a whole number") from None

    return fields["scen"][-1], whole("agents"), whole("bucket") if "bucket" in fields else None


def load_movingai_scen(spec: str, map_path: str, query: str) -> Scenario:
    """``movingai:<map>?scen=F&agents=N[&bucket=B]``: the map's cells, robot radius 0, robots at the first N
    starts of F and targets at its first N goals (of bucket B when given), in the order of the file."""
    from reformation.coordinator.scenarios.movingai import read_map, scen_points

    scen, agents, bucket = _scen_query(spec, query)
    blocked = read_map(map_path, spec)
    robots, targets = scen_points(blocked, scen, agents, bucket)
    size = (float(blocked.shape[1]), float(blocked.shape[0]))
    obstacles = np.zeros((0, 4))
    grid = expanded_grid(size, 1.0, 0.0, obstacles, blocked)
    label = f"{Path(map_path).stem}:{Path(scen).stem}:{agents}" + (f":bucket{bucket}" if bucket is not None else "")
    return build_checked(scen, f"movingai:{label}", size, 1.0, 0.0, obstacles, blocked, grid, robots, targets,
                         "starts", "goals")


def load_movingai(spec: str) -> Scenario:
    """``movingai:<map>[:TxR]``: the map's cells, robot radius 0, generated robots and targets.

    Radius 0 because the map's corridors already encode clearance (one cell per
    robot, as in the MovingAI benchmarks); robots scatter by a normal around the
    centre, targets form a lattice over the whole map (both in its largest region).
    """
    rest = spec[len(MOVINGAI_PREFIX):]
    if "?" in rest and not os.path.exists(rest):
        map_part, query = rest.split("?", 1)
        return load_movingai_scen(spec, map_part, query)
    n_targets, n_robots = MOVINGAI_DEFAULT_SIZE
    size = _SIZE_SUFFIX.search(rest)
    if size and not os.path.exists(rest):
        n_targets, n_robots = int(size.group(1)), int(size.group(2))
        rest = rest[: size.start()]
    if not rest:
        raise ScenarioError(spec, "scenario", "give a map path: movingai:<file.map>[:TxR]")
    path = os.path.abspath(rest)
    data = {
        "name": f"movingai:{Path(rest).stem}:{n_targets}x{n_robots}",
        "map": {"movingai": path, "resolution": 1.0, "robot_radius": 0.0},
        "robots": {"generate": {"kind": "normal", "count": n_robots, "seed": 0}},
        "targets": {"generate": {"kind": "lattice", "count": n_targets}},
    }
    return scenario_from_data(data, spec)


def load_scenario(spec: str) -> Scenario:
    """A TOML path, ``paper-K[:TxR]``, ``movingai:<map>[:TxR]``, or a name in ``scenarios/``."""
    spec = str(spec)
    if spec.startswith(MOVINGAI_PREFIX):
        return load_movingai(spec)
    if builtins.is_builtin(spec):
        return builtins.load_builtin(spec)
    if os.path.exists(spec):
        return load_file(spec)
    if os.sep not in spec and "/" not in spec:
        shipped = load_shipped(spec)
        if shipped is not None:
            return shipped
    if spec.endswith(".toml"):
        raise ScenarioError(spec, "file", "no such file")
    raise ScenarioError(spec, "scenario", "not a file, a built-in (paper-1, paper-2, paper-3 with optional "
                        ":TxR) or movingai:<file.map>")


def write_scenario(scn: Scenario, path: str | os.PathLike) -> None:
    """Write the scenario as self-contained TOML (explicit positions)."""
    Path(path).write_text(scn.to_toml(), encoding="utf-8")


def positions_equal(a: Scenario, b: Scenario) -> bool:
    """Same map, robots and targets (for round-trip checks)."""
    same_blocked = (a.blocked is None and b.blocked is None) or (
        a.blocked is not None and b.blocked is not None and np.array_equal(a.blocked, b.blocked))
    return (a.size == b.size and a.resolution == b.resolution and a.robot_radius == b.robot_radius
            and np.array_equal(a.obstacles, b.obstacles) and np.array_equal(a.robots, b.robots)
            and np.array_equal(a.targets, b.targets) and same_blocked)
