"""The swarm's wire: Zenoh session settings, key expressions and the msgpack schema.

Everything that crosses the bus is defined here, once: how a session is
configured, which key each kind of message uses, which fields each payload
holds, and how an incoming message is checked. The world server and the module
nodes only move messages through a ``Bus``; this file holds no learning rule.

Keys (all under ``swarm/<name>/``; ``<i>`` is a module id, ``*`` a broadcast):

| key                          | from -> to       | kind     |
|------------------------------|------------------|----------|
| ``module/<i>/obs``           | world -> i       | obs      |
| ``module/<i>/end``           | world -> i       | end      |
| ``module/<i>/agree/<j>``     | module j -> i    | agree    |
| ``module/<i>/relay/<j>``     | module j -> i    | relay    |
| ``module/*/counts/<j>``      | module j -> all  | counts   |
| ``module/*/hello``           | world -> all     | hello    |
| ``module/*/ping/<j>``        | module j -> all  | ping     |
| ``module/*/abort``           | world -> all     | abort    |
| ``module/*/bye``             | world -> all     | bye      |
| ``world/ready/<i>``          | i -> world       | ready    |
| ``world/act/<i>``            | i -> world       | act      |
| ``world/done/<i>``           | i -> world       | done     |
| ``world/theta/<i>``          | i -> world       | theta    |
| ``config``                   | queryable of the world: the run's resolved settings |
| ``alive/world``, ``alive/module/<i>`` | liveliness tokens |

A module subscribes to ``module/<i>/**`` (which also matches the ``module/*/...``
broadcasts), the world to ``world/**``. Agreement (``agree``, ``relay``) passes
between modules only: the world never sees it.
"""
from __future__ import annotations

import json
import os
import queue
import re
import secrets
from dataclasses import dataclass

import msgpack
import numpy as np

PROTOCOL = 4
DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
DEFAULT_NAME = "default"
MODES = ("peer", "client")
NAME_RE = re.compile(r"^[A-Za-z0-9_.-]+$")
ENDPOINT_RE = re.compile(r"^(tcp|udp|tls|quic|ws|unixsock-stream)/\S+$")
ROW_WIDTH = 10  # an observation row of counts on the wire: N_o(o), then C(o, 0..8)


class BadMessage(ValueError):
    """A payload that is not one of ours: the reason names what is wrong."""


# --- session settings, in one place ---------------------------------------------------

ATOMIC = ("access_control",)  # config sections set whole, not key by key
# Zenoh's runtime in one thread (its pools handed over to it), for the world and the
# modules: many processes share the cores, and every thread more is a handoff and a
# context switch per message (benchmarks/swarm.py). The router, which carries
# everyone's messages, keeps Zenoh's default. A ZENOH_RUNTIME of the user's is kept.
RUNTIME = ("(app: (worker_threads: 1), acc: (handover: app), tx: (handover: app), "
           "rx: (handover: app), net: (handover: app))")


