"""What has come for a module and waits to be taken (no I/O): its observations, the end of
its episode, the agreement messages of the exchange under way or the next,
everyone's counts for the central learner, and its neighbours' thetas (average-theta).

The node's handlers file each message here. Filing checks that the message belongs
to the generation, the step or the exchange under way (or the one right after, which a
neighbour may already be in), and refuses anything else with BadMessage: dropped,
counted and logged, changing nothing. An older generation's message is LATE: dropped
and counted apart. A copy of a message filed or taken already (sent again, because its
answer was lost) is a COPY: its sender has not heard my answer.
"""
from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

from agreeswarm.bus import BadMessage
from agreeswarm.rules.exchange import Exchange, Refused, Values

MAX_EARLY = 8 * 8  # no neighbour sends more than a round ahead


class Filed(enum.Enum):
    """What filing a message did."""
    NEW, COPY, LATE = range(3)


@dataclass(frozen=True)
class Exchanges:
    """The exchanges of an episode, in the order they run: one after each step (with step
    exchanges), then one at the end (a condition that agrees at the end). A key is
    (e, stage, t): stage ``step`` after step t, or ``end`` with t = T."""
    steps: int
    after_steps: bool
    at_end: bool
    wire: str  # the message kind they travel in
    scheme: str  # the scheme's name, for refusals

    def first(self, e: int):
        """Episode e's first exchange, or None when it has none."""
        if self.after_steps:
            return (e, "step", 0)
        return (e, "end", self.steps) if self.at_end else None

    def after(self, key):
        """The exchange that follows ``key`` (a neighbour may already be in it)."""
        e, stage, t = key
        if stage == "step" and t + 1 < self.steps:
            return (e, "step", t + 1)
        if stage == "step" and self.at_end:
            return (e, "end", self.steps)
        return self.first(e + 1)


def _order(key) -> tuple[int, int]:
    """Exchanges in the order they run: by episode, then step (the end's t is T)."""
    return key[0], key[2]


