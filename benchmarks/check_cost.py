"""What checking a flood record costs: Ed25519 through PyNaCl (libsodium: what the swarm
uses, ``signing.Verifier``), Ed25519 through ``cryptography`` (OpenSSL: what it used
before), and an HMAC-SHA256 of the same bytes (the authenticator of a MAC vector, one
per receiver), each in a loop, in turns.

    python benchmarks/check_cost.py [--pairs 5] [--seconds 0.5] [--rows 40]

A record is what ``signing.py`` signs: the run id, the generation, the episode, the
module, R, w and its counts on the wire (``--rows`` observations, as a module of a
100-module robot with T = 100 sees; 10 float64 a row). Each arm verifies the same
valid record over and over for ``--seconds``; the turns rotate which arm goes first
(``benchmarks/harness.py``). Printed: microseconds a check, median [min, max] over the
turns, and each against cryptography's Ed25519 in the same turn, with the loop's time
before and after. A report, not a test: it asserts nothing.
"""
from __future__ import annotations

import argparse
import hashlib
import hmac
import os
import sys
import time
from pathlib import Path

import numpy as np

from agreeswarm.bus import signing

sys.path.insert(0, str(Path(__file__).resolve().parent))
import harness  # noqa: E402


def record(rows: int) -> tuple:
    """(run, g, e, j, R, w, rows, vals) of a plausible record."""
    rng = np.random.default_rng(0)
    obs = np.sort(rng.choice(256, rows, replace=False)).astype(np.uint8).tobytes()
    vals = rng.integers(0, 5, (rows, 10)).astype("<f8").tobytes()
    return ("0123456789abcdef", 0, 12, 7, 1.5, 4.0, obs, vals)


def arms(rec: tuple) -> dict:
    """name -> a function that checks the record once (and must say it is valid)."""
    from cryptography.exceptions import InvalidSignature
    from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PublicKey
    private, public = signing.new_key()
    signed = signing._signed(*rec)
    sig = signing.Signer(private).sign(*rec)
    verifier = signing.Verifier([public] * (rec[3] + 1))
    openssl = Ed25519PublicKey.from_public_bytes(public)

    def by_openssl():
        try:
            openssl.verify(sig, signed)
            return True
        except InvalidSignature:
            return False
    out = {"ed25519 (cryptography)": by_openssl,
           "ed25519 (pynacl)": lambda: verifier.ok(sig, *rec)}
    key = os.urandom(32)
    tag = hmac.new(key, signed, hashlib.sha256).digest()
    out["hmac-sha256"] = lambda: hmac.compare_digest(
        hmac.new(key, signed, hashlib.sha256).digest(), tag)
    return out


def per_check(check, seconds: float) -> float:
    """Microseconds a call, over about ``seconds``."""
    assert check(), "the record must check"
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        check()
        n += 1
    return 1e6 * (time.perf_counter() - t0) / n


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--pairs", type=int, default=5, help="turns (default 5)")
    p.add_argument("--seconds", type=float, default=0.5, help="per arm and turn (default 0.5)")
    p.add_argument("--rows", type=int, default=40, help="observations in the record (40)")
    a = p.parse_args()
    rec = record(a.rows)
    checks = arms(rec)
    size = len(signing._signed(*rec))
    report = harness.Report(f"checking one record of {size} bytes, {a.pairs} turns")
    base = "ed25519 (cryptography)"
    for turn, order in harness.turns(list(checks), a.pairs):
        got = {name: per_check(checks[name], a.seconds) for name in order}
        for name in checks:
            report.add(name, "us a check", got[name], ".1f")
            report.add(name, f"/ {base}", got[name] / got[base], ".3f")
        print(f"turn {turn + 1}: " + ", ".join(f"{n} {got[n]:.1f} us" for n in order),
              flush=True)
    report.end()


if __name__ == "__main__":
    main()
