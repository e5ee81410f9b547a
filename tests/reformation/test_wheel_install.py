"""A non-editable install (a built wheel, outside the repository) plans every built-in and
shipped scenario: the shipped TOML files travel as package data, and the distribution claims
only the import name ``reformation``."""

from __future__ import annotations

import os
import subprocess
import sys
import zipfile
from pathlib import Path

from reformation.coordinator.scenarios import builtin_names

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = sorted(p.stem for p in (ROOT / "scenarios").glob("*.toml"))


def _run(args, **kwargs):
    done = subprocess.run(args, capture_output=True, text=True, timeout=240, **kwargs)
    assert done.returncode == 0, f"{args}\n{done.stdout}\n{done.stderr}"
    return done


def test_a_wheel_installed_elsewhere_plans_every_builtin_and_shipped_scenario(tmp_path):
    assert "small-crossing" in SHIPPED and len(SHIPPED) >= 5
    wheels = tmp_path / "wheels"
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(wheels), str(ROOT)])
    (wheel,) = wheels.glob("reformation-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    for stem in SHIPPED:
        assert f"reformation/coordinator/scenarios/shipped/{stem}.toml" in names
    top = {n.split("/")[0] for n in names if ".dist-info/" not in n}
    assert top == {"reformation"}, top
    assert any(n.endswith(".dist-info/licenses/LICENSE") for n in names), names

    target = tmp_path / "site"
    _run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(target), str(wheel)])
    work = tmp_path / "elsewhere"          # no scenarios/ here, and not the repository
    work.mkdir()
    env = dict(os.environ, PYTHONPATH=str(target))
    where = _run([sys.executable, "-c", (
        "import importlib.util\n"
        "from reformation import agents, coordinator, protocol, tui\n"
        "import reformation\n"
        "from reformation.coordinator.scenarios.load import shipped_names\n"
        "assert not any(importlib.util.find_spec(n) for n in ('agents', 'coordinator', 'protocol', 'tui'))\n"
        "print(*[m.__file__ for m in (agents, coordinator, protocol, tui, reformation)], sep='\\n')\n"
        "print(' '.join(shipped_names()))")], cwd=work, env=env).stdout.splitlines()
    for module_file in where[:-1]:
        assert Path(module_file).resolve().is_relative_to(target.resolve()), module_file
    assert where[-1].split() == SHIPPED

    reform = target / "bin" / "reform"
    for name in builtin_names() + SHIPPED:
        out = _run([sys.executable, str(reform), "plan", name], cwd=work, env=env).stdout
        first = out.splitlines()[0].split()
        assert first[0] == "scenario" and first[1].startswith(name), out