def use_lean_runtime() -> None:
    """Before this process's first session: Zenoh's runtime in one thread."""
    os.environ.setdefault("ZENOH_RUNTIME", RUNTIME)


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

    ``mode`` is ``router``, ``peer`` or ``client``. A peer listens where it is told
    (for direct peer-to-peer links), or nowhere. ``security`` (a nested dict of Zenoh
    keys: authentication, TLS, the access list) is set on top. ``user_config`` is a
    Zenoh config file (JSON5) of the user's, the base of everything: where it sets a
    key that we set too, ours wins and the key is added to ``collisions``.
    """
    import zenoh
    if user_config:
        try:
            conf = zenoh.Config.from_file(user_config)
        except Exception as e:
            raise ValueError(f"--zenoh-config {user_config}: {str(e).splitlines()[0]}") from None
    else:
        conf = zenoh.Config()
    default = zenoh.Config()
    ours = {"mode": mode, "scouting/multicast/enabled": False,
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
    """Where a peer listens for its peers: the host of the endpoint it connects to,
    any free port (so peers on one machine talk directly, over loopback)."""
    m = re.match(r"^tcp/(.+):\d+$", connect)
    if not m:
        return []
    host = m.group(1)
    return [f"tcp/{host}:0"] if host in ("127.0.0.1", "localhost") else ["tcp/0.0.0.0:0"]


def check_name(name: str) -> str:
    if not NAME_RE.match(name or ""):
        raise ValueError(f"--name must be letters, digits, '.', '_' or '-', got {name!r}")
    return name


def check_endpoint(endpoint: str, option: str) -> str:
    if not ENDPOINT_RE.match(endpoint or ""):
        raise ValueError(f"{option} must look like tcp/HOST:PORT, got {endpoint!r}")
    return endpoint


# --- key expressions --------------------------------------------------------------------

class Keys:
    """The key expressions of one swarm, ``swarm/<name>/...``."""

    def __init__(self, name: str):
        self.name = check_name(name)
        self.root = f"swarm/{name}"
        r = self.root
        self.config = f"{r}/config"
        self.world_inbox = f"{r}/world/**"
        self.hello = f"{r}/module/*/hello"
        self.abort = f"{r}/module/*/abort"
        self.bye = f"{r}/module/*/bye"
        self.alive_world = f"{r}/alive/world"
        self.alive_modules = f"{r}/alive/module/*"

    def module_inbox(self, i: int) -> str:
        return f"{self.root}/module/{i}/**"

    def obs(self, i: int) -> str:
        return f"{self.root}/module/{i}/obs"

    def end(self, i: int) -> str:
        return f"{self.root}/module/{i}/end"

    def agree(self, dst: int, src: int) -> str:
        return f"{self.root}/module/{dst}/agree/{src}"

    def relay(self, dst: int, src: int) -> str:
        return f"{self.root}/module/{dst}/relay/{src}"

    def counts(self, src: int) -> str:
        return f"{self.root}/module/*/counts/{src}"

    def ping(self, src: int) -> str:
        return f"{self.root}/module/*/ping/{src}"

    def to_world(self, kind: str, src: int) -> str:
        return f"{self.root}/world/{kind}/{src}"

    def alive_module(self, i: int) -> str:
        return f"{self.root}/alive/module/{i}"

    def module_of_token(self, key: str) -> int | None:
        """The id in a module's liveliness key, or None for any other key."""
        prefix = f"{self.root}/alive/module/"
        rest = key[len(prefix):] if key.startswith(prefix) else ""
        return int(rest) if rest.isdigit() and len(rest) <= 6 else None

    def parse(self, key: str) -> tuple[str, str, int | None]:
        """(kind, destination 'world' | '<i>' | '*', sender id or None) of one of our keys."""
        prefix = self.root + "/"
        if not key.startswith(prefix):
            raise BadMessage("not a key of this swarm")
        parts = key[len(prefix):].split("/")
        if parts[0] == "world" and len(parts) == 3 and parts[1] in WORLD_KINDS:
            return parts[1], "world", _id(parts[2])
        if parts[0] == "module" and len(parts) in (3, 4):
            dst, kind = parts[1], parts[2]
            if dst != "*":
                _id(dst)
            if len(parts) == 4 and kind in SENT_BY_MODULE:
                return kind, dst, _id(parts[3])
            if len(parts) == 3 and kind in SENT_BY_WORLD:
                return kind, dst, None
        if key == self.config:
            return "config", "world", None
        raise BadMessage("unknown key")


def _id(text: str) -> int:
    if not text.isdigit() or len(text) > 6:
        raise BadMessage(f"module id {text!r} in the key is not a number")
    return int(text)


# --- the schema ----------------------------------------------------------------------------

INT, FLOAT, OPT_FLOAT, BOOL, STR, INTS, FLOATS, BYTES, BYTES_LIST, MAP = (
    "int", "float", "float or nil", "bool", "str", "list of int", "list of float", "bin",
    "list of bin", "map")

