"""Where scenarios come from: a TOML file, a built-in name, or ``movingai:<map>[:TxR]``."""

from __future__ import annotations

import os
import re
import tomllib
from importlib import resources
from pathlib import Path

import numpy as np

from reformation.coordinator.scenarios import builtins
from reformation.coordinator.scenarios.model import Scenario
from reformation.coordinator.scenarios.parse import scenario_from_data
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


def load_movingai(spec: str) -> Scenario:
    """``movingai:<map>[:TxR]``: the map's cells, robot radius 0, generated robots and targets.

    Radius 0 because the map's corridors already encode clearance (one cell per
    robot, as in the MovingAI benchmarks); robots scatter by a normal around the
    centre, targets form a lattice over the whole map (both in its largest region).
    """
    rest = spec[len(MOVINGAI_PREFIX):]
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
