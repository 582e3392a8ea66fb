"""Sessions: one place that configures Zenoh for the swarm, ``connect`` for every process
(the router, the world, a module), and ``Bus``, a process's inbox and outbox.

Every session has multicast scouting off and explicit endpoints only. What arrives
waits in each declaration's channel; a thread of the process's own moves it to one
queue, which the process reads in its main thread. No Zenoh thread ever waits for
Python.
"""
from __future__ import annotations

import json
import logging
import os
import queue
import re
import socket
import threading
import time
from contextlib import contextmanager, nullcontext
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator

from . import security
from .resend import Resend
from .keys import Keys
from .kinds import TABLE
from .transport import best_effort, delivery, listening, transport_of

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
MODES = ("peer", "client")
ENDPOINT_RE = re.compile(r"^(tcp|udp|tls|quic|ws|unixsock-stream)/\S+$")
ATOMIC = ("access_control",)  # config sections set whole, not key by key
# Zenoh's runtime in one thread (its pools handed over to it), for the world and the
# modules: many processes share the cores, and every thread more is a handoff and a
# context switch per message (benchmarks/swarm.py). A ZENOH_RUNTIME of the user's is kept.
RUNTIME = ("(app: (worker_threads: 1), acc: (handover: app), tx: (handover: app), "
           "rx: (handover: app), net: (handover: app))")
# A router's receiving threads: one per module, and two more. Zenoh sets a 10 s SO_LINGER
# on its TCP links and closes a dead link in one of these threads, so close(2) blocks it
# for 10 s while the socket holds unsent bytes. With Zenoh's 2, two dead modules
# deafened the router to every live one (docs/faults.md, "Networks").
ROUTER_RUNTIME = "(rx: (worker_threads: {}))"


class ConnectError(RuntimeError):
    """A process cannot join the swarm; the message names it and says why."""


def check_endpoint(endpoint: str, option: str) -> str:
    if not ENDPOINT_RE.match(endpoint or ""):
        raise ValueError(f"{option} must look like tcp/HOST:PORT, got {endpoint!r}")
    return endpoint


def use_lean_runtime() -> None:
    """Before this process's first session: Zenoh's runtime in one thread."""
    os.environ.setdefault("ZENOH_RUNTIME", RUNTIME)


@contextmanager
def router_runtime(modules: int) -> Iterator[None]:
    """Around this process's first session: a receiving thread per module, and two. Zenoh
    reads ZENOH_RUNTIME once, as the session opens; it is gone again after, so that the
    processes this one starts (swarm run's world and modules) choose their own."""
    if "ZENOH_RUNTIME" in os.environ:  # the user's
        yield
        return
    os.environ["ZENOH_RUNTIME"] = ROUTER_RUNTIME.format(max(modules, 0) + 2)
    try:
        yield
    finally:
        del os.environ["ZENOH_RUNTIME"]


