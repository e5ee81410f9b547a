"""Signatures on the bus: the coordinator's commands, and the robots' negotiation messages to each other.

Ed25519 (the ``cryptography`` package). The signature covers the key expression and the payload, and
travels in the Zenoh attachment; the JSON payload is unchanged, so the recorder, the dashboard and other
readers see the same messages. Both hold behind the router's access control, not instead of it.

- The coordinator holds its private key, every robot the public key (:class:`Verifier`), so no robot (and
  no other process) can sign for the coordinator. A replayed command of the same run is still accepted
  (plans and grants only move forward).
- In negotiated execution each robot holds its own private key and the table of every robot's public key
  (:func:`load_peer_keys`). Its inbox ``robot/<id>/mx`` takes a message only when it is signed by the robot
  its ``robot`` field names, and only once (:class:`PeerVerifier`): a cell grant replayed could hand one
  token to two robots.
"""

from __future__ import annotations

import json
import os
import threading
from collections import Counter
from collections.abc import Mapping
from pathlib import Path

import msgspec

from reformation.protocol.errors import SigningError
from reformation.protocol.kinds import Refusal

SIGNATURE_BYTES = 64
# Sequence numbers a PeerVerifier remembers per sender: one arriving further behind the newest is refused as
# a replay. Bus.stamp numbers each key apart, so this is per sender -> receiver; a robot puts a few messages a
# second into one neighbour's inbox, so 1024 is minutes of reordering.
REPLAY_WINDOW = 1024


def _signed_bytes(key: str, payload: bytes) -> bytes:
    return str(key).encode() + b"\0" + payload


class Signer:
    """A private key: the coordinator's (its commands), or one robot's (its negotiation messages).

    Give it to ``Bus(..., signer=)``: every message that bus puts is signed."""

    def __init__(self, private_key):
        self._key = private_key
        self.public_hex = private_key.public_key().public_bytes_raw().hex()

    def sign(self, key: str, payload: bytes) -> bytes:
        return self._key.sign(_signed_bytes(key, payload))


def _public_key(public_hex: str, whose: str):
    from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PublicKey

    try:
        return Ed25519PublicKey.from_public_bytes(bytes.fromhex(public_hex))
    except (ValueError, TypeError):
        raise SigningError(f"{whose} key {public_hex!r}: not 64 hex digits of an Ed25519 public key") from None


def _valid(public_key, key: str, payload: bytes, signature: bytes | None) -> bool:
    from cryptography.exceptions import InvalidSignature

    if signature is None or len(signature) != SIGNATURE_BYTES:
        return False
    try:
        public_key.verify(signature, _signed_bytes(key, payload))
    except InvalidSignature:
        return False
    return True


class Verifier:
    """A robot's copy of its coordinator's public key."""

    def __init__(self, public_hex: str):
        self._key = _public_key(public_hex, "coordinator")
        self.public_hex = public_hex

    def check(self, key: str, payload: bytes, signature: bytes | None) -> bool:
        """True when ``signature`` is the coordinator's over ``key`` and ``payload``."""
        return _valid(self._key, key, payload, signature)


def new_signing_key(path: str | Path) -> Signer:
    """A fresh private key written to ``path`` (PEM, mode 0600); returns its signer."""
    from cryptography.hazmat.primitives import serialization
    from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey

    key = Ed25519PrivateKey.generate()
    pem = key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                            serialization.NoEncryption())
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except OSError as exc:
        raise SigningError(f"signing key {path}: cannot create it: {exc.strerror or exc}") from None
    with os.fdopen(fd, "wb") as fh:
        fh.write(pem)
    return Signer(key)


def load_signer(path: str | Path) -> Signer:
    """A signer (the coordinator's, or a robot's own) from a PEM private key file (``new_signing_key``'s)."""
    from cryptography.hazmat.primitives import serialization
    from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey

    try:
        key = serialization.load_pem_private_key(Path(path).read_bytes(), password=None)
    except OSError as exc:
        raise SigningError(f"signing key {path}: cannot read it: {exc.strerror or exc}") from None
    except (ValueError, TypeError) as exc:
        raise SigningError(f"signing key {path}: not a PEM private key ({exc})") from None
    if not isinstance(key, Ed25519PrivateKey):
        raise SigningError(f"signing key {path}: not an Ed25519 key")
    return Signer(key)


# -- robot to robot ---------------------------------------------------------------------------------------
class _Head(msgspec.Struct, gc=False):
    """What the inbox check reads of a message before it is decoded: who signed it, and its place."""

    robot: int
    seq: int
    stamp_ns: int = 0


class _Window:
    """One sender's recent sequence numbers (IPsec's anti-replay window) and its incarnation.

    Bit ``i`` of ``mask`` says ``top - i`` was taken. A sender that restarts numbers from 0 again; its new
    messages are told from replays by their signed wall stamps: a number taken before (or too old) that comes
    stamped after everything taken from the sender starts a new incarnation, and from then on a message
    stamped before that one (``floor_ns``) belongs to the old process and is refused.
    """

    __slots__ = ("top", "mask", "newest_ns", "floor_ns")

    def __init__(self, seq: int, stamp_ns: int):
        self.top, self.mask, self.newest_ns, self.floor_ns = seq, 1, stamp_ns, 0

    def restart(self, seq: int, stamp_ns: int) -> None:
        self.top, self.mask, self.newest_ns, self.floor_ns = seq, 1, stamp_ns, stamp_ns

    def take(self, seq: int, stamp_ns: int, size: int) -> bool:
        """Record ``seq``; False when it is a replay (taken, too far behind, or of an earlier incarnation)."""
        if stamp_ns < self.floor_ns:
            return False
        behind = self.top - seq
        if behind < 0:
            self.mask = ((self.mask << -behind) | 1) & ((1 << size) - 1)
            self.top = seq
        elif behind >= size or (self.mask >> behind) & 1:
            if stamp_ns <= self.newest_ns:
                return False
            self.restart(seq, stamp_ns)      # stamped after all we took, yet numbered as old: a new process
            return True
        else:
            self.mask |= 1 << behind
        self.newest_ns = max(self.newest_ns, stamp_ns)
        return True


