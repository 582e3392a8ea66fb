"""What one module's GAPS update takes, for each kind of reward and counts (no I/O).

This is the module's side of the conditions' table (``conditions.py``); the engine
has the same branches, compiled, in ``engine.end_of_episode``. A module node gathers
what its condition needs by the end of an episode (``Gathered``), and these tables
turn it into the update's R and counts. The configuration check reads their keys to
refuse, before a run starts, a condition whose kind no module could handle.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .agreement import central_counts
from .exchange import Values
from .lattice import N_ACT, N_OBS


@dataclass
class Gathered:
    """What a module gathers for its update as its episode goes."""
    alpha: float  # the episode's rates
    beta: float
    running: float = 0.0  # agree-reward-step's estimate: my displacement, agreed on
    R: float = 0.0  # my local reward, from the world's end
    mean: float | None = None  # the true mean reward, when the world hands it out
    links: list = field(default_factory=list)  # my links for the agreement at the end
    agreed: Values | None = None  # the end agreement's result
    parts: list[Values] | None = None  # every module's own counts, in id order
    summed: bool = False  # the central counts summed, not averaged


def central(parts: list[Values], summed: bool) -> tuple[np.ndarray, np.ndarray]:
    """The central learner's counts from every module's (``parts`` in id order)."""
    n = len(parts)
    C = np.empty((n, N_OBS, N_ACT))
    N_o = np.empty((n, N_OBS))
    for j, p in enumerate(parts):
        C[j], N_o[j] = p.dense()
    rows = np.flatnonzero(N_o.sum(axis=0)).astype(np.int64)
    out_C, out_N = np.zeros((N_OBS, N_ACT)), np.zeros(N_OBS)
    central_counts(C, N_o, rows, summed, out_C, out_N)
    return out_C, out_N


def _mean(g: Gathered) -> float:
    if g.mean is None:
        raise ValueError("the world sent no mean reward")
    return g.mean


# conditions.REWARDS: the update's R
REWARD = {
    "own": lambda g: g.R,
    "mean": _mean,
    "running": lambda g: g.running,
    "agreed": lambda g: g.agreed.R,
}
# conditions.COUNTS: the update's (C, N_o); (None, None) is the module's own
COUNTS = {
    "own": lambda g: (None, None),
    "agreed": lambda g: g.agreed.dense(),
    "central": lambda g: central(g.parts, g.summed),
}
# counts kinds for which a module must first hear every module's own counts
GATHERS_ALL = ("central",)
