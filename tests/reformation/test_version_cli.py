"""`reform --version` reports the installed distribution's version, read from its metadata."""

from __future__ import annotations

import subprocess
import sys
import tomllib
from importlib.metadata import version
from pathlib import Path

import numpy
import pytest

from reformation.cli import package_version

ROOT = Path(__file__).resolve().parents[2]


def test_version_comes_from_package_metadata():
    assert package_version("numpy") == numpy.__version__
    assert package_version() == version("reformation")
    declared = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]
    assert package_version() == declared


def test_a_distribution_that_is_not_installed_falls_back():
    assert package_version("reformation-no-such-distribution") == "unknown"


@pytest.mark.processes
def test_reform_version_prints_it():
    done = subprocess.run([sys.executable, "-m", "reformation", "--version"], capture_output=True,
                          text=True, timeout=60, check=True)
    assert done.stdout.strip() == f"reformation {version('reformation')}"
