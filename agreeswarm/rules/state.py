"""Named bundles of arrays that the compiled code passes around (Numba compiles them).

Plain ``NamedTuple`` classes, so a kernel reads ``robot.pos`` or ``rules.tol``
instead of taking twenty positional arguments, and Python code builds them with
keywords. None of them holds logic. Also how the compiled functions that allocate
nothing are compiled (``leaf``, ``inlined_leaf``).
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

# The compiled functions that allocate nothing and return no array are compiled without
# Numba's reference counts (its private ``_nrt`` option): their caller holds every array
# they are handed, and the counts taken and given back at each call (an atomic add and
# subtract per array) cost about a tenth of an episode. Those that a loop over modules
# calls are inlined too, into leaves only: a call hands over each array field by field.
leaf = njit(cache=True, _nrt=False)
inlined_leaf = njit(cache=True, _nrt=False, inline='always')


class Physics(NamedTuple):
    """The world's open choices (MODEL.md): how moves are arbitrated and checked, and
    what a module sees."""
    arbitration: int = 0  # lattice.SEQUENTIAL, SIMULTANEOUS or SIMULTANEOUS_GREEDY
    wall_support: bool = False  # the wall holds a sliding module
    true_corners: bool = False  # corners seen as they are, not only when confirmed
    connectivity: int = 4  # 4 (faces), 8 (faces and corners) or 0 (the tether only)


DEFAULT_PHYSICS = Physics()


class Robot(NamedTuple):
    """A configuration on its grid (``lattice.grid_for``), the start it resets to, and the
    rules it moves by."""
    grid: np.ndarray  # (X, Y) int64: id + 1 of the module in a cell, or 0
    ox: int  # x offset of the grid
    pos: np.ndarray  # (N, 2) int64
    start: np.ndarray  # (N, 2) int64
    phys: Physics = DEFAULT_PHYSICS


class Learners(NamedTuple):
    """The policies: module i acts with ``theta[table[i]]``. theta and beta stay fixed
    within an episode, so pi(. | o) is worked out once per table and observation and
    kept in ``pi`` while ``known`` (gaps.cached_action)."""
    theta: np.ndarray  # (tables, 256, 9): one table per module, or one shared
    table: np.ndarray  # (N,) int64
    pi: np.ndarray  # (tables, 256, 9)
    known: np.ndarray  # (tables, 256) bool, all false between episodes

    @classmethod
    def of(cls, theta: np.ndarray, table: np.ndarray) -> "Learners":
        return cls(theta, table, np.empty_like(theta), np.zeros(theta.shape[:2], np.bool_))


class Counts(NamedTuple):
    """An episode's experience, and the agreed (or central) counts made from it: those
    are written on the episode's rows only, and once, into row 0, when every module's
    are the same (a flood, the central counts)."""
    C: np.ndarray  # (N, 256, 9)
    N_o: np.ndarray  # (N, 256)
    C_agreed: np.ndarray  # (N, 256, 9)
    N_agreed: np.ndarray  # (N, 256)


# the kinds of conditions.REWARDS / COUNTS that the compiled code has a branch for, as
# the integers it reads in ``Rules`` (a scheme family's is its record's ``engine``); a run
# whose condition needs a kind missing here is refused when it is configured
# (config.check_dispatch)
R_OWN, R_MEAN, R_RUNNING, R_AGREED = range(4)
C_OWN, C_AGREED, C_CENTRAL = range(3)
HANDLES = {"reward": {"own": R_OWN, "mean": R_MEAN, "running": R_RUNNING, "agreed": R_AGREED},
           "counts": {"own": C_OWN, "agreed": C_AGREED, "central": C_CENTRAL}}


class Rules(NamedTuple):
    """A condition and an agreement scheme as integers (conditions.py, schemes.py)."""
    reward: int  # conditions.REWARDS index
    counts: int  # conditions.COUNTS index
    step_exchanges: int
    family: int  # the family's engine code (schemes.FAMILIES: agreement.ROUNDS or FLOOD)
    links: int  # agreement.LINK_NEIGHBOURS or LINK_PAIRS
    unit_weights: bool  # flood: plain mean
    tol: float
    max_rounds: int
    central_sum: bool  # the central counts summed, not averaged
    average_theta: bool = False  # the consensus step on theta after the updates
    metropolis: bool = True  # its weights Metropolis-Hastings, not the plain mean


class Scratch(NamedTuple):
    """lattice.arbitrate_into's scratch, for N modules."""
    work: np.ndarray  # (2 N,) int64, connected_without's
    go: np.ndarray  # (N,) bool: the simultaneous kinds' legal moves,
    to: np.ndarray  # (N, 2) int64: their targets,
    clash: np.ndarray  # (N,) bool: those into the same cell,
    start: np.ndarray  # (N, 2) int64: the positions at the start of the step


class Draws(NamedTuple):
    """An episode's random numbers: one action draw per module and step, and the orders."""
    u: np.ndarray  # (T, N) float
    order: np.ndarray  # (T, N) int64


class Trace(NamedTuple):
    """What each step did: positions at its start, observations, actions, moves."""
    pos: np.ndarray  # (T, N, 2) (evaluate: T + 1 rows, the last the end)
    obs: np.ndarray  # (T, N)
    act: np.ndarray  # (T, N)
    moved: np.ndarray  # (T, N) bool

    @classmethod
    def empty(cls, steps: int, n: int, extra_row: bool = False, episodes: int | None = None
              ) -> "Trace":
        """A trace of one episode, or (``episodes``) of a block of them: each array then
        has a leading episode axis."""
        e = () if episodes is None else (episodes,)
        return cls(np.empty(e + (steps + extra_row, n, 2), dtype=np.int64),
                   np.empty(e + (steps, n), dtype=np.int64),
                   np.empty(e + (steps, n), dtype=np.int64),
                   np.empty(e + (steps, n), dtype=np.bool_))


class Results(NamedTuple):
    """What each episode of a block ended with (a leading episode axis)."""
    local: np.ndarray  # (B, N) the local rewards R^i
    used: np.ndarray  # (B, N) the R each module used
    rounds: np.ndarray  # (B,) int64 agreement rounds
    final: np.ndarray  # (B, N, 2) the positions at the end

    @classmethod
    def empty(cls, episodes: int, n: int) -> "Results":
        return cls(np.empty((episodes, n)), np.empty((episodes, n)),
                   np.empty(episodes, dtype=np.int64), np.empty((episodes, n, 2), np.int64))
