"""protocol.signing.PeerVerifier: a robot's inbox takes a negotiation message only when its sender signed it,
and only once. Pure checks first, then the same over a real Zenoh hub and client."""

from __future__ import annotations

import queue

import pytest
import zenoh
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey
from hypothesis import given, settings
from hypothesis import strategies as st

from reformation.protocol import codec
from reformation.protocol.bus import BusConfig, zenoh_config
from reformation.protocol.errors import SigningError
from reformation.protocol.keys import RobotLeaf, robot_key
from reformation.protocol.kinds import Refusal
from reformation.protocol.messages import CellGrant, CellRequest
from reformation.protocol.signing import (
    PeerVerifier,
    Signer,
    load_peer_keys,
    new_signing_key,
    peer_keys_json,
)
from tests.waiting import publish_until, wait_until

RUN = "mx"
INBOX = robot_key(RUN, 1, RobotLeaf.MX)      # robot 1's inbox: the one under test


@pytest.fixture
def fleet(tmp_path):
    """Signers of robots 0..3 and robot 1's inbox check holding their public keys."""
    signers = {n: new_signing_key(tmp_path / f"robot-{n}.pem") for n in range(4)}
    return signers, PeerVerifier({n: s.public_hex for n, s in signers.items()})


def request(sender: int, seq: int, stamp_ns: int | None = None, *, to: int = 1) -> CellRequest:
    return CellRequest(run=RUN, robot=sender, to=to, seq=seq, stamp_ns=1_000 + seq if stamp_ns is None else stamp_ns,
                       cell=(2, 3), origin=sender, ask=seq)


def signed(signers, msg, *, by: int | None = None, key: str = INBOX) -> tuple[str, bytes, bytes]:
    """(key, payload, signature) as a robot's bus would put it; ``by``: who signs (default: the sender)."""
    payload = codec.encode(msg)
    return key, payload, signers[msg.robot if by is None else by].sign(key, payload)


def test_a_message_signed_by_its_sender_is_taken(fleet):
    signers, v = fleet
    assert v.refusal(*signed(signers, request(0, 0))) is None
    assert v.check(*signed(signers, request(2, 0)))        # the bool form Bus.subscribe(verify=) calls
    assert v.accepted == 2 and v.forged == 0 and v.replayed == 0 and v.last is None


def test_a_message_claiming_another_robot_as_sender_is_forged(fleet):
    signers, v = fleet
    assert v.refusal(*signed(signers, request(0, 0), by=2)) is Refusal.FORGED     # robot 2 signs as robot 0
    assert v.forged == 1 and v.last[0] is Refusal.FORGED and "robot 0" in v.last[1]
    # the forgery spent nothing: robot 0's own message with that number is taken
    assert v.refusal(*signed(signers, request(0, 0))) is None


def test_unsigned_altered_moved_and_unknown_messages_are_forged(fleet, tmp_path):
    signers, v = fleet
    key, payload, sig = signed(signers, request(0, 0))
    assert v.refusal(key, payload, None) is Refusal.FORGED
    assert v.refusal(key, payload, sig[:-1]) is Refusal.FORGED
    assert v.refusal(key, payload.replace(b'"ask":0', b'"ask":7'), sig) is Refusal.FORGED       # altered
    assert v.refusal(robot_key(RUN, 3, RobotLeaf.MX), payload, sig) is Refusal.FORGED           # another inbox's
    stranger = new_signing_key(tmp_path / "stranger.pem")
    msg = request(9, 0)
    assert v.refusal(INBOX, codec.encode(msg), stranger.sign(INBOX, codec.encode(msg))) is Refusal.FORGED
    assert "not known" in v.last[1]
    junk = b"not json"
    assert v.refusal(INBOX, junk, signers[0].sign(INBOX, junk)) is Refusal.FORGED   # no sender to check it against
    assert v.forged == 6 and v.accepted == 0


def test_a_message_taken_once_is_replayed_the_second_time(fleet):
    signers, v = fleet
    first = signed(signers, request(0, 5))
    assert v.refusal(*first) is None
    assert v.refusal(*first) is Refusal.REPLAYED
    assert v.replayed == 1 and v.last[0] is Refusal.REPLAYED
    assert v.refusal(*signed(signers, request(2, 5))) is None        # numbers are per sender


def test_reordered_messages_in_the_window_pass_once_each_and_older_ones_are_replays(fleet):
    signers, v = fleet
    small = PeerVerifier({n: s.public_hex for n, s in signers.items()}, window=8)
    for seq in (3, 1, 2, 0, 10):
        assert small.refusal(*signed(signers, request(0, seq))) is None, seq
    for seq in (3, 10):
        assert small.refusal(*signed(signers, request(0, seq))) is Refusal.REPLAYED, seq
    assert small.refusal(*signed(signers, request(0, 2))) is Refusal.REPLAYED      # 8 behind 10: out of the window
    assert small.refusal(*signed(signers, request(0, 4))) is None                   # 6 behind, never taken
    assert small.accepted == 6 and small.replayed == 3


