"""A module's messages to and from its lattice neighbours: the rounds of an exchange, and
the central learner's counts.

Each message I send is kept, by exchange, round, phase and neighbour. A timer runs for
every neighbour whose message of the round under way has not come (``resend.py``):
when it fires, mine goes again, as a POKE. A neighbour that sends me a copy of a
message I took already has not heard me: it gets mine again, as an ANSWER (an ANSWER
itself is never answered). What an exchange computes is ``agreeswarm/exchange.py``;
when one begins, and what its end leads to, the node decides.
"""
from __future__ import annotations

import time

from agreeswarm.bus import encode


class Neighbours:
    def __init__(self, node):
        self.node = node
        self.resend = node.bus.delivery.timer()
        self.said: dict = {}  # (exchange key or "counts", round or e, phase, dst) -> sent
        self.told = 0

    def clear(self) -> None:
        self.resend.clear()
        self.said = {}

    # --- an exchange ------------------------------------------------------------------

    def begin(self, key, ex) -> None:
        """Exchange ``key`` begins: it takes what came early; my first round goes out."""
        node = self.node
        self.told = 0  # forged records of this exchange told the world
        for src, why in node.inbox.begin(key, ex):
            node.tally.bad(node.keys.of(node.scheme.fam.wire, dst=node.i, src=src), why)
        self.send_round()

    def send_round(self) -> None:
        """My messages of the round (or phase) under way, the same to every partner; a
        timer for each partner whose message has not come."""
        node = self.node
        xkey, ex = node.inbox.exchange
        e, stage, t = xkey
        kind = node.scheme.fam.wire
        extra = {"stage": stage, "t": t} if kind == "agree" else {}
        payloads = {}
        for dst, fields in ex.outgoing():
            payload = payloads.get(id(fields))
            if payload is None:
                payload = payloads[id(fields)] = encode(kind, node.run_id, src=node.i, e=e,
                                                        g=node.where.g, **extra, **fields)
            key = node.keys.of(kind, dst=dst, src=node.i)
            node.bus.put(key, payload)
            self.said[(xkey, ex.round, ex.phase, dst)] = (key, payload)
        self.resend.start(ex.missing(), time.monotonic())

    def step(self):
        """After an arrival: None while the round waits; "round" when it was combined and
        the next went out; (key, values, rounds) when the exchange is over."""
        key, ex = self.node.inbox.exchange
        if not (ex.ready() or ex.done):
            return None
        if not ex.done:
            ex.advance()
            self._report(ex)
        if not ex.done:
            self.send_round()
            return "round"
        self.node.inbox.ended()
        self.resend.clear()
        self.said = {k: v for k, v in self.said.items() if k[0] == key}  # for the slow ones
        return (key, *ex.result())

    def _report(self, ex) -> None:
        """Records whose signature is not their origin's: counted, logged, and told the
        world (so that a stall names the forger)."""
        forged = getattr(ex, "forged", ())
        node = self.node
        for forger, origin in forged[self.told:]:
            node.tally.bad(node.keys.of("relay", dst=node.i, src=forger),
                           f"a forged record (of module {origin}, from module {forger})")
            node.send("report", e=node.where.e, g=node.where.g, forger=forger, origin=origin)
        self.told = len(forged)

    # --- the central learner's counts ---------------------------------------------------

    def send_counts(self, rows: bytes, vals: bytes) -> None:
        """My own counts to every other module."""
        node = self.node
        w = node.where
        payload = encode("counts", node.run_id, src=node.i, e=w.e, g=w.g, rows=rows, vals=vals)
        others = [j for j in range(node.n) if j != node.i]
        for j in others:
            key = node.keys.of("counts", dst=j, src=node.i)
            node.bus.put(key, payload)
            self.said[("counts", w.e, 0, j)] = (key, payload)
        self.resend.start([j for j in others if j not in node.inbox.counts], time.monotonic())

    # --- timers, and copies ------------------------------------------------------------

    def due(self, now: float, kind: str, key, r: int, phase: int) -> None:
        """Mine again, to each neighbour whose message of (key, r, phase) is late."""
        for j in self.resend.due(now):
            self.node.again(self.said[(key, r, phase, j)], kind)

    def heard(self, src: int) -> None:
        """A neighbour's message that I waited for: its timer stops."""
        took = self.resend.answered(src, time.monotonic())
        if took:
            self.node.tally.recovered(took)

    def copy(self, kind: str, key, r: int, phase: int, src: int) -> None:
        """A neighbour sent again what I took already: it has not heard mine."""
        self.node.copy_came(kind, self.said.get((key, r, phase, src)), kind)


class Answers:
    """My answers to the world (act, done, theta), each kept with what it answers: sent
    again when the world sends me its request again (it has not heard me), and, for done
    and theta, until the world goes on (the next episode's obs, or bye)."""

    def __init__(self, node):
        self.node = node
        self.held: dict = {}  # kind -> (what it answers, sent)
        self.until_heard = node.bus.delivery.timer()

    def clear(self) -> None:
        self.held = {}
        self.until_heard.clear()

    def send(self, kind: str, of, **fields) -> None:
        """Answer ``of`` (a step, an episode, a generation) with a message of ``kind``."""
        self.held[kind] = (of, self.node.send(kind, **fields))
        if kind != "act":  # the world's next request says it has an act
            self.until_heard.start(["world"], time.monotonic())

    def heard(self) -> None:
        """The world went on: it has my done."""
        self.until_heard.clear()

    def due(self, now: float, *kinds: str) -> None:
        """The world has not gone on in time: my answers of ``kinds`` again."""
        for _ in self.until_heard.due(now):
            for kind in kinds:
                if kind in self.held:
                    self.node.again(self.held[kind][1], kind)

    def copy(self, kind: str, answer: str, of) -> None:
        """A copy of a request of the world's that I took already: my answer to it, again."""
        held = self.held.get(answer)
        self.node.copy_came(kind, held[1] if held is not None and held[0] == of else None,
                            answer)
