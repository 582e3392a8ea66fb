"""Records signed by their origin (Ed25519), so that no module can change what another
module's record says, even as it relays it (no I/O).

In a flood, a module relays the records <R, w, C_o, C_oa> of other modules. Each module
signs its own record; the signature covers the run id, the generation, the episode,
the module id, R, w and the bytes of its counts (its cells and tallies). Every receiver
checks a record before it takes it or relays it, even one that came from its origin. The
keys are made per run (``security.py``): a module holds its own private key, and learns
every public key from the world's config reply, which only the world may send.

Signing and checking go through libsodium (PyNaCl): a check takes less time than
OpenSSL's through ``cryptography`` (docs/benchmarks.md, "an Ed25519 check of a flood
record"), and each module of an N-module swarm checks N - 1 records an episode. The
keys and signatures are the same 32 and 64 raw bytes either way (Ed25519 is
deterministic).

Why not a vector of MACs, one per receiver, from pairwise keys (an HMAC-SHA256 checks
in a small share of a libsodium Ed25519 check: the same row)? A record would carry
N - 1 tags instead of one signature (at 100 modules, 99 x 32 bytes against 64), and a
MAC convinces only its receiver: an origin that gave its neighbours good tags and a far
module a bad one would get the honest relayer in between blamed. A signature names the
forger.
"""
from __future__ import annotations

import msgpack
from nacl.exceptions import BadSignatureError
from nacl.signing import SigningKey, VerifyKey

DOMAIN = "agreeswarm record"  # what a signature is of: nothing else can pass for one


def new_key() -> tuple[bytes, bytes]:
    """(private, public): 32 raw bytes each."""
    k = SigningKey.generate()
    return bytes(k), bytes(k.verify_key)


def _signed(run: str, g: int, e: int, j: int, R: float, w: float, cells: bytes,
            tallies: bytes) -> bytes:
    return msgpack.packb([DOMAIN, run, g, e, j, R, w, cells, tallies], use_bin_type=True)


class Signer:
    """Module j's: signs its own records of a run."""

    def __init__(self, private: bytes):
        self._key = SigningKey(private)

    def sign(self, run: str, g: int, e: int, j: int, R: float, w: float, cells: bytes,
             tallies: bytes) -> bytes:
        return self._key.sign(_signed(run, g, e, j, R, w, cells, tallies)).signature


class Verifier:
    """Checks a record against its origin's public key (``publics[j]``)."""

    def __init__(self, publics: list[bytes]):
        self._keys = [VerifyKey(p) for p in publics]

    def ok(self, sig: bytes, run: str, g: int, e: int, j: int, R: float, w: float,
           cells: bytes, tallies: bytes) -> bool:
        if not 0 <= j < len(self._keys) or len(sig) != 64:
            return False
        try:
            self._keys[j].verify(_signed(run, g, e, j, R, w, cells, tallies), sig)
            return True
        except BadSignatureError:
            return False


def for_episode(signer: Signer | None, verifier: Verifier | None, run: str, g: int, e: int,
                i: int) -> dict:
    """Module i's ``sign`` and ``check`` for a flood of episode e, generation g (the
    keyword arguments of ``exchange.Flood``); none when the swarm signs nothing."""
    out = {}
    if signer is not None:
        out["sign"] = lambda R, w, cells, tallies: signer.sign(run, g, e, i, R, w, cells,
                                                               tallies)
    if verifier is not None:
        out["check"] = lambda j, sig, R, w, cells, tallies: verifier.ok(
            sig, run, g, e, j, R, w, cells, tallies)
    return out
