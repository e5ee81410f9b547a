"""``reform bench`` lists every benchmark, and each one takes ``--help`` through it."""

from __future__ import annotations

import subprocess
import sys

import pytest

from reformation.commands.bench import BENCHES


def _reform(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "reformation", *args], capture_output=True, text=True, timeout=120)


@pytest.mark.processes
def test_reform_bench_lists_every_benchmark_and_each_has_help():
    listing = _reform("bench")
    assert listing.returncode == 0
    names = [line.split()[0] for line in listing.stdout.splitlines()[1:]]
    assert names == list(BENCHES) and {"robots", "dashboard", "analysis", "runtime", "scale"} <= set(names)
    for name in BENCHES:
        done = _reform("bench", name, "--help")
        assert done.returncode == 0 and f"reform bench {name}" in done.stdout, (name, done.stderr[-500:])
    wrong = _reform("bench", "nonesuch")
    assert wrong.returncode == 2 and "invalid choice" in wrong.stderr and "Traceback" not in wrong.stderr