class PeerVerifier:
    """The check on one robot's negotiation inbox (``robot/<id>/mx``): signed by the sender, taken once.

    ``publics`` maps every robot of the run to its public key (hex, :func:`load_peer_keys`). A message is
    refused as :attr:`Refusal.FORGED` when it has no signature, when its payload names no sender
    (``robot``) and sequence number (``seq``), when the sender is not in ``publics``, or when the signature
    is not that sender's over this key and payload (a robot signing as another, a message moved to another
    inbox or altered). It is refused as :attr:`Refusal.REPLAYED` when that sender's ``seq`` was already
    taken here, or is ``window`` or more behind the newest taken, or belongs to an earlier process of that
    robot (see ``_Window``). Only a message that passes is recorded, so a forgery cannot spend a number.

    :meth:`refusal` is the check; :meth:`check` is the same as a bool, so the verifier plugs into
    ``Bus.subscribe(key, cb, verify=..., on_forged=...)``. Counts: :attr:`refused` by kind, :attr:`accepted`;
    :attr:`last` says what the latest refusal was and why (for a log line). Thread-safe, no clock, no bus.
    """

    def __init__(self, publics: Mapping[int, str], *, window: int = REPLAY_WINDOW):
        if window < 1:
            raise ValueError(f"replay window {window}: must be at least 1")
        self._keys = {int(n): _public_key(h, f"robot {n}'s") for n, h in publics.items()}
        self.window = int(window)
        self.refused: Counter[Refusal] = Counter()
        self.accepted = 0
        self.last: tuple[Refusal, str] | None = None
        self._windows: dict[int, _Window] = {}
        self._lock = threading.Lock()

    @classmethod
    def from_file(cls, path: str | Path, **kw) -> PeerVerifier:
        """The check of an inbox from the run's table of robot keys (``robot-keys.json``)."""
        return cls(load_peer_keys(path), **kw)

    @property
    def forged(self) -> int:
        return self.refused[Refusal.FORGED]

    @property
    def replayed(self) -> int:
        return self.refused[Refusal.REPLAYED]

    def refusal(self, key: str, payload: bytes, signature: bytes | None) -> Refusal | None:
        """None when the message on ``key`` may be taken (it is then recorded as taken), else why not."""
        if signature is None or len(signature) != SIGNATURE_BYTES:
            return self._refuse(Refusal.FORGED, f"{key}: unsigned")
        try:
            head = msgspec.json.decode(payload, type=_Head)
        except (msgspec.DecodeError, msgspec.ValidationError):
            return self._refuse(Refusal.FORGED, f"{key}: no sender and sequence number to check")
        public = self._keys.get(head.robot)
        if public is None:
            return self._refuse(Refusal.FORGED, f"{key}: from robot {head.robot}, whose key is not known")
        if not _valid(public, key, payload, signature):
            return self._refuse(Refusal.FORGED, f"{key}: not signed by robot {head.robot}, its claimed sender")
        with self._lock:
            window = self._windows.get(head.robot)
            if window is None:
                self._windows[head.robot] = _Window(head.seq, head.stamp_ns)
                fresh = True
            else:
                fresh = window.take(head.seq, head.stamp_ns, self.window)
            self.accepted += fresh
        if not fresh:
            return self._refuse(Refusal.REPLAYED, f"{key}: robot {head.robot}'s seq {head.seq} taken before")
        return None

    def check(self, key: str, payload: bytes, signature: bytes | None) -> bool:
        """True when the message may be taken: ``refusal(...) is None`` (the ``Bus.subscribe(verify=)`` protocol)."""
        return self.refusal(key, payload, signature) is None

    def _refuse(self, kind: Refusal, why: str) -> Refusal:
        with self._lock:
            self.refused[kind] += 1
            self.last = (kind, why)
        return kind


def peer_keys_json(publics: Mapping[int, str]) -> str:
    """The table of the robots' public keys as :func:`load_peer_keys` reads it: ``{"<robot>": "<hex>", ...}``."""
    return json.dumps({str(int(n)): str(h) for n, h in sorted(publics.items())}, indent=1) + "\n"


def load_peer_keys(path: str | Path) -> dict[int, str]:
    """Robot number -> public key (hex) from a :func:`peer_keys_json` file; each key is checked."""
    try:
        doc = json.loads(Path(path).read_text())
    except OSError as exc:
        raise SigningError(f"robot keys {path}: cannot read it: {exc.strerror or exc}") from None
    except ValueError as exc:
        raise SigningError(f"robot keys {path}: not JSON ({exc})") from None
    if not isinstance(doc, dict):
        raise SigningError(f"robot keys {path}: not an object of robot number -> public key")
    out: dict[int, str] = {}
    for n, h in doc.items():
        try:
            robot = int(n)
        except ValueError:
            raise SigningError(f"robot keys {path}: {n!r} is not a robot number") from None
        _public_key(h, f"{path}: robot {robot}'s")
        out[robot] = h
    return out
