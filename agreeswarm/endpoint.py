"""What the world server and a module node share: sending, the loop that handles what
arrives and decides what happens next, and the count of dropped messages.

Each process declares ``HANDLERS``, the kinds it takes and the method for each; the
map is checked when the process starts. A handler only records what arrived (or
refuses it with BadMessage); it never changes the flow. The process's ``decide``
holds every transition: the loop calls it after each arrival and whenever the time it
asked to be woken at comes, until it says the process is done. A message that is not
one of ours, or that a handler refuses, is dropped, counted and logged, and changes
nothing.
"""
from __future__ import annotations

import enum
import logging
import time
from dataclasses import dataclass
from typing import Callable, ClassVar

from .bus import BadMessage, Bus, decode, encode
from .bus import kinds as K
from .exchange import Refused

LOG_LEVELS = ("debug", "info", "warning", "error")


class EndpointError(RuntimeError):
    """The process cannot go on; the message says why."""


class BadCounter:
    """Counts and logs dropped messages: every one is counted, the first ``limit`` logged."""

    def __init__(self, who: str, log, limit: int = 50):
        self.who, self.log, self.limit = who, log, limit
        self.counts: dict[str, int] = {}
        self.late = 0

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
    Error: ClassVar[type[EndpointError]] = EndpointError

    def __init__(self, bus: Bus, who: str, timeout: float, src: int | None = None):
        self.bus, self.keys, self.who = bus, bus.keys, who
        self.timeout = timeout
        self.src = src  # my module id, which every kind I send carries; None: the world
        self.log = logging.getLogger(f"agreeswarm.{type(self).__name__}")
        self.bad = BadCounter(who, self.log.warning)
        self.run_id: str | None = None
        self.n: int | None = None
        self.where: Where | None = None
        self.moves = 0  # transitions made: decide goes on while they change
        self._dispatch = self._bind_handlers()

    def _bind_handlers(self) -> dict:
        unknown = sorted(set(self.HANDLERS) - set(K.TABLE))
        missing = sorted(k for k, m in self.HANDLERS.items()
                         if not callable(getattr(self, m, None)))
        if unknown or missing:
            raise TypeError(f"{type(self).__name__}: handlers for unknown kinds {unknown}, "
                            f"or without a method {missing}")
        return {k: getattr(self, m) for k, m in self.HANDLERS.items()}

    # --- sending -------------------------------------------------------------------------

    def send(self, kind: str, dst: int | None = None, **fields) -> None:
        """A message of ``kind`` to module ``dst`` (or to whoever the kind goes to)."""
        if self.src is not None:
            fields["src"] = self.src
        self.bus.put(self.keys.of(kind, dst=dst, src=self.src), encode(kind, self.run_id,
                                                                       **fields))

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

    def pump(self, until: Callable[[], bool], seconds: float) -> bool:
        """Handle arrivals until ``until()`` or for ``seconds``; whether it came true."""
        limit = time.monotonic() + seconds
        while not until():
            left = limit - time.monotonic()
            if left <= 0:
                return False
            item = self.bus.next(left)
            if item is not None:
                self.handle(item)
        return True

    # --- what arrives -------------------------------------------------------------------

    def handle(self, item) -> None:
        if item.query is not None:
            self.on_query(item.query)
        elif item.alive is not None:
            self.on_alive(item.key, item.alive)
        else:
            try:
                kind, dst, src = self.keys.parse(item.key)
                if dst not in self.ACCEPTS and dst != self.address:
                    raise BadMessage(f"not addressed to {self.who}")
                handler = self._dispatch.get(kind)
                if handler is None:
                    raise BadMessage(f"{self.who} takes no {kind} messages")
                handler(decode(kind, item.payload, self.run_id, self.n, src), src)
            except (BadMessage, Refused) as e:
                self.bad.bad(item.key, str(e))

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
