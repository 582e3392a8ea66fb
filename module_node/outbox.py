"""What a module has sent and may have to send again: its rounds, counts and thetas to
other modules (``Neighbours``), and its answers to the world (``Answers``).

Each message to a module is kept, by exchange, round, phase and receiver. A timer runs
for every partner whose message of the round under way has not come (``resend.py``):
when it fires, mine goes again, as a POKE. A partner that sends me a copy of a message I
took already has not heard me: it gets mine again, as an ANSWER (an ANSWER itself is
never answered). ``Answers`` sends through the node's ``Endpoint.send``; ``Neighbours``
encodes a round's payload once and puts the same bytes to every partner (``Bus.put``).
Both send again through ``Endpoint.again`` and ``copy_came``, which count what goes
again; what an exchange computes is ``agreeswarm/rules/exchange.py``.
"""
from __future__ import annotations

import time

from agreeswarm.bus import encode
from agreeswarm.bus.endpoint import Endpoint
from agreeswarm.rules.exchange import Exchange


class Neighbours:
    """Module ``me``'s messages to other modules: its exchanges (of ``wire`` kind), its
    counts for the central learner and its theta for its neighbours (average-theta)."""

    def __init__(self, out: Endpoint, me: int, wire: str):
        self.out, self.me, self.wire = out, me, wire
        self.resend = out.bus.timer(wire)
        self.said: dict = {}  # (exchange key or "counts", round or e, phase, dst) -> sent

    def clear(self) -> None:
        self.resend.clear()
        self.said = {}

    def send_round(self, key, ex: Exchange, g: int) -> None:
        """My messages of the round (or phase) under way of exchange ``key``, the same to
        every partner; a timer for each partner whose message has not come."""
        e, stage, t = key
        extra = {"stage": stage, "t": t} if self.wire == "agree" else {}
        payloads = {}
        for dst, fields in ex.take_outgoing():
            payload = payloads.get(id(fields))
            if payload is None:
                payload = payloads[id(fields)] = encode(self.wire, self.out.run_id, src=self.me,
                                                        e=e, g=g, **extra, **fields)
            sent = (self.out.keys.of(self.wire, dst=dst, src=self.me), payload)
            self.out.bus.put(*sent)
            self.said[(key, ex.round, ex.phase, dst)] = sent
        self.resend.start(ex.missing(), time.monotonic())

    def ended(self, key) -> None:
        """Exchange ``key`` is over: no timers; its last messages kept for the slow ones."""
        self.resend.clear()
        self.said = {k: v for k, v in self.said.items() if k[0] == key}

    def send_counts(self, e: int, g: int, cells: bytes, tallies: bytes, others: list[int],
                    missing: list[int]) -> None:
        """My own counts of episode e (``Values.tallies``) to every other module; a timer
        for those whose counts have not come."""
        payload = encode("counts", self.out.run_id, src=self.me, e=e, g=g, cells=cells,
                         tallies=tallies)
        self._send_each("counts", e, payload, others, missing)

    def send_theta(self, e: int, g: int, theta, links: list[int], missing: list[int]) -> None:
        """average-theta: my theta after my update of episode e, with my neighbour count
        (their weights need it), to each neighbour; a timer for those whose theta has not
        come. Only the last episode's are kept, for a neighbour that still waits."""
        self.said = {k: v for k, v in self.said.items() if k[0] != "consensus"}
        payload = encode("consensus", self.out.run_id, src=self.me, e=e, g=g,
                         degree=len(links), theta=theta.astype("<f8").tobytes())
        self._send_each("consensus", e, payload, links, missing)

    def _send_each(self, kind: str, e: int, payload: bytes, dsts: list[int],
                   missing: list[int]) -> None:
        """``payload`` (of ``kind``, episode e) to each of ``dsts``, kept to send again; a
        timer for each of ``missing``."""
        for j in dsts:
            sent = (self.out.keys.of(kind, dst=j, src=self.me), payload)
            self.out.bus.put(*sent)
            self.said[(kind, e, 0, j)] = sent
        self.resend.start(missing, time.monotonic())

    def due(self, now: float, kind: str, key, r: int, phase: int) -> None:
        """Mine of (key, r, phase) again, to each partner whose message is late."""
        for j in self.resend.due(now):
            self.out.again(self.said[(key, r, phase, j)], kind)

    def heard(self, src: int) -> None:
        """A partner's message that I waited for: its timer stops."""
        took = self.resend.answered(src, time.monotonic())
        if took:
            self.out.tally.recovered(took)

    def copy(self, kind: str, key, r: int, phase: int, src: int) -> None:
        """A partner sent again what I took already: it has not heard mine."""
        self.out.copy_came(kind, self.said.get((key, r, phase, src)), kind)


class Answers:
    """My answers to the world (act, done, theta), each kept with what it answers: sent
    again when the world sends me its request again (it has not heard me), and, for done
    and theta, until the world goes on (the next episode's obs, or bye)."""

    def __init__(self, out: Endpoint):
        self.out = out
        self.held: dict = {}  # kind -> (what it answers, sent)
        self.until_heard = out.bus.timer("done")

    def clear(self) -> None:
        self.held = {}
        self.until_heard.clear()

    def send(self, kind: str, of, **fields) -> None:
        """Answer ``of`` (a step, an episode, a generation) with a message of ``kind``."""
        self.held[kind] = (of, self.out.send(kind, **fields))
        if kind != "act":  # the world's next request says it has an act
            self.until_heard.start(["world"], time.monotonic())

    def heard(self) -> None:
        """The world went on: it has my done. How long it took is the round trip the timer
        learns (the world goes on when the last module is done), so that it waits as long
        as the world does, not its first guess, before it sends my done again."""
        self.until_heard.answered("world", time.monotonic())
        self.until_heard.clear()

    def due(self, now: float, *kinds: str) -> None:
        """The world has not gone on in time: my answers of ``kinds`` again."""
        for _ in self.until_heard.due(now):
            for kind in kinds:
                if kind in self.held:
                    self.out.again(self.held[kind][1], kind)

    def copy(self, kind: str, answer: str, of) -> None:
        """A copy of a request of the world's that I took already: my answer to it, again."""
        held = self.held.get(answer)
        self.out.copy_came(kind, held[1] if held is not None and held[0] == of else None,
                           answer)
