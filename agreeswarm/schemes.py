"""The agreement schemes of MODEL.md: one record each, the table everything dispatches from.

A scheme says who a module exchanges with (its neighbours, or one partner per
pairwise phase, a phase per class of lattice edge), and which family of
arithmetic it uses, which names its engine kernel (``agreement.agree_end``) and its
module-side protocol (``exchange.py``):

- ``rounds``: synchronous rounds of averaging, until MODEL.md's rule says the last
  round (``agreement.agree_rewards`` in the engine, ``exchange.Rounds`` in a module);
- ``flood``: every module relays the records it knows until all hold all of them,
  then takes the weighted mean (``agreement.weighted_mean`` and ``flood_rounds``,
  ``exchange.Flood``).

A new scheme of an existing family is one new row here; a new family adds its
kernel and its protocol beside the others.
"""
from __future__ import annotations

from dataclasses import dataclass

from .agreement import LINK_NEIGHBOURS, LINK_PAIRS
from .conditions import load_plugins  # plugins may add schemes too

FAMILIES = ("rounds", "flood")


class SchemeError(ValueError):
    """A scheme record that cannot run, or a name that is not in the table."""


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
    def pairwise(self) -> bool:
        """One partner per phase (a round has a phase per class of lattice edge)."""
        return self.links == LINK_PAIRS

    @property
    def in_steps(self) -> bool:
        """Usable for the exchanges after every step (agree-reward-step): a round of
        averaging is one exchange; a flood has no such unit."""
        return self.family == "rounds"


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
