"""A non-editable install (a built wheel, into a fresh venv, outside the repository) plans every built-in and
shipped scenario: the shipped TOML files travel as package data, and the distribution claims
only the import name ``reformation``."""

from __future__ import annotations

import os
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

from reformation.coordinator.scenarios import builtin_names

pytestmark = pytest.mark.processes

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

    # a fresh venv (not this one: its editable install stays out); the dependencies, already built here, come
    # from this environment's site-packages as a plain path (its .pth files, the editable finder's, are not read)
    venv = tmp_path / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", str(venv)])
    python = venv / "bin" / "python"
    site = Path(_run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"]).stdout.strip())
    here = [p for p in sys.path if p.endswith("site-packages") and Path(p).is_dir()]
    (site / "dependencies-from-the-test.pth").write_text("\n".join(here) + "\n")
    _run([sys.executable, "-m", "pip", "--python", str(python), "install", "--no-deps", "-q", str(wheel)])
    work = tmp_path / "elsewhere"          # no scenarios/ here, and not the repository
    work.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    where = _run([str(python), "-c", (
        "import importlib.util\n"
        "from reformation import agents, coordinator, protocol, tui\n"
        "import reformation\n"
        "from reformation.coordinator.scenarios.load import shipped_names\n"
        "assert not any(importlib.util.find_spec(n) for n in ('agents', 'coordinator', 'protocol', 'tui'))\n"
        "print(*[m.__file__ for m in (agents, coordinator, protocol, tui, reformation)], sep='\\n')\n"
        "print(' '.join(shipped_names()))")], cwd=work, env=env).stdout.splitlines()
    for module_file in where[:-1]:
        assert Path(module_file).resolve().is_relative_to(site.resolve()), module_file
    assert where[-1].split() == SHIPPED

    reform = venv / "bin" / "reform"
    version = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]
    assert _run([str(reform), "--version"], cwd=work, env=env).stdout.strip() == f"reformation {version}"
    for name in builtin_names() + SHIPPED:
        out = _run([str(reform), "plan", name], cwd=work, env=env).stdout
        first = out.splitlines()[0].split()
        assert first[0] == "scenario" and first[1].startswith(name), out
