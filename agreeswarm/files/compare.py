"""Are two run folders the same run? MODEL.md's promise for the swarm and the engine: the
integer fields of the traces are identical, rewards and theta agree within 1e-9, and
so do the curves, with identical agreement rounds.

The swarm's tests, and the benchmarks that run swarms under faults, ask it."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .outputs import read_curve, read_trace

INT_FIELDS = ("episode", "t", "end", "positions", "observations", "actions", "order", "moved")
ATOL = 1e-9


def differences(a: str | Path, b: str | Path, rounds: bool = True,
                trace: bool = True) -> list[str]:
    """What differs between runs ``a`` and ``b`` (nothing: the same run). ``rounds``:
    compare the agreement rounds too; ``trace``: compare trace.jsonl (both have one)."""
    a, b = Path(a), Path(b)
    out = []
    if trace:
        ta, tb = read_trace(a / "trace.jsonl"), read_trace(b / "trace.jsonl")
        if len(ta) != len(tb) or not ta:
            return [f"trace.jsonl: {len(ta)} lines against {len(tb)}"]
        for x, y in zip(ta, tb):
            where = f"episode {x.get('episode')}" + (f" step {x['t']}" if "t" in x else " end")
            if set(x) != set(y):
                return [f"trace.jsonl, {where}: fields {sorted(x)} against {sorted(y)}"]
            for k in x:
                same = x[k] == y[k] if k in INT_FIELDS else \
                    np.allclose(x[k], y[k], rtol=0, atol=ATOL)
                if not same:
                    out.append(f"trace.jsonl, {where}: {k}")
            if out:
                return out
    ca, cb = read_curve(a / "curve.csv"), read_curve(b / "curve.csv")
    if not np.array_equal(ca["episode"], cb["episode"]):
        return [f"curve.csv: episodes {len(ca['episode'])} against {len(cb['episode'])}"]
    if rounds and not np.array_equal(ca["agreement_rounds"], cb["agreement_rounds"]):
        out.append("curve.csv: agreement_rounds")
    for k in ("com_displacement", "reward_used", "alpha", "beta"):
        if not np.allclose(ca[k], cb[k], rtol=0, atol=ATOL):
            out.append(f"curve.csv: {k}")
    tha, thb = (np.load(d / "policies.npz")["theta"] for d in (a, b))
    if tha.shape != thb.shape or not np.allclose(tha, thb, rtol=0, atol=ATOL):
        out.append("policies.npz: theta")
    return out
