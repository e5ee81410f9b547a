"""`reform run` takes the well-known port when free, so `reform tui` finds it without --connect."""

import socket
import subprocess
import sys

import pytest

from reformation.protocol.endpoints import free_port, port_is_free


def test_port_is_free_sees_a_listener():
    port = free_port()
    assert port_is_free(port)
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", port))
        s.listen()
        assert not port_is_free(port)


@pytest.mark.processes
def test_tui_without_endpoint_and_without_a_run_says_so():
    from reformation.protocol.bus import DEFAULT_PORT

    assert port_is_free(DEFAULT_PORT), "this test needs nothing listening on the default port"
    proc = subprocess.run([sys.executable, "-m", "reformation", "tui", "--discover-s", "1"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 1
    assert "no router on tcp/127.0.0.1:7447" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_connections_lingering_in_time_wait_do_not_make_a_port_look_taken():
    port = free_port()
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as server:
        server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        server.bind(("127.0.0.1", port))
        server.listen()
        client = socket.create_connection(("127.0.0.1", port), timeout=5)
        conn, _ = server.accept()
        conn.close()          # the server side closes first: its end lingers in TIME_WAIT
        client.close()
    assert port_is_free(port)
