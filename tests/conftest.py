"""Fixtures every test folder shares: free loopback ports, buses that close themselves, no leftover children,
and the two tiers: a test that starts an OS process is marked ``processes`` (``make test-fast`` leaves
those out), and one that starts a process without the mark fails, so the fast tier stays in-process.

Helpers that are not fixtures (bounded waits, the readiness handshake) live in
:mod:`tests.waiting`, so a test module imports them by name.
"""

from __future__ import annotations

import subprocess
import time
from pathlib import Path

import psutil
import pytest

from reformation.protocol.endpoints import default_endpoint, free_port

# Folders whose tests must leave no child process behind (checked after every test).
_NO_LEFTOVERS = ("protocol", "tui", "agents")
_CHILD_GRACE_S = 5.0


def free_endpoint(host: str = "127.0.0.1") -> str:
    """``tcp/127.0.0.1:PORT`` on a free port."""
    return default_endpoint(free_port(host), host)


@pytest.fixture
def endpoint() -> str:
    """A free loopback endpoint for this test's hub."""
    return free_endpoint()


class Buses:
    """Opens :class:`protocol.bus.Bus` objects for one test and closes every one at teardown."""

    def __init__(self, endpoint: str):
        self.endpoint = endpoint
        self._open: list = []

    def hub(self, run: str, sender: str = "hub", *, mode: str = "peer"):
        """A bus listening on the test's endpoint (a peer, or a router with ``mode="router"``)."""
        from reformation.protocol.bus import Bus, BusConfig

        return self._keep(Bus(BusConfig(mode=mode, listen=(self.endpoint,)), run, sender))

    def client(self, run: str, sender: str = "client"):
        """A client of the hub."""
        from reformation.protocol.bus import Bus, BusConfig

        return self._keep(Bus(BusConfig(mode="client", connect=(self.endpoint,)), run, sender))

    def _keep(self, bus):
        self._open.append(bus)
        return bus

    def close(self) -> None:
        for bus in reversed(self._open):
            bus.close()      # idempotent: a test may have closed it already
        self._open.clear()


@pytest.fixture
def buses(endpoint):
    """Open hubs and clients on a fresh endpoint; all closed when the test ends."""
    b = Buses(endpoint)
    try:
        yield b
    finally:
        b.close()


@pytest.fixture
def hub_and_client(buses, request):
    """A listening hub and a client of it on run ``RUN`` of the test module (default ``t1``)."""
    run = getattr(request.module, "RUN", "t1")
    hub = buses.hub(run)
    client = buses.client(run)
    return hub, client


_spawned: list[list[str]] = []     # command lines started (subprocess.Popen) during the running test
_popen_init = subprocess.Popen.__init__


def _counting_init(self, args, *rest, **kw):
    _spawned.append([str(a) for a in args] if isinstance(args, (list, tuple)) else [str(args)])
    _popen_init(self, args, *rest, **kw)


def pytest_configure(config) -> None:
    subprocess.Popen.__init__ = _counting_init


def pytest_unconfigure(config) -> None:
    subprocess.Popen.__init__ = _popen_init


@pytest.fixture(autouse=True)
def in_its_tier(request):
    """A test that starts a process must say so (``@pytest.mark.processes``): it is not in the fast tier."""
    _spawned.clear()
    yield
    if _spawned and request.node.get_closest_marker("processes") is None:
        first = " ".join(_spawned[0])[:120]
        pytest.fail(f"started {len(_spawned)} process(es) (first: {first}) without the 'processes' mark")


def _in_checked_folder(path: Path) -> bool:
    parts = path.resolve().parts
    return len(parts) >= 3 and parts[-3] == "tests" and parts[-2] in _NO_LEFTOVERS


@pytest.fixture(autouse=True)
def no_leftover_children(request):
    """Fail a test (of the folders above) that leaves a child process running; kill what it left."""
    if not _in_checked_folder(Path(str(request.node.path))):
        yield
        return
    me = psutil.Process()
    before = {p.pid for p in me.children(recursive=True)}
    yield
    deadline = time.monotonic() + _CHILD_GRACE_S
    while True:
        left = [p for p in me.children(recursive=True) if p.pid not in before and _running(p)]
        if not left or time.monotonic() >= deadline:
            break
        time.sleep(0.05)
    if left:
        names = ", ".join(f"{p.pid} ({' '.join(_cmdline(p))[:80]})" for p in left)
        for p in left:
            try:
                p.kill()
            except psutil.NoSuchProcess:
                pass
        psutil.wait_procs(left, timeout=5)
        pytest.fail(f"child processes still running {_CHILD_GRACE_S:g} s after the test: {names}")


def _running(p: psutil.Process) -> bool:
    try:
        return p.status() != psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return False


def _cmdline(p: psutil.Process) -> list[str]:
    try:
        return p.cmdline()
    except psutil.Error:
        return ["?"]