COMMON = {"v": INT, "run": STR}
# the outcome of the step before (t - 1), carried by obs(t) and by end: the move's
# displacement, whether the action missed its deadline, and the module's links for
# the agreement to come (see ``links`` in docs/protocol.md; empty when none follows)
OUTCOME = {"dx": INT, "missed": BOOL, "links": INTS}
# Every message about an episode carries its generation ``g``: the world starts a new one
# each time it sends everyone back to the start of an episode (a module came back
# after dying), so that nothing of the attempt before can mix with the one after.
SCHEMA: dict[str, dict[str, str]] = {
    # world -> module
    "obs": {"e": INT, "g": INT, "t": INT, "o": INT, **OUTCOME},
    "end": {"e": INT, "g": INT, "R": FLOAT, "mean": OPT_FLOAT, **OUTCOME},
    "hello": {"e": INT, "g": INT},  # be ready to run episode e, in generation g
    "abort": {"reason": STR},
    "bye": {},
    # module -> module
    "agree": {"src": INT, "e": INT, "g": INT, "stage": STR, "t": INT, "round": INT,
              "phase": INT, "R": FLOAT, "rows": BYTES, "vals": BYTES, "quiet": BYTES},
    "relay": {"src": INT, "e": INT, "g": INT, "round": INT, "complete": BOOL, "have": BYTES,
              "ids": INTS, "Rs": FLOATS, "ws": FLOATS, "rows": BYTES_LIST,
              "vals": BYTES_LIST},
    "counts": {"src": INT, "e": INT, "g": INT, "rows": BYTES, "vals": BYTES},
    "ping": {"src": INT, "g": INT},
    # module -> world
    "ready": {"src": INT, "e": INT, "g": INT, "cause": STR},
    "act": {"src": INT, "e": INT, "g": INT, "t": INT, "a": INT},
    "done": {"src": INT, "e": INT, "g": INT, "R": FLOAT, "rounds": INT},
    "theta": {"src": INT, "g": INT, "theta": BYTES, "bad": MAP},
    # the config queryable's reply
    "config": {"config": MAP, "deadline": FLOAT, "timeout": FLOAT, "checkpoint_every": INT},
}
SENT_BY_WORLD = {"obs", "end", "hello", "abort", "bye"}
SENT_BY_MODULE = {"agree", "relay", "counts", "ping"}
WORLD_KINDS = {"ready", "act", "done", "theta"}
STAGES = ("step", "end")


def _finite(v) -> bool:
    return type(v) is float and v - v == 0.0  # not inf, not nan


CHECK = {
    INT: lambda v: type(v) is int,
    FLOAT: _finite,
    OPT_FLOAT: lambda v: v is None or _finite(v),
    BOOL: lambda v: type(v) is bool,
    STR: lambda v: type(v) is str,
    INTS: lambda v: type(v) is list and all(type(x) is int for x in v),
    FLOATS: lambda v: type(v) is list and all(_finite(x) for x in v),
    BYTES: lambda v: type(v) is bytes,
    BYTES_LIST: lambda v: type(v) is list and all(type(x) is bytes for x in v),
    MAP: lambda v: type(v) is dict,
}
# per kind: the fields in their order on the wire, with their checks, common ones first
FIELDS = {kind: tuple((name, t, CHECK[t]) for name, t in {**COMMON, **schema}.items())
          for kind, schema in SCHEMA.items()}
NAMES = {kind: tuple(f[0] for f in fields) for kind, fields in FIELDS.items()}
# the fast check: every field's Python type at once; then what a type cannot say
TYPE_OF = {INT: int, FLOAT: float, BOOL: bool, STR: str, INTS: list, FLOATS: list,
           BYTES: bytes, BYTES_LIST: list, MAP: dict}
TYPES = {kind: tuple(TYPE_OF.get(f[1]) for f in fields) for kind, fields in FIELDS.items()}
DEEP = {kind: tuple((i, f[2]) for i, f in enumerate(fields)
                    if f[1] in (FLOAT, OPT_FLOAT, INTS, FLOATS, BYTES_LIST))
        for kind, fields in FIELDS.items()}


def encode(kind: str, run: str, **fields) -> bytes:
    """A payload of ``kind``: a msgpack array of its fields in the schema's order, the
    protocol version and the run id first (an array packs and checks faster than a map,
    and each timestep sends two per module)."""
    return msgpack.packb([PROTOCOL, run, *(fields[n] for n in NAMES[kind][2:])],
                         use_bin_type=True)


