"""Training to a plateau: the rule that says a run has stopped learning, and a run that goes
on, chunk by chunk, until it says so or its budget is spent.

The rule (``at_plateau``) is an equivalence test on the curve's slope, the same logic as the
reports' verdicts: non-significance is not a plateau. Over the last ``window`` episodes, the
OLS slope of the per-episode CoM displacement, as a rise per 1,000 episodes, has its 90% CI
(two one-sided t-tests at 5%, df = window - 2) inside +-margin, where margin is ``rel``
times the window's mean displacement, at least ``floor`` cells. A run whose curve is still
rising, falling, or too noisy to tell is not at a plateau. A later jump (a new gait found)
is not ruled out by any finite window; the report says so.

The checks fall at ``first``, ``first + chunk``, ... episodes; a run that reaches its config's
episodes (the cap) without passing is kept, marked not at a plateau (censored). Each chunk
resumes the run from its checkpoint (``simulate(resume=True)``), so a run stopped at E
episodes is the same run, file for file, as one made for E episodes straight.
"""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np

from ...files.checkpoint import NAME as CHECKPOINT
from ...files.outputs import read_curve, write_json
from .stats import t_ppf

PER = 1000.0  # the slope is reported per this many episodes


def rule(first: int, chunk: int, window: int, rel: float = 0.05, floor: float = 0.1) -> dict:
    """A plateau rule as the sweep passes it to its workers (a plain dict)."""
    if not (0 < window <= first and chunk > 0):
        raise ValueError("a plateau rule needs 0 < window <= first and chunk > 0")
    return {"first": first, "chunk": chunk, "window": window, "rel": rel, "floor": floor}


def slope_test(com, rule: dict) -> dict:
    """The rule on the last ``window`` episodes of ``com``: the rise per 1,000 episodes, its
    90% CI, the margin, and whether the CI lies inside +-margin (``at_plateau``)."""
    w = rule["window"]
    y = np.asarray(com, dtype=float)[-w:]
    if len(y) < max(w, 3):
        return {"at_plateau": False, "rise": math.nan, "low": math.nan, "high": math.nan,
                "margin": math.nan}
    x = np.arange(len(y)) - (len(y) - 1) / 2.0
    sxx = float(x @ x)
    b = float(x @ (y - y.mean())) / sxx
    resid = y - y.mean() - b * x
    se = math.sqrt(float(resid @ resid) / (len(y) - 2) / sxx)
    half = t_ppf(0.95, len(y) - 2) * se
    margin = max(rule["rel"] * abs(float(y.mean())), rule["floor"])
    lo, hi = PER * (b - half), PER * (b + half)
    return {"at_plateau": bool(-margin < lo and hi < margin), "rise": PER * b, "low": lo,
            "high": hi, "margin": margin}


def checkpoints(cap: int, rule: dict) -> list[int]:
    """The episode counts at which a run of at most ``cap`` episodes is checked."""
    if cap <= rule["first"]:
        return [cap]
    return list(range(rule["first"], cap, rule["chunk"])) + [cap]


def run_to_plateau(cfg, out: Path, rule: dict):
    """``cfg`` into ``out``, first ``rule['first']`` episodes, then a chunk at a time until
    the rule passes or ``cfg.episodes`` (the cap) is reached; writes plateau.json (the
    rule, the episodes run, the last test) and drops the checkpoint, which no report
    reads. Returns simulate's result."""
    from ...engine.sim import simulate
    res = None
    for i, episodes in enumerate(checkpoints(cfg.episodes, rule)):
        res = simulate(dataclasses.replace(cfg, episodes=episodes), out=out, force=i == 0,
                       resume=i > 0, plot=False)
        test = slope_test(read_curve(out / "curve.csv")["com_displacement"], rule)
        if test["at_plateau"]:
            break
    write_json(out / "plateau.json", {"rule": rule, "episodes": episodes, "cap": cfg.episodes,
                                      **test})
    (out / CHECKPOINT).unlink(missing_ok=True)
    return res
