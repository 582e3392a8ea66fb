"""What the world server and a module node share: sending, the loop that handles what
arrives and decides what happens next, and the count of dropped messages.

Each process declares ``HANDLERS``, the kinds it takes and the method for each; the
map is checked when the process starts. A handler records what arrived, and at most
answers it at once (a copy's answer sent again, an end's ``ended``, a ping); or it
refuses it with BadMessage (or the exchange's Refused). It makes no transition: every
one is in the process's ``transition``, which ``decide`` makes one after another, after
each arrival and whenever the time ``wake`` asked for comes, until ``wake`` says the
process is done. A message that is not one of ours, or that a handler refuses, is
dropped, counted and logged, and changes nothing.
"""
from __future__ import annotations

import enum
import logging
import time
from dataclasses import dataclass
from typing import Callable, ClassVar

from . import BadMessage, Bus, decode, encode
from .session import ANSWER, POKE
from . import kinds as K
from ..rules.exchange import Refused


class EndpointError(RuntimeError):
    """The process cannot go on; the message says why."""


class Tally:
    """What a process drops and sends again, counted: bad messages by reason (the first
    ``limit`` logged), late ones, the copies it sent again and the duplicates it dropped,
    by kind, and the longest a message took to come through when it was sent again."""

    def __init__(self, who: str, log, limit: int = 50):
        self.who, self.log, self.limit = who, log, limit
        self.counts: dict[str, int] = {}  # bad messages, by reason
        self.late = 0
        self.resent: dict[str, int] = {}
        self.duplicates: dict[str, int] = {}
        self.slowest = 0.0  # seconds

    @property
    def total(self) -> int:
        return sum(self.counts.values())

    def bad(self, key: str, reason: str) -> None:
        kind = reason.split(" (")[0]
        self.counts[kind] = self.counts.get(kind, 0) + 1
        n = self.total
        if n <= self.limit:
            self.log(f"{self.who}: dropped a message on {key}: {reason}")
        elif n == self.limit + 1:
            self.log(f"{self.who}: more bad messages; from now on they are only counted")

    def again(self, kind: str) -> None:
        self.resent[kind] = self.resent.get(kind, 0) + 1

    def duplicate(self, kind: str) -> None:
        self.duplicates[kind] = self.duplicates.get(kind, 0) + 1

    def recovered(self, seconds: float) -> None:
        """A message sent again came through, ``seconds`` after it was first sent."""
        self.slowest = max(self.slowest, seconds)

    def books(self) -> dict:
        """As a module reports them to the world (``theta.books``), and a checkpoint keeps
        them."""
        return {"bad": dict(self.counts), "late": self.late, "resent": dict(self.resent),
                "duplicates": dict(self.duplicates),
                "slowest_ms": round(1e3 * self.slowest, 3)}

    def totals(self) -> dict:
        """The counts a watcher sees (the ``status`` kind): bad, late, sent again."""
        return {"bad": self.total, "late": self.late, "resent": sum(self.resent.values())}

    def restore(self, books: dict) -> None:
        self.counts, self.late = dict(books["bad"]), books["late"]
        self.resent, self.duplicates = dict(books["resent"]), dict(books["duplicates"])
        self.slowest = books["slowest_ms"] / 1e3


@dataclass
class Where:
    """Where a process is: episode e (E at the end of the run), generation g, its phase,
    the step of that phase, and when the phase began (monotonic seconds)."""
    e: int
    g: int
    phase: enum.Enum
    t: int = 0
    since: float = 0.0