def decode(kind: str, payload: bytes, run: str | None = None, n_modules: int | None = None,
           src: int | None = None) -> dict:
    """Check a payload of ``kind`` and return its fields by name; raise BadMessage with
    the reason.

    ``run`` and ``n_modules`` are checked when given; ``src`` is the sender id of
    the key, which must equal the payload's.
    """
    try:
        values = msgpack.unpackb(payload)
    except Exception as e:  # msgpack raises several kinds
        raise BadMessage(f"not msgpack ({type(e).__name__})") from None
    if type(values) is not list:
        raise BadMessage("not a msgpack array")
    if not values or values[0] != PROTOCOL:
        raise BadMessage(f"protocol version {values[0] if values else None!r}, expected "
                         f"{PROTOCOL}")
    names = NAMES[kind]
    if len(values) != len(names):
        if len(values) < len(names):
            raise BadMessage(f"missing field {names[len(values)]!r}")
        raise BadMessage(f"unknown field(s): {len(values) - len(names)} more than {kind} has")
    types = TYPES[kind]
    if tuple(map(type, values)) != types or not all(ok(values[i]) for i, ok in DEEP[kind]):
        for (name, t, ok), v in zip(FIELDS[kind], values):
            if not ok(v):
                raise BadMessage(f"field {name!r} must be {t}, got {type(v).__name__}")
    msg = dict(zip(names, values))
    if run is not None and msg["run"] != run:
        raise BadMessage("from another run (run id differs)")
    if src is not None and msg.get("src") != src:
        raise BadMessage(f"sender id {msg['src']!r} does not match the key's {src}")
    _check_values(kind, msg, n_modules)
    return msg


def _check_counts(rows: bytes, vals: bytes) -> None:
    """rows: ascending observations (uint8); vals: ROW_WIDTH finite float64 per row."""
    if not rows:
        if vals:
            raise BadMessage("vals without rows")
        return
    if rows != bytes(sorted(set(rows))):  # strictly ascending, checked in C
        raise BadMessage("rows must be ascending observations (uint8)")
    if len(vals) != 8 * ROW_WIDTH * len(rows):
        raise BadMessage(f"vals holds {len(vals)} bytes, expected "
                         f"{8 * ROW_WIDTH * len(rows)} for {len(rows)} rows")
    if not np.isfinite(np.frombuffer(vals, "<f8")).all():
        raise BadMessage("vals holds a value that is not finite")


def _check_values(kind: str, m: dict, n: int | None) -> None:
    def module_id(v, what, allow_none=False):
        if allow_none and v == -1:
            return
        if v < 0 or (n is not None and v >= n):
            raise BadMessage(f"{what} {v} is not a module id")

    for f in ("e", "g", "t", "round", "rounds", "checkpoint_every"):
        if m.get(f, 0) < 0:
            raise BadMessage(f"field {f!r} is negative")
    if "src" in m:
        module_id(m["src"], "sender")
    if kind == "act" and not 0 <= m["a"] <= 8:
        raise BadMessage(f"action {m['a']} outside 0..8")
    if kind == "obs" and not 0 <= m["o"] <= 255:
        raise BadMessage(f"observation {m['o']} outside 0..255")
    if "links" in m:
        if len(m["links"]) > 8:
            raise BadMessage("links must list at most 8 modules")
        for j in m["links"]:
            module_id(j, "link", allow_none=True)
    if kind == "agree":
        if m["stage"] not in STAGES:
            raise BadMessage(f"stage {m['stage']!r} is not step or end")
        if not 0 <= m["phase"] <= 7:
            raise BadMessage(f"phase {m['phase']} outside 0..7")
        if m["round"] < 1:
            raise BadMessage("round must be at least 1")
    if kind in ("agree", "counts"):
        _check_counts(m["rows"], m["vals"])
    if kind == "relay":
        k = len(m["ids"])
        if not len(m["Rs"]) == len(m["ws"]) == len(m["rows"]) == len(m["vals"]) == k:
            raise BadMessage("ids, Rs, ws, rows and vals must be lists of one length")
        if any(a >= b for a, b in zip(m["ids"], m["ids"][1:])):
            raise BadMessage("ids must be ascending")
        for j in m["ids"]:
            module_id(j, "record of module")
        if m["round"] < 1:
            raise BadMessage("round must be at least 1")
        if any(not w > 0 for w in m["ws"]):
            raise BadMessage("a weight that is not positive")
        for rows, vals in zip(m["rows"], m["vals"]):
            _check_counts(rows, vals)
    if kind == "theta" and len(m["theta"]) != 8 * 256 * 9:
        raise BadMessage("theta must hold 256 x 9 float64")


def floats(data: bytes) -> np.ndarray:
    """A ``bin`` field of little-endian float64 as an array (read-only view)."""
    return np.frombuffer(data, "<f8")


def new_run_id() -> str:
    return secrets.token_hex(8)


# --- one process's inbox and outbox ---------------------------------------------------

@dataclass
class Item:
    """One thing that arrived: a sample on a key, a liveliness change, or a query."""
    key: str
    payload: bytes | None
    alive: bool | None = None  # liveliness: True when a token appears, False when it goes
    query: object | None = None


