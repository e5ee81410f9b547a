"""protocol.endpoints: the one endpoint value and the one free port."""

import socket

import pytest

from reformation.protocol.endpoints import DEFAULT_PORT, Endpoint, default_endpoint, free_port, port_is_free
from reformation.protocol.errors import ProtocolError


@pytest.mark.parametrize("text, link, host, port, suffix", [
    ("tcp/127.0.0.1:7447", "tcp", "127.0.0.1", 7447, ""),
    ("tls/hub.example:7448#iface=eth0", "tls", "hub.example", 7448, "#iface=eth0"),
    ("tcp/[::1]:7447", "tcp", "::1", 7447, ""),
    ("quic/[fe80::1%eth0]:1?x=y", "quic", "fe80::1%eth0", 1, "?x=y"),
    ("tcp/hub", "tcp", "hub", None, ""),
    ("unixsock-stream//tmp/z.sock", "unixsock-stream", "/tmp/z.sock", None, ""),
    ("tcp/0.0.0.0:0", "tcp", "0.0.0.0", 0, ""),
])
def test_parse_splits_and_prints_back(text, link, host, port, suffix):
    ep = Endpoint.parse(text)
    assert (ep.link, ep.host, ep.port, ep.suffix) == (link, host, port, suffix)
    assert str(ep) == text


def test_loopback():
    for text in ("tcp/127.0.0.1:7447", "tcp/[::1]:1", "tls/localhost:1", "tcp/127.3.4.5:1"):
        assert Endpoint.parse(text).is_loopback, text
    for text in ("tcp/0.0.0.0:1", "tcp/[::]:1", "tcp/hub.example:1", "udp/10.0.0.1:1#iface=eth0",
                 "unixsock-stream//tmp/z.sock"):
        assert not Endpoint.parse(text).is_loopback, text


def test_local_turns_a_wildcard_listener_into_where_this_host_connects():
    def local(text):
        return str(Endpoint.parse(text).local())

    assert local("tcp/0.0.0.0:7447") == "tcp/127.0.0.1:7447"
    assert local("tls/0.0.0.0:7447") == "tls/localhost:7447"
    assert local("quic/[::]:7447") == "quic/localhost:7447"
    assert local("tcp/[::]:7447") == "tcp/[::1]:7447"
    assert local("tcp/10.1.2.3:7447") == "tcp/10.1.2.3:7447"
    assert local("tcp/0.0.0.0:7447#iface=lo") == "tcp/127.0.0.1:7447#iface=lo"


def test_require_port():
    assert Endpoint.parse("tls/hub.example:7448#iface=eth0").require_port() == 7448
    with pytest.raises(ProtocolError, match="no port"):
        Endpoint.parse("tcp/hub").require_port()


def test_default_endpoint_and_free_port():
    assert default_endpoint() == f"tcp/127.0.0.1:{DEFAULT_PORT}"
    assert default_endpoint(0, "0.0.0.0") == "tcp/0.0.0.0:0"
    port = free_port()
    assert 0 < port < 65536 and port_is_free(port)
    with socket.socket() as s:
        s.bind(("127.0.0.1", port))
        s.listen()
        assert not port_is_free(port)
