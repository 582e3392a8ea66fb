"""A module's private learner (no I/O): its theta, its own random stream and its counts.

Everything it computes calls the one implementation of each rule: ``choose_action``
and ``gaps_update`` (gaps.py), and the update's inputs (inputs.py). So a module in
its own process makes the same numbers as the engine makes for it.
"""
from __future__ import annotations

from bisect import bisect_right

import numpy as np

from agreeswarm.rules import streams
from agreeswarm.rules.agreement import consensus_of
from agreeswarm.rules.config import RunConfig
from agreeswarm.rules.exchange import Values
from agreeswarm.rules.gaps import gaps_update, initial_theta, policy_row
from agreeswarm.rules.lattice import N_ACT, N_OBS


class Learner:
    """Module i's GAPS learner: its theta, its action stream and its counts."""

    def __init__(self, cfg: RunConfig, i: int):
        self.cfg, self.i = cfg, i
        self.theta = initial_theta(cfg, i)
        self.rng = streams.module_actions(cfg.seed, i)
        self._C = np.zeros((N_OBS, N_ACT))
        self._N_o = np.zeros(N_OBS)
        # the cells o * N_ACT + a counted since the arrays were last brought up to date: a
        # list append a step, not two numpy increments (whole numbers: the sum is exact in
        # any order, so the arrays come out as the engine's)
        self._cells: list[int] = []
        self.last: tuple[int, int] | None = None
        # the episode's draws, made at its start in one call (``draw``): numpy's Generator
        # gives the same doubles for random(T) as for T calls of random(), and leaves the
        # same state
        self._draws: list[float] = []
        self._next = 0
        # pi(. | o)'s running sums, by o, for theta and beta as they are (None: none yet):
        # both change only between episodes, so each row is worked out once an episode
        self.sums: dict[int, list[float]] = {}
        self.sums_beta: float | None = None

    def choose(self, o: int, beta: float) -> int:
        """Draw this step's number, choose the action and count it (Alg. 1): the first a
        whose running sum of pi(. | o) exceeds the draw, as gaps.sample sums, in order."""
        if beta != self.sums_beta:
            self.forget_policy()
            self.sums_beta = beta
        sums = self.sums.get(o)
        if sums is None:
            sums = self.sums[o] = running_sums(self.theta[o], beta)
        k = self._next
        if k < len(self._draws):
            u = self._draws[k]
            self._next = k + 1
        else:
            u = self.rng.random()
        a = min(bisect_right(sums, u), N_ACT - 1)
        self._cells.append(o * N_ACT + a)
        self.last = (o, a)
        return a

    def draw(self, steps: int) -> None:
        """The draws of an episode of ``steps`` steps, at its start, in one call."""
        self._draws, self._next = self.rng.random(steps).tolist(), 0

    def uncount_last(self) -> None:
        """The world never took my last action (I missed its deadline): forget it."""
        if self._cells:  # the last choice is the last cell not yet in the arrays
            self._cells.pop()
        else:
            o, a = self.last
            self._C[o, a] -= 1.0
            self._N_o[o] -= 1.0

    def _counted(self) -> None:
        """The arrays brought up to date with the cells counted since."""
        if self._cells:
            cells = np.array(self._cells, dtype=np.intp)
            self._cells = []
            np.add.at(self._C.reshape(-1), cells, 1.0)
            np.add.at(self._N_o, cells // N_ACT, 1.0)

    @property
    def C(self) -> np.ndarray:
        """C(o, a): how often I chose a in o this episode."""
        self._counted()
        return self._C

    @property
    def N_o(self) -> np.ndarray:
        """N(o): how often I was in o this episode."""
        self._counted()
        return self._N_o

    def restore(self, theta: np.ndarray, rng_state: dict) -> None:
        """Go back to a saved start of an episode: theta and my stream's state."""
        self.theta[:] = theta
        self.forget_policy()
        self.rng.bit_generator.state = rng_state
        self._draws, self._next = [], 0  # drawn from the state before
        self.clear()

    def values(self, R: float, counts: bool) -> Values:
        """What I bring to an agreement: my reward, with my counts or without."""
        return Values.of_counts(R, self.C, self.N_o) if counts else Values.reward(R)

    def update(self, R: float, alpha: float, beta: float, C=None, N_o=None) -> None:
        """The GAPS update with my counts, or the agreed / central ones."""
        gaps_update(self.theta, self.C if C is None else C, self.N_o if N_o is None else N_o,
                    R, alpha, beta)
        self.forget_policy()

    def average(self, others: dict, metropolis: bool) -> None:
        """average-theta's consensus step: my theta replaced by the weighted sum over me and
        ``others`` (neighbour id -> (its theta after its update, its neighbour count)), in
        ascending id, as the engine computes it (agreement.consensus_of)."""
        ids = sorted([self.i, *others])
        thetas = np.stack([self.theta if j == self.i else others[j][0] for j in ids])
        degrees = np.array([len(others) if j == self.i else others[j][1] for j in ids],
                           np.int64)
        self.theta[:] = consensus_of(thetas, degrees, ids.index(self.i), metropolis)
        self.forget_policy()

    def forget_policy(self) -> None:
        """Theta or beta changed: pi's rows are worked out again as they are visited."""
        self.sums.clear()
        self.sums_beta = None

    def clear(self) -> None:
        self._C[:] = 0.0
        self._N_o[:] = 0.0
        self._cells = []
        self.last = None


def running_sums(theta_row: np.ndarray, beta: float) -> list[float]:
    """cumsum(pi(. | o)) as gaps.sample adds it up: left to right, in float64."""
    p = np.empty(N_ACT)
    policy_row(theta_row, beta, p)
    sums, c = [], 0.0
    for x in p.tolist():
        c += x
        sums.append(c)
    return sums


def warm_up() -> None:
    """Load the compiled rules now, not in the first episode's critical path."""
    from agreeswarm.rules.exchange import Flood, Rounds
    from agreeswarm.rules.inputs import central
    cfg = RunConfig(modules=2, shape=(2, 1), steps=1, episodes=1).resolved()
    lr = Learner(cfg, 0)
    lr.choose(0, 1.0)
    lr.update(0.0, 0.0, 1.0)
    for counts in (False, True):
        v = lr.values(0.0, counts)
        for ex in (Rounds(0, v, [], False, n_modules=1, max_rounds=1),
                   Rounds(0, v, [-1, -1, -1, -1], True, n_modules=1, max_rounds=1),
                   Flood(0, v, [], n_modules=1, unit=False)):
            while not ex.done:
                ex.advance()
            ex.result()
    central([lr.values(0.0, True)] * 2, False)
    for metropolis in (True, False):
        lr.average({1: (lr.theta.copy(), 1)}, metropolis)
    lr.update(0.0, 0.0, 1.0, *lr.values(0.0, True).dense())