def _leaves(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        path = f"{prefix}{k}"
        if isinstance(v, dict) and path not in ATOMIC and v:
            out.update(_leaves(v, path + "/"))
        else:
            out[path] = v
    return out


def collided(key: str) -> str:
    """What a process says of a key in --zenoh-config that the swarm sets itself."""
    return f"--zenoh-config sets {key}, which the swarm sets itself; the swarm's value is used"


def session_config(mode: str, connect=(), listen=(), security: dict | None = None,
                   user_config: str | None = None, collisions: list | None = None):
    """A Zenoh config: no multicast scouting, explicit endpoints only.

    ``mode`` is ``router``, ``peer`` or ``client``. ``security`` (a nested dict of Zenoh
    keys: authentication, TLS, the access list) is set on top. ``user_config`` is a
    Zenoh config file (JSON5) of the user's, the base of everything: where it sets a
    key that we set too, ours wins and the key is added to ``collisions``.
    """
    import zenoh
    if user_config:
        try:
            conf = zenoh.Config.from_file(user_config)
        except zenoh.ZError as e:
            raise ValueError(f"--zenoh-config {user_config}: {str(e).splitlines()[0]}") from None
    else:
        conf = zenoh.Config()
    default = zenoh.Config()
    # shared memory off: with it, by Zenoh's defaults, a sender of large payloads (a
    # flood's relays, at 100 modules) puts them in a pool of shared memory that its
    # receivers map, and the swarm holds far more memory (docs/benchmarks.md, "the
    # swarm's memory at 100 modules")
    ours = {"mode": mode, "scouting/multicast/enabled": False,
            "transport/shared_memory/enabled": False,
            "connect/endpoints": list(connect), "listen/endpoints": list(listen),
            **_leaves(security or {})}
    for key, value in ours.items():
        given = conf.get_json(key)
        if user_config and given != default.get_json(key) and json.loads(given) != value \
                and collisions is not None:
            collisions.append(key)
        conf.insert_json5(key, json.dumps(value))
    return conf


def peer_listen(connect: str) -> list[str]:
    """Where a peer listens for its peers: any free port, on the address it reaches its
    router from. A router on loopback (IPv4 or IPv6) keeps the peers on loopback; no
    port opens beyond the interface the swarm already uses."""
    m = re.match(r"^(tcp|udp)/(.+):\d+$", connect or "")
    if not m:
        return []
    proto, host = m.group(1), m.group(2)
    bare = host[1:-1] if host.startswith("[") else host
    if bare == "localhost" or _is_loopback(bare):
        return [f"{proto}/{host}:0"]
    try:  # the local address of the route to the router (connecting UDP sends nothing)
        family = socket.AF_INET6 if ":" in bare else socket.AF_INET
        with socket.socket(family, socket.SOCK_DGRAM) as s:
            s.connect((bare, 9))
            local = s.getsockname()[0]
    except OSError:
        return []  # no route: no peer links, everything through the router
    return [f"{proto}/[{local}]:0" if ":" in local else f"{proto}/{local}:0"]


def _is_loopback(host: str) -> bool:
    import ipaddress
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def open_session(conf, what: str, retry_for: float = 0.0, connect: str | None = None,
                 who: str = ""):
    """``zenoh.open(conf)``, tried again for ``retry_for`` seconds (a router may come up
    after its clients). A failure is a ConnectError with Zenoh's first line. When the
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
        except zenoh.ZError as e:
            first = str(e).split("  at ")[0].strip().splitlines()
            why = first[0] if first else type(e).__name__
            up = bool(connect) and listening(connect)
            if up and was_up:
                raise ConnectError(f"{who or 'this process'}: the router at {connect} refused "
                                   f"the session (wrong user, password or certificate, or "
                                   f"none given for a closed swarm): {why}") from None
            was_up = up
            if not up:  # a router that is up gets its second attempt at once, wait or not
                if time.monotonic() >= limit:
                    raise ConnectError(f"{who or 'this process'}: cannot {what}: {why}") \
                        from None
                time.sleep(0.5)


@dataclass(frozen=True)
class Join:
    """How a process joins swarm ``name``: as its router, listening at ``listen``; else
    through ``connect``, as a client when it has ``keys`` (the router checks them), else
    as ``mode`` (default peer). ``keys``: the role's Zenoh keys (its credentials, read
    once: ``security.read``). ``user_config``: a Zenoh config of the user's under ours.
    A session that joins tries for ``retry_for`` seconds; a router sizes its receiving
    threads to ``modules``. Over QUIC each datagram goes ``copies`` times."""
    name: str
    listen: str | None = None
    connect: str | None = None
    mode: str | None = None
    keys: dict | None = None
    user_config: str | None = None
    retry_for: float = 0.0
    modules: int = 0
    copies: int = 1


def role_name(role: str) -> str:
    """A role as a message names it: the world, module 3."""
    return {"router": "the router", "world": "the world"}.get(role, role.replace("-", " "))


def credentials(path: Path | None, role: str) -> security.Credentials:
    """``role``'s credentials, read once (none: an open bus); a file it cannot use is a
    failure to join, as the router's refusal is."""
    if path is None:
        return security.Credentials({}, role)
    try:
        return security.read(path, role)
    except security.SecurityError as e:
        raise ConnectError(f"{role_name(role)}: {e}") from None


def observer(name: str, endpoint: str, user_config: str | None = None,
             retry_for: float = 0.0) -> Join:
    """How an observer (swarm watch, a benchmark) joins: a client of the router at
    ``endpoint``."""
    return Join(name, connect=endpoint, mode="client", user_config=user_config,
                retry_for=retry_for)


