"""What the world server and a module node share: a session, publishing, waiting with a
timeout, dispatching each message to its declared handler, and logging.

Each process declares ``HANDLERS``, the kinds it takes and the method for each; the
map is checked when the process starts, so a missing handler is an error at once,
not in the middle of a run. Everything that arrives comes through ``handle`` on the
process's own thread: it is decoded and checked (``bus.decode``), then handed to the
handler. A message that is not one of ours, or that a handler refuses, is dropped,
counted and logged, and changes nothing.
"""
from __future__ import annotations

import logging
import time
from typing import ClassVar

from .bus import SCHEMA, BadCounter, BadMessage, Bus, encode
from .exchange import Refused

LOG_LEVELS = ("debug", "info", "warning", "error")


class EndpointError(RuntimeError):
    """The process cannot go on; the message says why."""


def _listening(endpoint: str) -> bool:
    """Does something accept TCP connections at this tcp/ or tls/ endpoint?"""
    import re
    import socket
    m = re.match(r"^(?:tcp|tls)/\[?([^\]]+?)\]?:(\d+)$", endpoint or "")
    if not m:
        return False
    try:
        with socket.create_connection((m.group(1), int(m.group(2))), timeout=1.0):
            return True
    except OSError:
        return False


def open_session(conf, what: str, retry_for: float = 0.0, connect: str | None = None,
                 who: str = ""):
    """``zenoh.open(conf)``, tried again for ``retry_for`` seconds (a router may come up
    after its clients). A failure is an EndpointError with Zenoh's first line. When the
    router at ``connect`` is up but the session cannot open, its credentials were
    refused: that fails at once, naming ``who``, rather than after the wait.

    Refused means refused twice in a row with the router up: a router that comes up
    while an attempt is under way is found listening after that attempt failed."""
    import zenoh
    limit = time.monotonic() + retry_for
    was_up = False
    while True:
        try:
            return zenoh.open(conf)
        except Exception as e:
            first = str(e).split("  at ")[0].strip().splitlines()
            why = first[0] if first else type(e).__name__
            up = bool(connect) and _listening(connect)
            if up and was_up:
                raise EndpointError(f"{who or 'this process'}: the router at {connect} refused "
                                    f"the session (wrong user, password or certificate, or "
                                    f"none given for a closed swarm): {why}") from None
            was_up = up
            if not up:  # a router that is up gets its second attempt at once, wait or not
                if time.monotonic() >= limit:
                    raise EndpointError(f"cannot {what}: {why}") from None
                time.sleep(0.5)


class Endpoint:
    """A process on the bus: the world server or a module node."""
    HANDLERS: ClassVar[dict[str, str]] = {}  # kind -> method name
    ACCEPTS: ClassVar[tuple[str, ...]] = ()  # destinations in a key that are ours
    Error: ClassVar[type[EndpointError]] = EndpointError

    def __init__(self, bus: Bus, who: str, timeout: float):
        self.bus, self.keys, self.who = bus, bus.keys, who
        self.timeout = timeout
        self.log = logging.getLogger(f"agreeswarm.{type(self).__name__}")
        self.bad = BadCounter(who, self.log.warning)
        self.run_id: str | None = None
        self.n: int | None = None
        self._dispatch = self._bind_handlers()

    def _bind_handlers(self) -> dict:
        unknown = sorted(set(self.HANDLERS) - set(SCHEMA))
        missing = sorted(k for k, m in self.HANDLERS.items() if not callable(getattr(self, m,
                                                                                       None)))
        if unknown or missing:
            raise TypeError(f"{type(self).__name__}: handlers for unknown kinds {unknown}, "
                            f"or without a method {missing}")
        return {k: getattr(self, m) for k, m in self.HANDLERS.items()}

    # --- sending and waiting ------------------------------------------------------------

    def put(self, key: str, kind: str, **fields) -> None:
        self.bus.put(key, encode(kind, self.run_id, **fields))

    def wait(self, ready, what: str = "", timeout: float | None = None, fail=None) -> None:
        """Handle arrivals until ``ready()``. After the timeout, fail: with ``fail()``'s
        message when given (it can say who is missing), else naming ``what``."""
        timeout = self.timeout if timeout is None else timeout
        limit = time.monotonic() + timeout
        while not ready():
            left = limit - time.monotonic()
            if left <= 0:
                raise self.Error(fail() if fail else
                                 f"{self.who}: waited {timeout:g} s for {what}")
            item = self.bus.next(left)
            if item is not None:
                self.handle(item)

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
                handler(self.decode(kind, item.payload, src), src)
            except (BadMessage, Refused) as e:
                self.bad.bad(item.key, str(e))

    def decode(self, kind: str, payload: bytes, src):
        from .bus import decode
        return decode(kind, payload, self.run_id, self.n, src)

    @property
    def address(self) -> str:
        """The destination in a key that means this process ('world' or its id)."""
        return "world"

    def on_query(self, query) -> None:
        """A query on one of our queryables (none by default)."""

    def on_alive(self, key: str, alive: bool) -> None:
        """A liveliness token appeared or went."""


def setup_logging(level: str) -> None:
    """Our log lines on stderr, as they are (each names its process)."""
    logging.basicConfig(level=level.upper(), format="%(message)s", force=True)
