"""A module's private learner and its share of the agreement arithmetic (no I/O).

The node (``node.py``) moves messages; everything it computes comes from here, and
everything here calls the one implementation of each rule: ``choose_action`` and
``gaps_update`` (gaps.py), ``neighbour_average`` and ``pair_average``
(agreement.py), ``sum_counts`` (engine.py). So a module in its own process makes
the same numbers as the engine makes for it.
"""
from __future__ import annotations

import numpy as np

from agreeswarm import streams
from agreeswarm.agreement import central_counts as _central, neighbour_average, pair_average
from agreeswarm.bus import ROW_WIDTH
from agreeswarm.config import RunConfig
from agreeswarm.gaps import choose_action, gaps_update, initial_theta
from agreeswarm.lattice import N_ACT, N_OBS

WIDTH = 1 + N_OBS * ROW_WIDTH  # R, then per observation o: N_o(o), C(o, 0..8)


class Values:
    """What a module agrees on, ⟨R, C_o, C_oa⟩, as one vector ``x``.

    ``x[0]`` is R; with counts, ``x[1:]`` holds row o = ``[N_o(o), C(o, 0..8)]`` for
    every observation o (zeros where nobody has seen it). On the wire only the rows
    with N_o > 0 travel (``wire`` / ``from_wire``).
    """
    __slots__ = ("x",)

    def __init__(self, x: np.ndarray):
        self.x = x

    @classmethod
    def reward(cls, R: float) -> "Values":
        return cls(np.array([R], dtype=np.float64))

    @classmethod
    def of_counts(cls, R: float, C: np.ndarray, N_o: np.ndarray) -> "Values":
        x = np.empty(WIDTH)
        x[0] = R
        t = x[1:].reshape(N_OBS, ROW_WIDTH)
        t[:, 0] = N_o
        t[:, 1:] = C
        return cls(x)

    @property
    def R(self) -> float:
        return float(self.x[0])

    def table(self) -> np.ndarray | None:
        return self.x[1:].reshape(N_OBS, ROW_WIDTH) if len(self.x) > 1 else None

    def dense(self) -> tuple[np.ndarray, np.ndarray]:
        """(C (256, 9), N_o (256,)), contiguous copies."""
        t = self.table()
        return np.ascontiguousarray(t[:, 1:]), np.ascontiguousarray(t[:, 0])

    def wire(self) -> tuple[bytes, bytes]:
        """(rows: the observations with counts as uint8, vals: their rows as float64)."""
        t = self.table()
        if t is None:
            return b"", b""
        rows = np.flatnonzero(t[:, 0])
        return rows.astype(np.uint8).tobytes(), t[rows].astype("<f8").tobytes()

    @classmethod
    def from_wire(cls, R: float, rows: bytes, vals: bytes, counts: bool) -> "Values":
        if not counts:
            return cls.reward(R)
        x = np.zeros(WIDTH)
        x[0] = R
        r = np.frombuffer(rows, np.uint8)
        x[1:].reshape(N_OBS, ROW_WIDTH)[r] = np.frombuffer(vals, "<f8").reshape(len(r),
                                                                               ROW_WIDTH)
        return cls(x)


def neighbour_round(own: Values, nbrs: list[Values]) -> Values:
    """My share of a neighbour-average round; ``nbrs`` in ascending id order."""
    M = np.stack([own.x, *(v.x for v in nbrs)])
    out = np.empty(M.shape[1])
    n = len(nbrs)
    neighbour_average(M, 0, np.arange(1, n + 1, dtype=np.int64), n, out)
    return Values(out)


def pair_round(own: Values, partner: Values) -> Values:
    """My share of one pairwise phase with ``partner`` (Eq. 5)."""
    M = np.stack([own.x, partner.x])
    out = np.empty(M.shape[1])
    pair_average(M, 0, 1, out)
    return Values(out)


def central_counts(parts: list[Values], central_sum: bool) -> tuple[np.ndarray, np.ndarray]:
    """The centralized learner's counts from every module's (``parts`` in id order)."""
    n = len(parts)
    C = np.empty((n, N_OBS, N_ACT))
    N_o = np.empty((n, N_OBS))
    for j, p in enumerate(parts):
        C[j], N_o[j] = p.dense()
    rows = np.flatnonzero(N_o.sum(axis=0)).astype(np.int64)
    out_C, out_N = np.zeros((N_OBS, N_ACT)), np.zeros(N_OBS)
    _central(C, N_o, rows, central_sum, out_C, out_N)
    return out_C, out_N


class Learner:
    """Module i's GAPS learner: its theta, its action stream and its counts."""

    def __init__(self, cfg: RunConfig, i: int):
        self.cfg, self.i = cfg, i
        self.theta = initial_theta(cfg, i)
        self.rng = streams.module_actions(cfg.seed, i)
        self.C = np.zeros((N_OBS, N_ACT))
        self.N_o = np.zeros(N_OBS)
        self.last: tuple[int, int] | None = None

    def choose(self, o: int, beta: float) -> int:
        """Draw this step's number, choose the action and count it (Alg. 1)."""
        a = int(choose_action(self.theta[o], beta, self.rng.random()))
        self.C[o, a] += 1.0
        self.N_o[o] += 1.0
        self.last = (o, a)
        return a

    def uncount_last(self) -> None:
        """The world never took my last action (I missed its deadline): forget it."""
        o, a = self.last
        self.C[o, a] -= 1.0
        self.N_o[o] -= 1.0

    def counts(self, R: float) -> Values:
        return Values.of_counts(R, self.C, self.N_o)

    def update(self, R: float, alpha: float, beta: float, C=None, N_o=None) -> None:
        """The GAPS update with my counts, or the agreed / central ones."""
        gaps_update(self.theta, self.C if C is None else C, self.N_o if N_o is None else N_o,
                    R, alpha, beta)

    def clear(self) -> None:
        self.C[:] = 0.0
        self.N_o[:] = 0.0
        self.last = None


def warm_up() -> None:
    """Load the compiled rules now, not in the first episode's critical path."""
    cfg = RunConfig(modules=2, shape=(2, 1), steps=1, episodes=1).resolved()
    lr = Learner(cfg, 0)
    lr.choose(0, 1.0)
    lr.update(0.0, 0.0, 1.0)
    for v in (lr.counts(0.0), Values.reward(0.0)):
        neighbour_round(v, [v])
        pair_round(v, v)
    central_counts([lr.counts(0.0)] * 2, False)
    lr.update(0.0, 0.0, 1.0, *lr.counts(0.0).dense())

