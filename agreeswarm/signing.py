"""Records signed by their origin (Ed25519), so that no module can change what another
module's record says, even as it relays it (no I/O).

In a flood, a module relays the records ⟨R, w, C_o, C_oa⟩ of other modules. Each module
signs its own record; the signature covers the run id, the generation, the episode,
the module id, R, w and the bytes of its counts. Every receiver checks a record before
it takes it or relays it, even one that came from its origin. The keys are made per run
(``security.py``): a module holds its own private key, and learns every public key
from the world's config reply, which only the world may send.
"""
from __future__ import annotations

import msgpack
from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives.asymmetric.ed25519 import (Ed25519PrivateKey,
                                                               Ed25519PublicKey)
from cryptography.hazmat.primitives.serialization import (Encoding, NoEncryption,
                                                          PrivateFormat, PublicFormat)

DOMAIN = "agreeswarm record"  # what a signature is of: nothing else can pass for one


def new_key() -> tuple[bytes, bytes]:
    """(private, public): 32 raw bytes each."""
    k = Ed25519PrivateKey.generate()
    return (k.private_bytes(Encoding.Raw, PrivateFormat.Raw, NoEncryption()),
            k.public_key().public_bytes(Encoding.Raw, PublicFormat.Raw))


def _signed(run: str, g: int, e: int, j: int, R: float, w: float, rows: bytes,
            vals: bytes) -> bytes:
    return msgpack.packb([DOMAIN, run, g, e, j, R, w, rows, vals], use_bin_type=True)


class Signer:
    """Module j's: signs its own records of a run."""

    def __init__(self, private: bytes):
        self._key = Ed25519PrivateKey.from_private_bytes(private)

    def sign(self, run: str, g: int, e: int, j: int, R: float, w: float, rows: bytes,
             vals: bytes) -> bytes:
        return self._key.sign(_signed(run, g, e, j, R, w, rows, vals))


class Verifier:
    """Checks a record against its origin's public key (``publics[j]``)."""

    def __init__(self, publics: list[bytes]):
        self._keys = [Ed25519PublicKey.from_public_bytes(p) for p in publics]

    def ok(self, sig: bytes, run: str, g: int, e: int, j: int, R: float, w: float,
           rows: bytes, vals: bytes) -> bool:
        if not 0 <= j < len(self._keys) or len(sig) != 64:
            return False
        try:
            self._keys[j].verify(sig, _signed(run, g, e, j, R, w, rows, vals))
            return True
        except InvalidSignature:
            return False


def for_episode(signer: Signer | None, verifier: Verifier | None, run: str, g: int, e: int,
                i: int) -> dict:
    """Module i's ``sign`` and ``check`` for a flood of episode e, generation g (the
    keyword arguments of ``exchange.Flood``); none when the swarm signs nothing."""
    out = {}
    if signer is not None:
        out["sign"] = lambda R, w, rows, vals: signer.sign(run, g, e, i, R, w, rows, vals)
    if verifier is not None:
        out["check"] = lambda j, sig, R, w, rows, vals: verifier.ok(sig, run, g, e, j, R, w,
                                                                     rows, vals)
    return out