class Endpoint:
    """A process on the bus: the world server or a module node."""
    HANDLERS: ClassVar[dict[str, str]] = {}  # kind -> method name
    ACCEPTS: ClassVar[tuple[str, ...]] = ()  # destinations in a key that are ours

    def __init__(self, bus: Bus, who: str, timeout: float, src: int | None = None):
        self.bus, self.keys, self.who = bus, bus.keys, who
        self.timeout = timeout
        self.src = src  # my module id, which every kind I send carries; None: the world
        self.log = logging.getLogger(f"agreeswarm.{type(self).__name__}")
        self.tally = Tally(who, self.log.warning)
        self.run_id: str | None = None
        self.n: int | None = None
        self.where: Where | None = None
        self.moves = 0  # transitions made: decide goes on while they change
        self.tag: bytes | None = None  # the attachment of the message being handled
        self.size = 0  # and its payload's bytes
        self._dispatch = self._bind_handlers()
        self._routes: dict[str, object] = {}  # key -> _route's answer
        self._version = K.version[0]
        # key -> (payload, its decoded view): a copy sent again (its answer was lost) is
        # known by its bytes, without decoding and checking it again
        self._last: dict[str, tuple[bytes, object]] = {}

    def _bind_handlers(self) -> dict:
        unknown = sorted(set(self.HANDLERS) - set(K.TABLE))
        missing = sorted(k for k, m in self.HANDLERS.items()
                         if not callable(getattr(self, m, None)))
        if unknown or missing:
            raise TypeError(f"{type(self).__name__}: handlers for unknown kinds {unknown}, "
                            f"or without a method {missing}")
        return {k: getattr(self, m) for k, m in self.HANDLERS.items()}

    # --- sending -------------------------------------------------------------------------

    def message(self, kind: str, dst: int | None = None, **fields) -> tuple[str, bytes]:
        """(key, payload) of a message of ``kind`` to module ``dst`` (or to whoever the
        kind goes to), from me."""
        if self.src is not None:
            fields["src"] = self.src
        return self.keys.of(kind, dst=dst, src=self.src), encode(kind, self.run_id, **fields)

    def send(self, kind: str, dst: int | None = None, **fields) -> tuple[str, bytes]:
        """Send a message; its (key, payload), to send it again."""
        sent = self.message(kind, dst, **fields)
        self.bus.put(*sent)
        return sent

    def show(self, kind: str, fields: Callable[[], dict]) -> None:
        """A message for watchers (``Kind.to_watchers``): ``fields()`` is made and sent only
        while someone subscribes to it. Otherwise it costs a dict lookup."""
        if self.bus.watched(self.keys.of(kind, src=self.src)):
            self.send(kind, **fields())

    def again(self, sent: tuple[str, bytes], kind: str, answer: bool = False) -> None:
        """A message sent before, sent again: a POKE (its answer did not come), or the
        ANSWER to a peer's POKE."""
        self.bus.put(*sent, ANSWER if answer else POKE)
        self.tally.again(kind)

    @property
    def poked(self) -> bool:
        """Is the message being handled one to answer, if it is a copy? (Not an ANSWER.)"""
        return self.tag != ANSWER

    def copy_came(self, kind: str, answer: tuple[str, bytes] | None, answer_kind: str) -> None:
        """A copy of a ``kind`` message I took already: a duplicate, counted. Unless the
        copy is itself an ANSWER, its sender has not heard my ``answer`` (if I have one):
        it goes again, as an ANSWER."""
        self.tally.duplicate(kind)
        if answer is not None and self.poked:
            self.again(answer, answer_kind, answer=True)

    # --- the loop ------------------------------------------------------------------------

    def transition(self, now: float) -> None:
        """One pass over the process's transitions: make the one that is due, if any."""
        raise NotImplementedError

    def wake(self, now: float) -> float | None:
        """When to decide again if nothing arrives; None when the process is done."""
        raise NotImplementedError

    def to(self, phase: enum.Enum, **where) -> None:
        """A transition: to ``phase``, with ``where``'s fields changed (e, t, ...)."""
        self.where.phase, self.where.since = phase, time.monotonic()
        for k, v in where.items():
            setattr(self.where, k, v)
        self.moves += 1

    def decide(self, now: float) -> float | None:
        """Make every transition that is due, one after another, until none is; then
        when to be woken."""
        moves = None
        while moves != self.moves:
            moves = self.moves
            self.transition(now)
            now = time.monotonic()
        return self.wake(now)

    def loop(self) -> None:
        """Handle what arrives, and decide after each arrival, until ``decide`` is done."""
        while True:
            wake = self.decide(time.monotonic())
            if wake is None:
                return
            item = self.bus.next(max(0.0, wake - time.monotonic()))
            if item is not None:
                self.handle(item)

    # --- what arrives -------------------------------------------------------------------

    def handle(self, item) -> None:
        if item.query is not None:
            self.on_query(item.query)
        elif item.alive is not None:
            self.on_alive(item.key, item.alive)
        else:
            self.tag, self.size = item.tag, len(item.payload)
            try:
                route = self._routes.get(item.key)
                if route is None or self._version != K.version[0]:
                    route = self._route(item.key)
                if type(route) is BadMessage:
                    raise route
                kind, handler, src = route
                handler(self._decoded(kind, item, src), src)
            except (BadMessage, Refused) as e:
                self.tally.bad(item.key, str(e))

    def _route(self, key: str):
        """(kind, handler, sender id) of a key, or the BadMessage that refuses it: worked out
        once a key, as keys repeat (and again when a kind is registered)."""
        if self._version != K.version[0] or len(self._routes) > 100_000:  # junk keys
            self._routes, self._version = {}, K.version[0]
        try:
            kind, dst, src = self.keys.parse(key)
            if dst not in self.ACCEPTS and dst != self.address:
                raise BadMessage(f"not addressed to {self.who}")
            handler = self._dispatch.get(kind)
            if handler is None:
                raise BadMessage(f"{self.who} takes no {kind} messages")
            route = (kind, handler, src)
        except BadMessage as e:
            route = e
        self._routes[key] = route
        return route

    def _decoded(self, kind: str, item, src: int | None):
        """The message's view: decoded and checked, or, for the same bytes on the same key
        as the last one (a copy), the view it had then."""
        last = self._last.get(item.key)
        if last is not None and last[0] == item.payload:
            return last[1]
        m = decode(kind, item.payload, self.run_id, self.n, src)
        self._last[item.key] = (item.payload, m)
        return m

    @property
    def address(self) -> str:
        """The destination in a key that means this process ('world' or its id)."""
        return "world" if self.src is None else str(self.src)

    def on_query(self, query) -> None:
        """A query on one of our queryables (none by default)."""

    def on_alive(self, key: str, alive: bool) -> None:
        """A liveliness token appeared or went."""


def setup_logging(level: str) -> None:
    """Our log lines on stderr, as they are (each names its process)."""
    logging.basicConfig(level=level.upper(), format="%(message)s", force=True)
