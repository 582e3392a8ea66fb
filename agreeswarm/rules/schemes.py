"""The agreement schemes of MODEL.md, and their families: the tables everything dispatches from.

A scheme says who a module exchanges with (its neighbours, or one partner per
pairwise phase, a phase per class of lattice edge) and which family of arithmetic
it uses. A family is one record of everything that runs it, read by the engine, the
module node and the configuration check alike:

- ``rounds``: synchronous rounds of averaging until MODEL.md's rule says the last
  round; ``agreement.agree_rewards`` in the engine, ``exchange.Rounds`` in a module,
  ``agree`` messages on the wire;
- ``flood``: every module relays the records it knows until all hold all of them,
  then takes the weighted mean; ``agreement.weighted_mean`` and ``flood_rounds``,
  ``exchange.Flood``, ``relay`` messages.

A new scheme of an existing family is one row here. A new family is one ``Family``
record, with its engine kernel, its module protocol and its message kind.
"""
from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import TYPE_CHECKING

from .codes import FLOOD, LINK_NEIGHBOURS, LINK_PAIRS, ROUNDS
from .conditions import load_plugins  # plugins may add schemes too

if TYPE_CHECKING:
    from .exchange import Exchange


class SchemeError(ValueError):
    """A scheme record that cannot run, or a name that is not in the table."""


@dataclass(frozen=True)
class Family:
    name: str
    wire: str  # the message kind its exchanges travel in (bus/kinds.py)
    engine: int | None  # its code in agreement.agree_end (None: the engine has none)
    # a module's share of one exchange: its class, or where it is ("module:Class", imported
    # when a module first runs it, so the table loads without Numba); None: none
    exchange: type[Exchange] | str | None
    in_steps: bool  # usable for the exchanges after every step (agree-reward-step)

    @property
    def protocol(self) -> type[Exchange] | None:
        """The class of a module's share of one exchange (None: the family has none)."""
        if not isinstance(self.exchange, str):
            return self.exchange
        module, _, name = self.exchange.partition(":")
        return getattr(importlib.import_module(module), name)


FAMILIES: dict[str, Family] = {
    # a round of averaging is one exchange: it can run after a step
    "rounds": Family("rounds", "agree", ROUNDS, "agreeswarm.rules.exchange:Rounds",
                     in_steps=True),
    # a flood has no such unit
    "flood": Family("flood", "relay", FLOOD, "agreeswarm.rules.exchange:Flood",
                    in_steps=False),
}


@dataclass(frozen=True)
class Scheme:
    name: str
    family: str
    links: int = LINK_NEIGHBOURS
    unit_weights: bool = False  # flood: the plain mean instead of the (n_j + 1)-weighted one
    about: str = ""

    def __post_init__(self):
        if self.family not in FAMILIES:
            raise SchemeError(f"scheme {self.name!r}: family {self.family!r} is not one of "
                              f"{', '.join(FAMILIES)}")
        if self.links not in (LINK_NEIGHBOURS, LINK_PAIRS):
            raise SchemeError(f"scheme {self.name!r}: unknown links {self.links!r}")
        if self.family == "flood" and self.links != LINK_NEIGHBOURS:
            raise SchemeError(f"scheme {self.name!r}: a flood relays to its neighbours, not "
                              f"to pairwise partners")

    @property
    def fam(self) -> Family:
        """The record of its family: what runs it in the engine and in a module."""
        return FAMILIES[self.family]


TABLE: dict[str, Scheme] = {}


def register(s: Scheme) -> Scheme:
    if s.name in TABLE and TABLE[s.name] != s:
        raise SchemeError(f"scheme {s.name!r} is already in the table")
    TABLE[s.name] = s
    return s


for _s in (
    Scheme("neighbour-average", "rounds", LINK_NEIGHBOURS,
           about="the paper's Alg. 2: the mean with the neighbours, to the "
                 "(n_i + 1)-weighted mean"),
    Scheme("pairwise", "rounds", LINK_PAIRS,
           about="the paper's Eq. 5: disjoint pairs in four phases, to the exact mean"),
    Scheme("flood", "flood", LINK_NEIGHBOURS,
           about="every module relays every module's record, then takes the "
                 "(n_i + 1)-weighted mean: neighbour-average's limit exactly, in about a "
                 "diameter of rounds (beyond the paper)"),
    Scheme("flood-mean", "flood", LINK_NEIGHBOURS, unit_weights=True,
           about="as flood, with the plain mean: pairwise's limit, the paper's Eq. 6 "
                 "exactly (beyond the paper)"),
):
    register(_s)


def names() -> tuple[str, ...]:
    load_plugins()
    return tuple(TABLE)


def scheme(name: str) -> Scheme:
    load_plugins()
    try:
        return TABLE[name]
    except (KeyError, TypeError):
        raise SchemeError(f"unknown agreement {name!r}; choose one of "
                          f"{', '.join(TABLE)}") from None
