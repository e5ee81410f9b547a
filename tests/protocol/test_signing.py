"""protocol.signing and the bus's use of it: only the coordinator's signed messages pass a verifying subscriber."""

from __future__ import annotations

import queue
import stat

import pytest

from reformation.protocol.errors import SigningError
from reformation.protocol.keys import RobotLeaf, robot_key
from reformation.protocol.messages import PlanAck, RobotPlan
from reformation.protocol.signing import Verifier, load_signer, new_signing_key
from tests.waiting import wait_until

RUN = "sig"


def test_a_signature_holds_for_its_key_and_payload_only(tmp_path):
    signer = new_signing_key(tmp_path / "k.pem")
    assert stat.S_IMODE((tmp_path / "k.pem").stat().st_mode) == 0o600
    again = load_signer(tmp_path / "k.pem")
    assert again.public_hex == signer.public_hex
    v = Verifier(signer.public_hex)
    sig = signer.sign("reform/r/robot/0/plan", b"{}")
    assert v.check("reform/r/robot/0/plan", b"{}", sig)
    assert v.check("reform/r/robot/0/plan", b"{}", again.sign("reform/r/robot/0/plan", b"{}"))
    assert not v.check("reform/r/robot/1/plan", b"{}", sig)          # moved to another robot's key
    assert not v.check("reform/r/robot/0/plan", b"{ }", sig)         # payload changed
    assert not v.check("reform/r/robot/0/plan", b"{}", None)
    assert not v.check("reform/r/robot/0/plan", b"{}", sig[:-1])
    other = new_signing_key(tmp_path / "other.pem")
    assert not v.check("reform/r/robot/0/plan", b"{}", other.sign("reform/r/robot/0/plan", b"{}"))


def test_bad_keys_are_named(tmp_path):
    with pytest.raises(SigningError, match="'zz'"):
        Verifier("zz")
    (tmp_path / "junk.pem").write_text("not a key")
    with pytest.raises(SigningError, match="junk.pem: not a PEM private key"):
        load_signer(tmp_path / "junk.pem")
    with pytest.raises(SigningError, match="cannot read"):
        load_signer(tmp_path / "missing.pem")
    new_signing_key(tmp_path / "k.pem")
    with pytest.raises(SigningError, match="cannot create"):
        new_signing_key(tmp_path / "k.pem")                        # never overwritten


def test_a_verifying_subscriber_drops_and_reports_what_the_coordinator_did_not_sign(hub_and_client, tmp_path):
    hub, client = hub_and_client
    signer = new_signing_key(tmp_path / "k.pem")
    got: queue.SimpleQueue = queue.SimpleQueue()
    forged: list[str] = []
    key = robot_key(RUN, 0, RobotLeaf.PLAN)
    client.subscribe(key, lambda k, m: got.put(m), verify=Verifier(signer.public_hex), on_forged=forged.append)
    plain = []
    client.subscribe(robot_key(RUN, 0, RobotLeaf.ACK), lambda k, m: plain.append(m))
    plan = RobotPlan(run=RUN, robot=0, plan_id=1, target=0, path=[(1.0, 1.0)])

    def until_heard():
        hub.publish(key, plan)                      # unsigned: the subscriber may not be matched yet, so repeat
        return forged
    wait_until(until_heard, 10, "an unsigned plan reported as forged", every_s=0.2)
    assert got.empty() and client.dropped["unsigned"] >= 1
    hub.signer = signer
    hub.publish(key, plan)
    assert got.get(timeout=5).plan_id == 1
    hub.publish(robot_key(RUN, 0, RobotLeaf.ACK), PlanAck(run=RUN, robot=0, plan_id=1))   # signed, not verified: passes
    wait_until(lambda: plain, 5, "a signed message to a plain subscriber")
