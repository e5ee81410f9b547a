"""Signatures on the coordinator's commands, so a robot acts only on what its run's coordinator sent.

Ed25519 (the ``cryptography`` package): the coordinator holds the private key, every robot the public key,
so no robot (and no other process) can sign for the coordinator. The signature covers the key expression
and the payload, and travels in the Zenoh attachment; the JSON payload is unchanged, so the recorder, the
dashboard and other readers see the same messages. This holds behind the router's access control, not
instead of it: a replayed command of the same run is still accepted (plans and grants only move forward).
"""

from __future__ import annotations

import os
from pathlib import Path

from reformation.protocol.errors import SigningError

SIGNATURE_BYTES = 64


def _signed_bytes(key: str, payload: bytes) -> bytes:
    return str(key).encode() + b"\0" + payload


class Signer:
    """The coordinator's private key."""

    def __init__(self, private_key):
        self._key = private_key
        self.public_hex = private_key.public_key().public_bytes_raw().hex()

    def sign(self, key: str, payload: bytes) -> bytes:
        return self._key.sign(_signed_bytes(key, payload))


class Verifier:
    """A robot's copy of its coordinator's public key."""

    def __init__(self, public_hex: str):
        from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PublicKey

        try:
            self._key = Ed25519PublicKey.from_public_bytes(bytes.fromhex(public_hex))
        except ValueError:
            raise SigningError(f"coordinator key {public_hex!r}: not 64 hex digits of an Ed25519 public key") from None
        self.public_hex = public_hex

    def check(self, key: str, payload: bytes, signature: bytes | None) -> bool:
        """True when ``signature`` is the coordinator's over ``key`` and ``payload``."""
        from cryptography.exceptions import InvalidSignature

        if signature is None or len(signature) != SIGNATURE_BYTES:
            return False
        try:
            self._key.verify(signature, _signed_bytes(key, payload))
        except InvalidSignature:
            return False
        return True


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
    """The coordinator's signer from a PEM private key file (``new_signing_key``'s)."""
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