def test_a_restarted_sender_is_taken_again_and_its_old_messages_are_not(fleet):
    signers, v = fleet
    old = [signed(signers, request(0, seq, 1_000 + seq)) for seq in range(4)]
    for m in old:
        assert v.refusal(*m) is None
    # the robot's process restarts: numbers from 0 again, stamped later
    assert v.refusal(*signed(signers, request(0, 0, 5_000))) is None
    assert v.refusal(*signed(signers, request(0, 1, 5_001))) is None
    for m in old:      # every message of the old process, replayed now, is refused: seq 2 and 3 are new numbers
        assert v.refusal(*m) is Refusal.REPLAYED
    assert v.replayed == 4


def test_the_window_must_hold_a_number_and_bad_keys_are_named(tmp_path):
    with pytest.raises(ValueError, match="window"):
        PeerVerifier({}, window=0)
    with pytest.raises(SigningError, match="robot 3's key 'zz'"):
        PeerVerifier({3: "zz"})


def test_the_public_key_table_round_trips_and_bad_tables_are_named(tmp_path):
    publics = {n: new_signing_key(tmp_path / f"{n}.pem").public_hex for n in (0, 2, 10)}
    (tmp_path / "keys.json").write_text(peer_keys_json(publics))
    assert load_peer_keys(tmp_path / "keys.json") == publics
    assert PeerVerifier.from_file(tmp_path / "keys.json", window=4).window == 4
    for text, words in (("[1]", "not an object"), ('{"x": "00"}', "'x' is not a robot number"),
                        ('{"1": "00"}', "robot 1's key '00'"), ("{", "not JSON")):
        (tmp_path / "bad.json").write_text(text)
        with pytest.raises(SigningError, match=words):
            load_peer_keys(tmp_path / "bad.json")
    with pytest.raises(SigningError, match="cannot read"):
        load_peer_keys(tmp_path / "missing.json")


# -- over Zenoh --------------------------------------------------------------------------------------------
def test_an_inbox_over_zenoh_takes_signed_messages_and_counts_forged_and_replayed_ones(buses, tmp_path):
    """Robot 0's bus (its own signer) puts into robot 1's inbox; a raw session puts a forgery and a replay."""
    signers = {n: new_signing_key(tmp_path / f"robot-{n}.pem") for n in range(3)}
    check = PeerVerifier({n: s.public_hex for n, s in signers.items()})
    hub = buses.hub(RUN, "robot-1")
    got: queue.SimpleQueue = queue.SimpleQueue()
    refused: list[str] = []
    hub.subscribe(INBOX, lambda k, m: got.put(m), verify=check, on_forged=refused.append)
    sender = buses.client(RUN, "robot-0")
    sender.signer = signers[0]

    sent = []
    publish_until(lambda: sent.append(sender.publish(INBOX, request(0, 0))), lambda: not got.empty(),
                  "robot 0's signed request in robot 1's inbox")
    first = got.get_nowait()
    assert isinstance(first, CellRequest) and first.robot == 0
    wait_until(lambda: check.accepted == len(sent), 10, "every signed request taken")

    raw = zenoh.open(zenoh_config(BusConfig(mode="client", connect=(buses.endpoint,))))
    try:
        payload = codec.encode(sent[0])
        raw.put(INBOX, payload, attachment=signers[0].sign(INBOX, payload))                 # a replay
        grant = CellGrant(run=RUN, robot=0, to=1, seq=99, stamp_ns=sent[-1].stamp_ns + 1, cell=(2, 3), version=4)
        forged = codec.encode(grant)
        raw.put(INBOX, forged, attachment=signers[2].sign(INBOX, forged))                  # robot 2 posing as 0
        raw.put(INBOX, forged)                                                              # no signature at all
        wait_until(lambda: len(refused) == 3, 10, "the replay and both forgeries refused")
    finally:
        raw.close()
    assert check.replayed == 1 and check.forged == 2 and refused == [INBOX] * 3
    assert hub.dropped["unsigned"] == 3 and got.empty()


# -- the replay window as a property -------------------------------------------------------------------------


@settings(max_examples=60, deadline=None)
@given(st.lists(st.integers(0, 40), min_size=1, max_size=120), st.integers(1, 16))
def test_no_message_is_taken_twice_and_fresh_ones_in_order_always_are(deliveries, window):
    """Any delivery order with repeats: each message is taken at most once; one never seen before, with a
    number above every one taken, always is. Keys are made once (signing is the slow part)."""
    signer = _SIGNER.setdefault(0, Signer(Ed25519PrivateKey.generate()))
    v = PeerVerifier({0: signer.public_hex}, window=window)
    taken: set[int] = set()
    for seq in deliveries:
        msg = _SIGNED.get(seq) or _SIGNED.setdefault(seq, signed({0: signer}, request(0, seq)))
        ok = v.refusal(*msg) is None
        if seq > max(taken, default=-1):
            assert ok, seq
        if ok:
            assert seq not in taken, seq
            taken.add(seq)
    assert v.accepted == len(taken) and v.accepted + v.replayed == len(deliveries)


_SIGNER: dict = {}
_SIGNED: dict = {}
