"""Two runs started at once: the port one chose is taken by the other's router before its own binds."""

from __future__ import annotations

import socket

import pytest

from reformation.runtime.processes import LaunchError, listens_on
from reformation.runtime.session import RunConfig, RunSession
from tests.harness import SMALL, new_run_id

pytestmark = [pytest.mark.processes, pytest.mark.timeout(180)]


def _taken(port: int) -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)    # as a router binds: past TIME_WAIT of earlier runs
    s.bind(("127.0.0.1", port))
    s.listen()
    return s


def test_a_port_taken_as_the_run_starts_moves_its_router_and_the_run_completes(tmp_path):
    session = RunSession(RunConfig(scenario=SMALL, run_id=new_run_id("race"), robots=6, out_dir=tmp_path))
    chosen = session.port
    other = _taken(chosen)          # another run's router, bound after our check
    try:
        session.start()
        assert session.port != chosen and session.endpoint == f"tcp/127.0.0.1:{session.port}"
        router = next(c for c in session.procs.children if c.name == "router" and c.proc.poll() is None)
        assert listens_on(router.proc.pid, session.port)
        outcome = session.follow()
        assert outcome.phase == "complete", outcome.detail
    finally:
        session.finish()
        other.close()


def test_a_port_the_user_gave_that_is_taken_is_a_clear_error(tmp_path):
    session = RunSession(RunConfig(scenario=SMALL, run_id=new_run_id("race"), robots=6, out_dir=tmp_path))
    port = session.port
    session = RunSession(RunConfig(scenario=SMALL, run_id=new_run_id("race"), robots=6, out_dir=tmp_path, port=port))
    other = _taken(port)
    try:
        with pytest.raises(LaunchError, match=f"port {port} is taken by another process"):
            session.start()
    finally:
        session.finish()
        other.close()
