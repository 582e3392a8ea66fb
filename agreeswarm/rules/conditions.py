"""The learning conditions of the paper's Sect. 4: MODEL.md's table, one record each.

A condition says which reward R a module's GAPS update uses, which counts, whether
the modules share one theta, whether alpha is scaled, and so when agreement runs.
The engine, the world server and the module nodes all dispatch from these records
and from nothing else, so a new condition is one new row here. Rows that mix
existing kinds (say the true mean reward with agreed counts) run everywhere at
once; a new *kind* of reward or count needs code in each of the three.

To add conditions (or schemes) without editing this file, name a module in the
environment variable ``AGREESWARM_PLUGINS`` (comma-separated) that calls
``register``. It is imported the first time a name is looked up; every process of a
swarm imports it, since children inherit the environment.
"""
from __future__ import annotations

import importlib
import os
from dataclasses import dataclass

# what the update's R is
REWARDS = ("own", "mean", "running", "agreed")
# own: R^i; mean: the true mean of all R^i, handed out by the world (an idealised
# baseline); running: agreement during the episode (step exchanges), converged or not;
# agreed: agreement to convergence at the end of the episode
COUNTS = ("own", "agreed", "central")
# own: the module's own C and N; agreed: agreed averages (the paper's Alg. 2);
# central: everyone's counts combined exactly (the central learner)


class ConditionError(ValueError):
    """A condition record that cannot run, or a name that is not in the table."""


@dataclass(frozen=True)
class Condition:
    name: str
    reward: str
    counts: str
    shared_theta: bool = False  # one theta for all (each module keeps an identical copy)
    scaled_alpha: bool = False  # alpha times RunConfig.alpha_scale
    step_exchanges: int = 0  # rounds of agreement on R after every timestep ("running")
    # after its update, each module averages theta with its lattice neighbours (one
    # consensus round, RunConfig.theta_weights): decentralized SGD's step
    average_theta: bool = False
    about: str = ""

    def __post_init__(self):
        if self.reward not in REWARDS:
            raise ConditionError(f"condition {self.name!r}: reward {self.reward!r} is not one "
                                 f"of {', '.join(REWARDS)}")
        if self.counts not in COUNTS:
            raise ConditionError(f"condition {self.name!r}: counts {self.counts!r} is not one "
                                 f"of {', '.join(COUNTS)}")
        if (self.reward == "running") != (self.step_exchanges > 0):
            raise ConditionError(f"condition {self.name!r}: a running reward needs step "
                                 f"exchanges, and only it has them")
        if self.shared_theta and not (self.reward == "mean" and self.counts == "central"):
            # the copies stay identical only if every module makes the same update
            raise ConditionError(f"condition {self.name!r}: a shared theta needs the mean "
                                 f"reward and the central counts")
        if self.average_theta and (self.shared_theta or self.agrees_at_end
                                   or self.step_exchanges):
            # one table has no neighbours to average with; and an episode's end carries one
            # list of links: an agreement's (its scheme's), or the lattice neighbours
            raise ConditionError(f"condition {self.name!r}: averaging theta takes neither a "
                                 f"shared theta nor agreement on R or the counts")

    @property
    def agrees_at_end(self) -> bool:
        """Rounds to convergence after the episode (on R, and on the counts if agreed)."""
        return self.reward == "agreed" or self.counts == "agreed"

    @property
    def needs_mean(self) -> bool:
        return self.reward == "mean"


TABLE: dict[str, Condition] = {}


def register(cond: Condition) -> Condition:
    if cond.name in TABLE and TABLE[cond.name] != cond:
        raise ConditionError(f"condition {cond.name!r} is already in the table")
    TABLE[cond.name] = cond
    return cond


for _c in (
    Condition("dgaps", "own", "own", about="own R^i, own counts (Alg. 1)"),
    Condition("common-reward", "mean", "own", about="the true mean R, own counts"),
    Condition("agree-reward-step", "running", "own", step_exchanges=2,
              about="running agreement, two exchanges after every step"),
    Condition("agree-reward", "agreed", "own", about="agreement on R to convergence"),
    Condition("agree-all", "agreed", "agreed", scaled_alpha=True,
              about="agreement on R, C_o and C_oa (Alg. 2); alpha x alpha-scale"),
    Condition("centralized", "mean", "central", shared_theta=True,
              about="the central learner: mean R, exact counts, one theta"),
    Condition("average-theta", "own", "own", average_theta=True,
              about="own R^i, own counts, then theta averaged with the lattice neighbours "
                    "(decentralized SGD's consensus step): by default with Metropolis-"
                    "Hastings weights, the D-SGD standard, doubly stochastic, so the mean "
                    "of theta is kept (--theta-weights mean: the plain mean, which does not)"),
):
    register(_c)
BUILTIN = tuple(TABLE)  # the conditions above, the paper's and ours; plugins come after


_plugins: list[str] = []  # the AGREESWARM_PLUGINS imported so far


def load_plugins() -> None:
    """Import the modules AGREESWARM_PLUGINS names (once each): they register rows."""
    for name in filter(None, (s.strip() for s in os.environ.get("AGREESWARM_PLUGINS", "")
                              .split(","))):
        if name in _plugins:
            continue
        _plugins.append(name)  # before the import, which looks names up itself
        try:
            importlib.import_module(name)
        except ImportError as e:
            _plugins.remove(name)
            raise ConditionError(f"AGREESWARM_PLUGINS: cannot import {name!r}: {e}") from None


def names() -> tuple[str, ...]:
    load_plugins()
    return tuple(TABLE)


def condition(name: str) -> Condition:
    """The record of ``name``; an unknown name is an error naming the choices."""
    load_plugins()
    try:
        return TABLE[name]
    except (KeyError, TypeError):
        raise ConditionError(f"unknown condition {name!r}; choose one of "
                             f"{', '.join(TABLE)}") from None
