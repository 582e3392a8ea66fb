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

from agreeswarm.bus import BadMessage
from agreeswarm.exchange import Refused, Values

MAX_EARLY = 8 * 8  # no neighbour sends more than a round ahead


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

    def ended(self) -> None:
        """The exchange under way is over: the next one may start filing."""
        self.next_x = self.after(self.exchange[0])
        self.exchange = None

    # --- filing ------------------------------------------------------------------------

    def current(self, m, what: str) -> bool:
        """Is this message of the generation under way? An older one is late (dropped
        and counted as such); a newer one cannot be (the world starts none before all
        are ready)."""
        g = self.node.where.g
        if m["g"] < g:
            self.node.bad.late += 1
            return False
        if m["g"] > g:
            raise BadMessage(f"{what} of generation {m['g']} during generation {g}")
        return True

    def file_obs(self, m) -> None:
        if not self.current(m, "an observation"):
            return
        key = (m["e"], m["t"])
        e, t = self.want_obs
        nxt = (e, t + 1) if t + 1 < self.node.cfg.steps else (e + 1, 0)
        if key not in (self.want_obs, nxt):
            raise BadMessage(f"step {key} is neither the current {self.want_obs} nor the next")
        if key in self.obs:
            raise BadMessage(f"a second observation for step {key}")
        self.obs[key] = m

    def file_end(self, m) -> None:
        if not self.current(m, "an episode's end"):
            return
        e = self.node.where.e
        if m["e"] != e:
            raise BadMessage(f"end of episode {m['e']} during episode {e}")
        if m["e"] in self.ends:
            raise BadMessage("a second end of episode")
        self.ends[m["e"]] = m

    def file_agreement(self, kind: str, key, src: int, m) -> None:
        """Hand a message to the exchange under way, or keep it for the next one."""
        if not self.current(m, "an agreement message"):
            return
        scheme = self.node.scheme
        if kind != scheme.fam.wire:
            raise BadMessage(f"{kind} messages are not used by {scheme.name}")
        if self.exchange is not None and self.exchange[0] == key:
            self.exchange[1].accept(src, m)
            return
        ahead = self.next_x if self.exchange is None else self.after(self.exchange[0])
        if key != ahead or self.next_x is None:
            raise BadMessage(f"an exchange {key} that is neither the one under way nor the "
                             f"next ({self.next_x})")
        queued = self.early.setdefault(key, [])
        if any(s == src and q == m for s, q in queued):
            raise BadMessage("a second message for the same exchange")
        if len(queued) >= MAX_EARLY:
            raise BadMessage(f"too many early messages for the exchange {key}")
        queued.append((src, m))

    def file_counts(self, m, src: int, gathers: bool) -> None:
        """Another module's own counts (``gathers``: the condition uses them)."""
        if src == self.node.i or not self.current(m, "counts"):
            return  # my own broadcast, come back to me; or a late one
        if not gathers or m["e"] != self.node.where.e:
            raise BadMessage(f"counts of episode {m['e']} are not expected now")
        if src in self.counts:
            raise BadMessage("a second set of counts")
        self.counts[src] = Values.from_wire(0.0, m["rows"], m["vals"], True)