@contextmanager
def connect(role: str, join: Join, warn: Callable[[str], None] | None = None
            ) -> Iterator["Bus"]:
    """A session of ``role`` (``router``, ``world``, ``module-<i>``, ``observer``) as
    ``join`` says, as a Bus, closed on leaving. The transport is the endpoint's
    (``transport.py``). Every collision with the user's config is reported through
    ``warn``. Failures are ConnectError."""
    who = role_name(role)
    auth, listen, to = join.keys, join.listen, join.connect
    if listen:
        mode, eps, what = "router", [listen], f"listen on {listen}"
    else:
        use_lean_runtime()  # not a router: a lean runtime
        mode = "client" if auth else (join.mode or "peer")
        eps, what = (peer_listen(to) if mode == "peer" else []), f"reach {to}"
    clash: list[str] = []
    try:
        conf = session_config(mode, connect=[to] if to else [], listen=eps, security=auth,
                              user_config=join.user_config, collisions=clash)
    except ValueError as e:
        raise ConnectError(str(e)) from None
    if join.retry_for and not listen:
        what += f" within {join.retry_for:g} s"
    with router_runtime(join.modules) if listen else nullcontext():
        session = open_session(conf, what, join.retry_for, to if auth and not listen else None,
                               who)
    for key in clash:
        (warn or logging.getLogger("agreeswarm").warning)(collided(key))
    with session:
        bus = Bus(session, Keys(join.name), transport_of(listen or to), join.copies)
        try:
            yield bus
        finally:
            bus.close()


# --- one process's inbox and outbox ---------------------------------------------------

@dataclass
class Item:
    """One thing that arrived: a sample on a key, a liveliness change, or a query."""
    key: str
    payload: bytes | None
    alive: bool | None = None  # liveliness: True when a token appears, False when it goes
    query: object | None = None
    tag: bytes | None = None  # the sample's attachment: POKE, ANSWER, or none


# samples one declaration holds until the process's own thread takes them. A full channel
# would stop the Zenoh thread that pushes into it: far more than any burst the swarm sends
CHANNEL = 1 << 16

# a message sent again carries one of these as its Zenoh attachment: POKE, sent again
# because its answer did not come; ANSWER, a copy sent again to answer a POKE. A receiver
# answers a copy of what it has already taken unless that copy is itself an ANSWER, so
# two processes never answer each other's copies for ever.
POKE, ANSWER = b"p", b"a"


