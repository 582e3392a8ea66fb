"""What the world hands each step and each episode to: its observers (the run's recorders and
its watchers), each in a file of its own here, behind one small interface (``Observer``).

A new observer is a new file with an ``of(world)`` that makes it (or None, when the run
did not ask for it), and one line in ``MAKERS``.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Protocol

import numpy as np

from . import curve, rerun, tensorboard, trace, watchers


@dataclass(frozen=True)
class Step:
    """Step t of episode e, generation g, as arbitrated: the positions before it and
    ``after``, each module's observation and action (-1: missed), the world's order,
    who moved."""
    e: int
    g: int
    t: int
    before: np.ndarray
    after: np.ndarray
    obs: np.ndarray
    acts: np.ndarray
    order: np.ndarray
    moved: np.ndarray


@dataclass(frozen=True)
class Ended:
    """Episode e, every module done: its end configuration, the local rewards and the
    rewards the modules used, its rates, each module's agreement rounds (``rounds``: the
    last to finish's), each module's restarts so far, a step's mean milliseconds, the
    run's wall time so far (seconds)."""
    e: int
    g: int
    final: np.ndarray
    local: np.ndarray
    used: np.ndarray
    alpha: float
    beta: float
    rounds: int
    module_rounds: list[int]
    restarts: list[int]
    step_ms: float
    wall: float


class Observer(Protocol):
    def step(self, s: Step) -> None: ...

    def episode(self, d: Ended) -> None: ...

    def close(self) -> None: ...


# each makes its observer of the world server (its recorder ``rec``, its ``show``), or
# None; they hear each step and each episode in this order (the curve's columns first,
# which the others read)
MAKERS: tuple[Callable[[object], Observer | None], ...] = (
    trace.of,
    curve.of,
    tensorboard.of,
    rerun.of,
    watchers.of,
)


def observers(world) -> list[Observer]:
    """The world's observers, in the order of ``MAKERS``."""
    return [o for o in (make(world) for make in MAKERS) if o is not None]