class Bus:
    """A process's connection: Zenoh callbacks put what arrives on one queue, unread.

    Everything else (decoding, checks, replies) happens in the caller's thread, in
    ``next``. Publications use reliable, blocking congestion control, so a busy
    receiver slows the sender down instead of losing a message.
    """

    def __init__(self, session, keys: Keys):
        import zenoh
        self._zenoh = zenoh
        self.session = session
        self.keys = keys
        self.q: queue.SimpleQueue = queue.SimpleQueue()
        self._decls: list = []
        self._pubs: dict[str, object] = {}

    def _handler(self):
        # called on Zenoh's own thread (not a Python thread of zenoh-python's between):
        # it only hands the sample over
        return self._zenoh.handlers.Callback(self.q.put, indirect=False)

    def subscribe(self, key: str) -> None:
        self._decls.append(self.session.declare_subscriber(key, self._handler()))

    def watch(self, key: str) -> None:
        """Liveliness of the tokens on ``key``, including those that exist already."""
        self._decls.append(self.session.liveliness().declare_subscriber(
            key, self._handler(), history=True))

    def serve(self, key: str) -> None:
        self._decls.append(self.session.declare_queryable(key, self._handler()))

    def token(self, key: str) -> None:
        self._decls.append(self.session.liveliness().declare_token(key))

    def put(self, key: str, payload: bytes) -> None:
        pub = self._pubs.get(key)
        if pub is None:
            pub = self._pubs[key] = self.session.declare_publisher(
                key, congestion_control=self._zenoh.CongestionControl.BLOCK)
        pub.put(payload)

    def query(self, key: str, timeout: float) -> list[bytes]:
        """Payloads of the replies to a get on ``key`` within ``timeout`` seconds."""
        out = []
        for reply in self.session.get(key, timeout=timeout):
            if reply.ok is not None:
                out.append(reply.ok.payload.to_bytes())
        return out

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
        if key.startswith(self.keys.root + "/alive/"):
            return Item(key, None, alive=x.kind == z.SampleKind.PUT)
        return Item(key, x.payload.to_bytes())

    def reply(self, query, key: str, payload: bytes) -> None:
        """Answer a query on ``key`` (the queryable's own key) and finish it."""
        with query:
            query.reply(key, payload)

    def close(self) -> None:
        for d in reversed(self._decls):
            try:
                d.undeclare()
            except Exception:
                pass
        self._decls.clear()
        for p in self._pubs.values():
            try:
                p.undeclare()
            except Exception:
                pass
        self._pubs.clear()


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


# --- the zenoh-cli decoder ---------------------------------------------------------------

def _kind_of_key(key: str) -> str | None:
    parts = key.split("/")
    if len(parts) < 3 or parts[0] != "swarm":
        return None
    if parts[2] == "config":
        return "config"
    if len(parts) >= 5 and parts[2] == "world":
        return parts[3]
    if len(parts) >= 5 and parts[2] == "module":
        return parts[4]
    return None


def zenoh_cli_decoder(key, payload: bytes) -> str:
    """zenoh-cli decoder ``swarm``: one message as one line of JSON.

    Binary fields of floats are shown as lists (``theta`` by its shape and range).
    A payload that is not one of ours is shown with the reason.
    """
    key = str(key)
    kind = _kind_of_key(key)
    out: dict = {"kind": kind}
    try:
        if kind not in SCHEMA:
            raise BadMessage("unknown key")
        msg = decode(kind, payload)
    except BadMessage as e:
        out["error"] = str(e)
        out["bytes"] = len(payload)
        return json.dumps(out)
    for k, v in msg.items():
        if k == "rows":
            out[k] = [list(x) for x in v] if isinstance(v, list) else list(v)
        elif k == "vals":
            out[k] = [floats(x).reshape(-1, ROW_WIDTH).tolist() for x in v] \
                if isinstance(v, list) else floats(v).reshape(-1, ROW_WIDTH).tolist()
        elif k in ("quiet", "have"):
            out[k] = np.unpackbits(np.frombuffer(v, np.uint8), bitorder="little").tolist()
        elif k == "theta":
            t = floats(v)
            out[k] = {"shape": [256, 9], "min": float(t.min()), "max": float(t.max())}
        else:
            out[k] = v
    return json.dumps(out, separators=(",", ":"))