class Bus:
    """A process's connection: what arrives goes on one queue, unread.

    Each declaration (subscriber, liveliness subscriber, queryable) has a Zenoh channel
    and a thread of this process that moves what comes out of it onto the queue. Zenoh's
    own threads only push into the channel: they never wait for the GIL. (A Zenoh thread
    that called into Python waited for the GIL at every sample; with the swarm's lean
    runtime it is the thread that also sends the keep-alives, so a process busy for 10 s
    in Python, or a burst of samples on a starved host, lost its session when the router
    expired its lease: docs/faults.md.) Everything else (decoding, checks, replies)
    happens in the caller's thread, in ``next``.

    Publications are reliable, but for a ``datagram`` kind over QUIC, which goes best
    effort (``transport.py``; ``copies`` times). Their congestion control is the kind's
    (``Kind.once``): a kind that is sent again until answered is dropped by a queue that
    stays full, rather than block. A blocked put stalls the sender, and, in the router,
    every later message of that sender, behind one dead or starved receiver
    (docs/faults.md, "Networks").
    """

    def __init__(self, session, keys: Keys, transport: str = "tcp", copies: int = 1):
        import zenoh
        self._zenoh = zenoh
        self.session = session
        self.keys = keys
        self.transport, self.copies = transport, copies
        self.q: queue.SimpleQueue = queue.SimpleQueue()
        self._decls: list = []
        self._drains: list[threading.Thread] = []  # one a declaration, ended by close
        self._pubs: dict[str, object] = {}
        self._twins: dict[str, int] = {}  # key -> copies of each put, beyond the first
        self._kinds: dict[str, str] = {}  # key -> its kind
        # what this process sent for the first time, by kind: [messages, bytes] (a message
        # sent again, and a datagram's copies, are counted apart: Tally.resent)
        self.traffic: dict[str, list[int]] = {}
        self._matching: dict[str, list[bool]] = {}
        self._alive = keys.root + "/alive/"  # the liveliness keys' prefix

    def _handler(self):
        return self._zenoh.handlers.FifoChannel(CHANNEL)

    def _drained(self, decl):
        """``decl`` (declared with ``_handler``), kept; a thread moves what it receives to
        the queue, until it is undeclared."""
        def drain():
            for x in decl:
                self.q.put(x)
        t = threading.Thread(target=drain, daemon=True, name=f"bus {decl.key_expr}")
        t.start()
        self._drains.append(t)
        self._decls.append(decl)
        return decl

    def subscribe(self, key: str):
        """Samples on ``key`` into the queue; the subscriber, for ``unsubscribe``."""
        return self._drained(self.session.declare_subscriber(key, self._handler()))

    def unsubscribe(self, sub) -> None:
        self._decls.remove(sub)
        sub.undeclare()

    def watch(self, key: str) -> None:
        """Liveliness of the tokens on ``key``, including those that exist already."""
        self._drained(self.session.liveliness().declare_subscriber(key, self._handler(),
                                                                  history=True))

    def serve(self, key: str) -> None:
        self._drained(self.session.declare_queryable(key, self._handler()))

    def token(self, key: str) -> None:
        self._decls.append(self.session.liveliness().declare_token(key))

    def timer(self, kind: str) -> Resend:
        """A retransmission timer for requests of ``kind``, as its link needs (resend.py)."""
        return delivery(kind, self.transport).timer()

    def _publisher(self, key: str):
        pub = self._pubs.get(key)
        if pub is None:
            z = self._zenoh
            kind = self._kinds[key] = self.keys.parse(key)[0]
            datagram = best_effort(kind, self.transport)
            pub = self._pubs[key] = self.session.declare_publisher(
                key, congestion_control=z.CongestionControl.BLOCK if TABLE[kind].once
                else z.CongestionControl.DROP, reliability=z.Reliability.BEST_EFFORT
                if datagram else z.Reliability.RELIABLE)
            self._twins[key] = self.copies - 1 if datagram else 0
        return pub

    def declare(self, keys) -> None:
        """Publishers for ``keys``, now: a datagram sent on a key declared just before it
        can overtake the declaration, and the router drops it (transport.py)."""
        for key in keys:
            self._publisher(key)

    def put(self, key: str, payload: bytes, tag: bytes | None = None) -> None:
        pub = self._pubs.get(key)
        if pub is None:
            pub = self._publisher(key)
        pub.put(payload, attachment=tag)
        if tag is None:
            kind = self._kinds[key]
            n = self.traffic.get(kind)
            if n is None:
                n = self.traffic[kind] = [0, 0]
            n[0] += 1
            n[1] += len(payload)
        for _ in range(self._twins[key]):  # more copies of a datagram, never answered
            pub.put(payload, attachment=tag or ANSWER)

    def watched(self, key: str) -> bool:
        """Does anyone subscribe to ``key`` now? Zenoh's matching status of its publisher,
        kept by a listener (on Zenoh's thread, it only stores the flag), so that asking
        costs a dict lookup: a process builds a watchers' message only when it is true."""
        flag = self._matching.get(key)
        if flag is None:
            pub = self._publisher(key)
            flag = self._matching[key] = [False]
            self._decls.append(pub.declare_matching_listener(
                lambda status: flag.__setitem__(0, status.matching)))
            flag[0] = flag[0] or pub.matching_status.matching  # a match before the listener
        return flag[0]

    def query(self, key: str, timeout: float) -> list[bytes]:
        """Payloads of the replies to a get on ``key`` within ``timeout`` seconds."""
        out = []
        for reply in self.session.get(key, timeout=timeout):
            if reply.ok is not None:
                out.append(reply.ok.payload.to_bytes())
        return out

    def ask(self, key: str, timeout: float) -> list[bytes]:
        """``query`` again every second until a reply comes, for ``timeout`` seconds at
        most ([] if none came): a process that is still starting has not declared its
        queryable yet, and Zenoh then answers nothing at once."""
        limit = time.monotonic() + timeout
        while True:
            replies = self.query(key, 1.0)
            if replies or time.monotonic() >= limit:
                return replies
            time.sleep(0.2)

    def next(self, timeout: float | None) -> Item | None:
        """The next arrival, or None after ``timeout`` seconds."""
        try:
            x = self.q.get(timeout=timeout) if timeout is None or timeout > 0 \
                else self.q.get_nowait()
        except queue.Empty:
            return None
        z = self._zenoh
        if isinstance(x, z.Query):
            return Item(str(x.key_expr), None, query=x)
        key = str(x.key_expr)
        if key.startswith(self._alive):
            return Item(key, None, alive=x.kind == z.SampleKind.PUT)
        tag = x.attachment
        return Item(key, x.payload.to_bytes(), tag=None if tag is None else tag.to_bytes())

    def reply(self, query, key: str, payload: bytes) -> None:
        """Answer a query on ``key`` (the queryable's own key) and finish it."""
        with query:
            query.reply(key, payload)

    def close(self) -> None:
        """Undeclare everything; the session closes after (a declaration the router
        already dropped may fail to undeclare, which changes nothing)."""
        for d in [*reversed(self._decls), *self._pubs.values()]:
            try:
                d.undeclare()
            except self._zenoh.ZError:
                pass
        self._decls.clear()
        self._pubs.clear()
        self._matching.clear()
        # each drain ends with its declaration: none may be left inside Zenoh's channel
        # when the interpreter stops (a thread ended there aborts the process)
        for t in self._drains:
            t.join(timeout=2.0)
        self._drains.clear()
