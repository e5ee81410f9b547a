"""Zenoh endpoints (``tcp/127.0.0.1:7447``, ``tls/[::]:7448#iface=eth0``) and free ports, defined once.

- ``Endpoint``: protocol.bus (which listeners are beyond loopback; the default endpoints),
  reformation.launcher and .orchestrate (the run router's port and where children connect),
  reformation.commands.run (``--listen`` checks).
- ``default_endpoint``, ``DEFAULT_PORT``: protocol.bus (its defaults), reformation.orchestrate,
  reformation.commands.tui, the benchmarks.
- ``free_port``, ``port_is_free``: reformation.orchestrate (the run's router), reformation.commands
  (tui, foxglove), reformation.bench, agents.bench, tui.bench, tests.

Standard library only; imports nothing of the project but its errors.
"""

from __future__ import annotations

import ipaddress
import socket
from dataclasses import dataclass

from reformation.protocol.errors import ProtocolError

LOOPBACK = "127.0.0.1"
DEFAULT_PORT = 7447                     # the run router's well-known port, where ``reform tui`` looks first

_WILDCARDS = {"0.0.0.0": LOOPBACK, "::": "::1"}
_NAMED_LINKS = ("tls", "quic")          # reached by a name a certificate carries


@dataclass(frozen=True)
class Endpoint:
    """A Zenoh endpoint ``link/host:port`` plus its ``#metadata`` or ``?config`` suffix, kept as given.

    ``host`` is without the brackets of an IPv6 address; ``port`` is None when the address has
    none (``tcp/hub``, ``unixsock-stream//tmp/zenoh.sock``).
    """

    link: str              # tcp, udp, tls, quic, ws, unixsock-stream, ...
    host: str
    port: int | None = None
    suffix: str = ""

    @classmethod
    def parse(cls, text) -> Endpoint:
        """Split ``text``; no check beyond the split (Zenoh says what it cannot open)."""
        text = str(text)
        link, _, rest = text.partition("/")
        address = rest.split("#", 1)[0].split("?", 1)[0]
        suffix = rest[len(address):]
        host, colon, port = address.rpartition(":")
        bare_ipv6 = ":" in host and not host.startswith("[")
        if not colon or not port.isdigit() or bare_ipv6:
            host, port = address, ""
        if host.startswith("[") and host.endswith("]"):
            host = host[1:-1]
        return cls(link, host, int(port) if port else None, suffix)

    def __str__(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        port = "" if self.port is None else f":{self.port}"
        return f"{self.link}/{host}{port}{self.suffix}"

    @property
    def is_loopback(self) -> bool:
        """Whether the address is this machine's loopback (``tcp/127.0.0.1:7447``, ``tls/localhost:1``)."""
        if self.host == "localhost":
            return True
        try:
            return ipaddress.ip_address(self.host.split("%", 1)[0]).is_loopback
        except ValueError:
            return False     # a host name: it resolves to something reachable

    def local(self) -> Endpoint:
        """Where a process on this host connects to reach this listener: ``tcp/0.0.0.0:7447`` ->
        ``tcp/127.0.0.1:7447``. A TLS or QUIC listener on a wildcard address is reached as
        ``localhost``, the name a certificate is most likely to carry."""
        if self.host not in _WILDCARDS:
            return self
        host = "localhost" if self.link in _NAMED_LINKS else _WILDCARDS[self.host]
        return Endpoint(self.link, host, self.port, self.suffix)

    def require_port(self) -> int:
        """The port; ProtocolError when the address has none."""
        if self.port is None:
            raise ProtocolError(f"endpoint {str(self)!r}: no port (expected e.g. tcp/0.0.0.0:7447)")
        return self.port


def default_endpoint(port: int = DEFAULT_PORT, host: str = LOOPBACK) -> str:
    """A TCP endpoint on loopback (or ``host``), e.g. ``tcp/127.0.0.1:7447``."""
    return str(Endpoint("tcp", host, int(port)))


def free_port(host: str = LOOPBACK) -> int:
    """A TCP port nobody listens on right now (bind it again promptly: another process may take it)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def port_is_free(port: int, host: str = LOOPBACK) -> bool:
    """True when nothing listens on ``host:port`` and it can be bound.

    SO_REUSEADDR, as the router binds: connections of a run that just ended
    linger in TIME_WAIT for a minute and must not make the port look taken.
    """
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, port))
        except OSError:
            return False
    return True
