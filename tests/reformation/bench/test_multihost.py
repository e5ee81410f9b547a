"""``reform bench multihost``: a run over four network namespaces with the README's multi-host commands.

Where namespaces can be made (root and iproute2) the run must complete with no
contact and nobody lost, and every namespace it made must be gone afterwards;
where they cannot, the command must say so and exit 0 without a result, and the test is reported skipped.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from reformation.bench.multihost import unavailable
from tests.harness import ROOT

pytestmark = [pytest.mark.processes, pytest.mark.timeout(400)]


def _namespaces() -> set[str]:
    done = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True, timeout=30)
    return {line.split()[0] for line in done.stdout.splitlines() if line.strip()}


@pytest.mark.parametrize("secure", [False, True], ids=["trusted-network", "secured"])
def test_multihost_run_completes_across_namespaces_and_leaves_none_behind(tmp_path, secure):
    why = unavailable()
    cmd = [sys.executable, "-m", "reformation", "bench", "multihost", "--scenario", "paper-1:8x10",
           "--out-dir", str(tmp_path), "--timeout", "240", "--json", *(["--secure"] if secure else [])]
    before = _namespaces() if why is None else set()
    done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=360)
    if why is not None:
        assert done.returncode == 0, done.stderr
        assert "not run" in done.stdout and "No result is claimed" in done.stdout
        pytest.skip(f"network namespaces cannot be made here ({why}); the bench said so and claimed no result")
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    f = json.loads(done.stdout.strip().splitlines()[-1])
    assert f["complete"] and f["collisions"] == 0 and f["robots_lost"] == []
    assert f["fleet_exit"] == {"fleet-a": 0, "fleet-b": 0}
    assert f["messages_missing"] == 0
    # the README's commands, as given, one namespace per host
    if secure:
        assert f["secured"] and "reform router --zenoh-config" in f["commands"]["router"]
        assert all("--coordinator-key" in f["commands"][n] for n in ("fleet-a", "fleet-b"))
        assert "--signing-key" in f["commands"]["coordinator"]
        logs = list((tmp_path / "logs").rglob("robot-*.log"))
        assert len(logs) == 10 and not any("not checked" in p.read_text() for p in logs)   # every robot checks
    else:
        assert "reform router --listen tcp/0.0.0.0:7447" in f["commands"]["router"]
        assert all("--connect tcp/10.77.0.1:7447" in f["commands"][n] for n in ("recorder", "fleet-a", "fleet-b",
                                                                               "coordinator"))
    assert _namespaces() == before, "namespaces left behind"