class Inbox:
    """What came in generation ``g``, from the start of episode ``e`` on."""

    def __init__(self, plan: Exchanges, e: int, g: int):
        self.plan, self.g = plan, g
        self.want_obs = (e, 0)  # the observation awaited
        self.obs: dict = {}  # (e, t) -> message
        self.ends: dict = {}  # e -> message
        self.counts: dict[int, Values] = {}  # module -> its own counts
        # module -> (its theta after its update, its neighbour count): average-theta
        self.thetas: dict[int, tuple[bytes, int]] = {}
        self.neighbours: list[int] = []  # whose theta my consensus step waits for
        self.exchange: tuple | None = None  # (key, the Exchange under way)
        self.next_x = plan.first(e)  # the exchange under way or next
        self.early: dict = {}  # key -> [(src, fields)] for the exchange after it
        self.taken_obs = self.taken_end = self.last_x = None  # what was taken last

    # --- taking ------------------------------------------------------------------------

    def take_obs(self, e: int, t: int):
        m = self.obs.pop((e, t))
        self.taken_obs = (e, t)
        self.want_obs = self._after_step(e, t)
        return m

    def _after_step(self, e: int, t: int) -> tuple[int, int]:
        return (e, t + 1) if t + 1 < self.plan.steps else (e + 1, 0)

    def take_end(self, e: int):
        self.taken_end = e
        return self.ends.pop(e)

    def begin(self, key, ex: Exchange) -> list[tuple[int, str]]:
        """The exchange ``key`` begins: it takes what was filed for it early. Returns
        (src, reason) of those it refused."""
        self.exchange = (key, ex)
        refused = []
        for src, fields in self.early.pop(key, []):
            try:
                ex.accept(src, fields)
            except Refused as e:
                refused.append((src, str(e)))
        return refused

    def ended(self) -> None:
        """The exchange under way is over: the next one may start filing."""
        self.last_x = self.exchange[0]
        self.next_x = self.plan.after(self.last_x)
        self.exchange = None

    # --- filing ------------------------------------------------------------------------

    def _current(self, m, what: str) -> bool:
        """Is this message of my generation? An older one is late; a newer one cannot be
        (the world starts none before all are ready)."""
        if m.g > self.g:
            raise BadMessage(f"{what} of generation {m.g} during generation {self.g}")
        return m.g == self.g

    def file_obs(self, m) -> Filed:
        if not self._current(m, "an observation"):
            return Filed.LATE
        key = (m.e, m.t)
        if key == self.taken_obs or self.obs.get(key) == m:
            return Filed.COPY
        if key not in (self.want_obs, self._after_step(*self.want_obs)):
            raise BadMessage(f"step {key} is neither the current {self.want_obs} nor the next")
        if key in self.obs:
            raise BadMessage(f"a second observation for step {key}")
        self.obs[key] = m
        return Filed.NEW

    def file_end(self, m, e: int) -> Filed:
        """The end of episode ``m.e``, during my episode ``e``."""
        if not self._current(m, "an episode's end"):
            return Filed.LATE
        if m.e == self.taken_end or self.ends.get(m.e) == m:
            return Filed.COPY
        if m.e != e:
            raise BadMessage(f"end of episode {m.e} during episode {e}")
        if m.e in self.ends:
            raise BadMessage("a second end of episode")
        self.ends[m.e] = m
        return Filed.NEW

    def file_agreement(self, kind: str, key, src: int, m) -> Filed:
        """Hand a message to the exchange under way, or keep it for the next one."""
        if not self._current(m, "an agreement message"):
            return Filed.LATE
        if kind != self.plan.wire:
            raise BadMessage(f"{kind} messages are not used by {self.plan.scheme}")
        fields = m._asdict()  # what the sender's Exchange.take_outgoing made
        if self.exchange is not None and self.exchange[0] == key:
            return Filed.NEW if self.exchange[1].accept(src, fields) else Filed.COPY
        if self.last_x is not None and _order(key) <= _order(self.last_x):
            return Filed.COPY  # an exchange over: a neighbour that still waits for me
        ahead = self.next_x if self.exchange is None else self.plan.after(self.exchange[0])
        if key != ahead or self.next_x is None:
            raise BadMessage(f"an exchange {key} that is neither the one under way nor the "
                             f"next ({self.next_x})")
        queued = self.early.setdefault(key, [])
        if any(s == src and q == fields for s, q in queued):
            return Filed.COPY
        if len(queued) >= MAX_EARLY:
            raise BadMessage(f"too many early messages for the exchange {key}")
        queued.append((src, fields))
        return Filed.NEW

    def _of_my_episode(self, m, e: int, wanted: bool, what: str, verb: str) -> Filed | None:
        """None for a module's message of my episode ``e`` that my condition takes
        (``wanted``); else how it is filed: late (another generation), or a copy from a
        module that still waits for mine of an episode over. Any other is refused."""
        if not self._current(m, what):
            return Filed.LATE
        if wanted and m.e < e:
            return Filed.COPY
        if not wanted or m.e != e:
            raise BadMessage(f"{what} of episode {m.e} {verb} not expected now")
        return None

    def file_counts(self, m, src: int, e: int, gathers: bool) -> Filed:
        """Another module's own counts during my episode ``e`` (``gathers``: my condition
        uses them)."""
        early = self._of_my_episode(m, e, gathers, "counts", "are")
        if early is not None:
            return early
        got = Values.from_tallies(0.0, m.cells, m.tallies, True)
        if src in self.counts:
            if np.array_equal(self.counts[src].x, got.x):
                return Filed.COPY
            raise BadMessage("a second set of counts")
        self.counts[src] = got
        return Filed.NEW

    def file_theta(self, m, src: int, e: int, averages: bool) -> Filed:
        """A neighbour's theta after its update of episode ``m.e``, during my episode ``e``
        (``averages``: my condition averages theta). It may come before my own update."""
        early = self._of_my_episode(m, e, averages, "a theta", "is")
        if early is not None:
            return early
        got = (m.theta, m.degree)
        if src in self.thetas:
            if self.thetas[src] == got:
                return Filed.COPY
            raise BadMessage("a second theta")
        self.thetas[src] = got
        return Filed.NEW

    def take_thetas(self, links: list[int]) -> tuple[dict[int, tuple[np.ndarray, int]], list]:
        """({neighbour: (its theta (256, 9), its neighbour count)}, the ids of the others
        that sent one: not my neighbours)."""
        got = {j: (np.frombuffer(self.thetas[j][0], "<f8").reshape(256, 9), self.thetas[j][1])
               for j in links}
        return got, sorted(set(self.thetas) - set(links))
