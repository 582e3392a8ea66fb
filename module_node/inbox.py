"""What has come for a module and waits to be taken (no I/O): its observations, the end of
its episode, the agreement messages of the exchange under way or the next, and
everyone's counts for the central learner.

The node's handlers file each message here. Filing checks that the message belongs
to the generation, the step or the exchange under way (or the one right after, which a
neighbour may already be in), and refuses anything else with BadMessage: dropped,
counted and logged, changing nothing. An older generation's message is late: dropped
and counted apart.
"""
from __future__ import annotations

import numpy as np

from agreeswarm.bus import BadMessage
from agreeswarm.exchange import Refused, Values

MAX_EARLY = 8 * 8  # no neighbour sends more than a round ahead


def _order(key) -> tuple[int, int]:
    """Exchanges in the order they run: by episode, then step (the end's t is T)."""
    return key[0], key[2]


class Inbox:
    def __init__(self, node, e: int = 0):
        self.node = node  # for its generation, its settings and its late count
        self.want_obs = (e, 0)  # the observation awaited
        self.obs: dict = {}  # (e, t) -> message
        self.ends: dict = {}  # e -> message
        self.counts: dict = {}  # module -> Values
        self.exchange = None  # (key, the exchange under way); key is (e, stage, t)
        self.next_x = self.first_exchange(e)  # the exchange under way or next
        self.early: dict = {}  # key -> [(src, message)] for the exchange after it
        self.taken_obs = self.taken_end = self.last_x = None  # what was taken last

    # --- the order of exchanges --------------------------------------------------------

    def first_exchange(self, e: int):
        cond, T = self.node.cond, self.node.cfg.steps
        if cond.step_exchanges:
            return (e, "step", 0)
        return (e, "end", T) if cond.agrees_at_end else None

    def after(self, key):
        """The exchange that follows ``key`` (a neighbour may already be in it)."""
        e, stage, t = key
        T = self.node.cfg.steps
        if stage == "step" and t + 1 < T:
            return (e, "step", t + 1)
        if stage == "step" and self.node.cond.agrees_at_end:
            return (e, "end", T)
        return self.first_exchange(e + 1)

    # --- taking ------------------------------------------------------------------------

    def take_obs(self, e: int, t: int) -> dict:
        m = self.obs.pop((e, t))
        self.taken_obs = (e, t)
        self.want_obs = (e, t + 1) if t + 1 < self.node.cfg.steps else (e + 1, 0)
        return m

    def begin(self, key, ex) -> list:
        """The exchange ``key`` begins: it takes what was filed for it early. Returns
        (src, reason) of those it refused."""
        self.exchange = (key, ex)
        refused = []
        for src, m in self.early.pop(key, []):
            try:
                ex.accept(src, m)
            except Refused as e:
                refused.append((src, str(e)))
        return refused

    def take_end(self, e: int) -> dict:
        self.taken_end = e
        return self.ends.pop(e)

    def ended(self) -> None:
        """The exchange under way is over: the next one may start filing."""
        self.last_x = self.exchange[0]
        self.next_x = self.after(self.last_x)
        self.exchange = None

    # --- filing ------------------------------------------------------------------------

    def current(self, m, what: str) -> bool:
        """Is this message of the generation under way? An older one is late (dropped
        and counted as such); a newer one cannot be (the world starts none before all
        are ready)."""
        g = self.node.where.g
        if m["g"] < g:
            self.node.tally.late += 1
            return False
        if m["g"] > g:
            raise BadMessage(f"{what} of generation {m['g']} during generation {g}")
        return True

    # each returns True when it filed the message, False for a copy of one filed or taken
    # already (sent again, because its answer was lost), None for a late one

    def file_obs(self, m) -> bool | None:
        if not self.current(m, "an observation"):
            return None
        key = (m["e"], m["t"])
        if key == self.taken_obs or self.obs.get(key) == m:
            return False
        e, t = self.want_obs
        nxt = (e, t + 1) if t + 1 < self.node.cfg.steps else (e + 1, 0)
        if key not in (self.want_obs, nxt):
            raise BadMessage(f"step {key} is neither the current {self.want_obs} nor the next")
        if key in self.obs:
            raise BadMessage(f"a second observation for step {key}")
        self.obs[key] = m
        return True

    def file_end(self, m) -> bool | None:
        if not self.current(m, "an episode's end"):
            return None
        if m["e"] == self.taken_end or self.ends.get(m["e"]) == m:
            return False
        e = self.node.where.e
        if m["e"] != e:
            raise BadMessage(f"end of episode {m['e']} during episode {e}")
        if m["e"] in self.ends:
            raise BadMessage("a second end of episode")
        self.ends[m["e"]] = m
        return True

    def file_agreement(self, kind: str, key, src: int, m) -> bool | None:
        """Hand a message to the exchange under way, or keep it for the next one."""
        if not self.current(m, "an agreement message"):
            return None
        scheme = self.node.scheme
        if kind != scheme.fam.wire:
            raise BadMessage(f"{kind} messages are not used by {scheme.name}")
        if self.exchange is not None and self.exchange[0] == key:
            return self.exchange[1].accept(src, m)
        if self.last_x is not None and _order(key) <= _order(self.last_x):
            return False  # an exchange over: a neighbour that still waits for me, or a copy
        ahead = self.next_x if self.exchange is None else self.after(self.exchange[0])
        if key != ahead or self.next_x is None:
            raise BadMessage(f"an exchange {key} that is neither the one under way nor the "
                             f"next ({self.next_x})")
        queued = self.early.setdefault(key, [])
        if any(s == src and q == m for s, q in queued):
            return False
        if len(queued) >= MAX_EARLY:
            raise BadMessage(f"too many early messages for the exchange {key}")
        queued.append((src, m))
        return True

    def file_counts(self, m, src: int, gathers: bool) -> bool | None:
        """Another module's own counts (``gathers``: the condition uses them)."""
        if not self.current(m, "counts"):
            return None
        e = self.node.where.e
        if gathers and m["e"] < e:
            return False  # a module that still waits for mine of an episode over
        if not gathers or m["e"] != e:
            raise BadMessage(f"counts of episode {m['e']} are not expected now")
        got = Values.from_wire(0.0, m["rows"], m["vals"], True)
        if src in self.counts:
            if np.array_equal(self.counts[src].x, got.x):
                return False
            raise BadMessage("a second set of counts")
        self.counts[src] = got
        return True
