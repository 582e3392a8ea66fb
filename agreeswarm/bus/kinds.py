"""The one table of the swarm's message kinds: each kind's key, its fields and their types.

Everything that knows a kind reads it from this table: the keys and their parser
(``keys.py``), the payload checks (``schema.py``), the zenoh-cli decoder, the router's
access list (``security.py``) and the tables of ``docs/protocol.md``
(``python -m agreeswarm.bus`` prints them). A new kind is one row here, and a handler
in each process that takes it.

A key pattern lies under ``swarm/<name>/``. ``<dst>`` is the receiving module's id,
``<src>`` the sending module's, and ``*`` every module. The pattern says who sends
and who receives: a kind with ``<src>`` is sent by module ``<src>``, any other by the
world; ``world/...`` goes to the world, ``module/<dst>/...`` to module ``<dst>``,
``module/*/...`` to every module, and ``watch/...`` to whoever watches (``swarm watch``,
zenoh-cli): it is sent only while someone subscribes to it (``Bus.watched``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, NamedTuple

# the layouts of counts on the wire, and their one codec (re-exported for the table)
from ..rules.tallies import CELLS, ROW_WIDTH, records_layout, tallies_layout

PROTOCOL = 6  # the wire's version: every payload's first element


class BadMessage(ValueError):
    """A payload or key that is not one of ours: the reason names what is wrong."""


# --- field types: the Python type msgpack gives, and what a value must be -------------

@dataclass(frozen=True)
class Type:
    name: str  # as the docs show it
    py: type  # what msgpack decodes it to
    ok: Callable | None = None  # more than the Python type: finite, elements' types
    rule: Callable | None = None  # (field, value, N or None) -> reason, or None when fine
    about: str = ""


def _finite(v) -> bool:
    return type(v) is float and v - v == 0.0  # not inf, not nan


# An int's rule is its bounds (``rule.bounds``: low, and high or None; high ``N`` is N - 1):
# the decoder checks every int field of a payload against them in one loop, and calls the
# rule only for the reason of a value outside.
N = "N"


def _bounded(low: int, high, rule):
    rule.bounds = (low, high)
    return rule


def _at_least(low: int, why: str):
    def rule(f, v, n):
        return None if v >= low else why.format(f=f, v=v, low=low)
    return _bounded(low, None, rule)


def _within(low: int, high: int, what: str):
    def rule(f, v, n):
        return None if low <= v <= high else f"{what} {v} outside {low}..{high}"
    return _bounded(low, high, rule)


def _module_id(f, v, n):
    return None if 0 <= v and (n is None or v < n) else f"{f} {v} is not a module id"


_bounded(0, N, _module_id)


def _links(f, v, n):
    if len(v) > 8:
        return "links must list at most 8 modules"
    bad = [j for j in v if j != -1 and (j < 0 or (n is not None and j >= n))]
    return f"link {bad[0]} is not a module id" if bad else None


def _ids(f, v, n):
    if not v or (v[0] >= 0 and (n is None or v[-1] < n) and v == sorted(set(v))):
        return None  # (the usual case, in C: strictly ascending, the ends in range)
    if any(a >= b for a, b in zip(v, v[1:])):
        return f"{f} must be in ascending order"
    bad = [j for j in v if j < 0 or (n is not None and j >= n)]
    return f"{f} holds {bad[0]}, which is not a module id" if bad else None


def _positive(f, v, n):
    return None if min(v, default=1.0) > 0 else "a weight that is not positive"


def _length(size: int, what: str):
    def rule(f, v, n):
        return None if len(v) == size else what
    return rule


def _even(size: int, what: str):
    def rule(f, v, n):
        return None if len(v) % size == 0 and (n is None or len(v) == size * n) else what
    return rule


def _stage(f, v, n):
    return None if v in STAGES else f"stage {v!r} is not step or end"


# a relay's lists hold a field of each record: each list is checked in C, not by element

def _ints(v) -> bool:
    return {*map(type, v)} <= {int}


def _floats(v) -> bool:
    # a sum of finite floats is finite unless it overflows: then each is looked at
    return {*map(type, v)} <= {float} and (math.isfinite(sum(v)) or all(map(_finite, v)))


def _bins(v) -> bool:
    return {*map(type, v)} <= {bytes}


STAGES = ("step", "end")
INT = Type("int", int)
COUNT = Type("int >= 0", int, rule=_at_least(0, "field {f!r} is negative"))
ROUND = Type("int >= 1", int, rule=_at_least(1, "{f} must be at least 1"))
ID = Type("module id", int, rule=_module_id, about="0 .. N-1")
ACTION = Type("action", int, rule=_within(0, 8, "action"), about="0..8")
OBSERVATION = Type("observation", int, rule=_within(0, 255, "observation"), about="0..255")
PHASE = Type("phase", int, rule=_within(0, 7, "phase"), about="0..7")
FLOAT = Type("float", float, ok=_finite, about="finite; an integer is refused")
OPT_FLOAT = Type("float or nil", object, ok=lambda v: v is None or _finite(v))
BOOL = Type("bool", bool)
STR = Type("str", str)
STAGE = Type("stage", str, rule=_stage, about="`step` or `end`")
MAP = Type("map", dict)
LINKS = Type("links", list, ok=_ints, rule=_links, about="at most 8 module ids, or -1")
IDS = Type("ids", list, ok=_ints, rule=_ids, about="ascending module ids")
FLOATS = Type("list of float", list, ok=_floats)
WEIGHTS = Type("weights", list, ok=_floats, rule=_positive, about="each finite and > 0")
BITS = Type("bits", bytes, about="a bit field, least significant bit first")
ROWS = Type("rows", bytes, about="ascending observations, uint8")
VALS = Type("vals", bytes, about=f"{ROW_WIDTH} little-endian float64 per row of `rows`")
CELLS_T = Type("cells", bytes, about=f"the (o, a) counted, as o * 9 + a: ascending uint16, "
                                    f"each below {CELLS}")
TALLIES = Type("tallies", bytes, about="C(o, a) of each cell, each > 0: uint8, uint16 or "
                                       "uint32, as wide as the largest needs (N_o is the sum "
                                       "of a row)")
CELLS_LIST = Type("list of cells", list, ok=_bins)
TALLIES_LIST = Type("list of tallies", list, ok=_bins)
SIGS = Type("signatures", list, ok=_bins,
            rule=lambda f, v, n: None if {*map(len, v)} <= {0, 64} else
            "a signature that is not 64 bytes", about="Ed25519, 64 bytes each; empty when unsigned")
PUBLIC_KEYS = Type("public keys", list, ok=_bins,
                   rule=lambda f, v, n: None if all(len(x) == 32 for x in v) else
                   "a public key that is not 32 bytes",
                   about="Ed25519, 32 bytes each: module j's is the j-th; none when unsigned")
BOOKS = Type("books", dict, ok=lambda v: all(type(k) is str for k in v),
             about="`bad`, `resent`, `duplicates`: reason or kind -> count; `late`: count; "
                   "`slowest_ms`: the longest a message took to be recovered")
POSITIONS = Type("positions", bytes, rule=_even(4, "positions must hold 2 int16 per module"),
                 about="x, y per module by id, little-endian int16")
ACTIONS = Type("actions", bytes, about="one uint8 per module by id; 255 when none was taken")
COUNTS = Type("counts", list, ok=_ints, rule=lambda f, v, n: None if all(c >= 0 for c in v)
              else f"{f} holds a negative count", about="ints >= 0")
THETA = Type("theta", bytes, rule=_length(8 * 256 * 9, "theta must hold 256 x 9 float64"),
             about="256 x 9 little-endian float64, row-major")


def _finite_theta(f, v, n):
    why = _length(8 * 256 * 9, "theta must hold 256 x 9 float64")(f, v, n)
    if why is None:
        import numpy as np
        if not np.isfinite(np.frombuffer(v, "<f8")).all():
            why = "theta holds a value that is not finite"
    return why


# a theta that a receiver computes with (average-theta's consensus step)
FINITE_THETA = Type("finite theta", bytes, rule=_finite_theta,
                    about="256 x 9 little-endian float64, row-major, each finite")
DEGREE = Type("neighbours", int, rule=_within(0, 8, "neighbours"), about="0..8")


# --- checks across fields ------------------------------------------------------------

def counts_layout(rows: bytes, vals: bytes) -> str | None:
    """rows: ascending observations; vals: ROW_WIDTH finite float64 per row."""
    if not rows:
        return "vals without rows" if vals else None
    if rows != bytes(sorted(set(rows))):  # strictly ascending, checked in C
        return "rows must be ascending observations (uint8)"
    if len(vals) != 8 * ROW_WIDTH * len(rows):
        return (f"vals holds {len(vals)} bytes, expected {8 * ROW_WIDTH * len(rows)} for "
                f"{len(rows)} rows")
    import numpy as np
    if not np.isfinite(np.frombuffer(vals, "<f8")).all():
        return "vals holds a value that is not finite"
    return None


def _rows(m) -> str | None:
    return counts_layout(m.rows, m.vals)


def _tallies(m) -> str | None:
    return tallies_layout(m.cells, m.tallies)


def _records(m) -> str | None:
    k = len(m.ids)
    if not len(m.Rs) == len(m.ws) == len(m.cells) == len(m.tallies) == len(m.sigs) == k:
        return "ids, Rs, ws, cells, tallies and sigs must be lists of one length"
    return records_layout(m.cells, m.tallies)


# --- the table -------------------------------------------------------------------------

@dataclass(frozen=True)
class Field:
    name: str
    type: Type
    about: str = ""


@dataclass(frozen=True)
class Kind:
    name: str
    key: str  # the pattern under swarm/<name>/
    fields: tuple[Field, ...]
    about: str
    checks: tuple[Callable, ...] = ()  # across fields: (message view) -> reason or None
    query: bool = False  # the reply of a queryable, not a publication
    # sent once, never again: it waits for room in a full queue (blocking congestion
    # control). Every other kind is sent again until it is answered (resend.py), so a
    # full queue drops it: no sender stalls behind a receiver that is gone or starved.
    once: bool = False
    # small and sent again until answered, in every step or at every end: over QUIC it
    # goes best effort, in a datagram (bus/transport.py)
    datagram: bool = False
    segments: tuple[str, ...] = field(init=False, repr=False, compare=False)
    # the typed view of a decoded payload (``schema.decode``): a NamedTuple of the protocol
    # version ``v``, the run id ``run``, then the fields in order, each with its Python type
    view: type = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        object.__setattr__(self, "segments", tuple(self.key.split("/")))
        names = [f.name for f in self.fields]
        if len(set(names)) != len(names) or {"v", "run"} & set(names):
            raise ValueError(f"kind {self.name!r}: field names must be unique, and not v or run")
        if self.sent_by_module != ("src" in names):
            raise ValueError(f"kind {self.name!r}: a kind with <src> in its key carries src, "
                             f"and only it")
        object.__setattr__(self, "view", view_of(self.name, self.fields))

    @property
    def sent_by_module(self) -> bool:
        return "<src>" in self.segments

    @property
    def sender(self) -> str:
        return "module <src>" if self.sent_by_module else "world"

    @property
    def receiver(self) -> str:
        if self.query:
            return "the querier"
        if self.to_world or self.to_watchers:
            return "world" if self.to_world else "watchers"
        return "every module" if self.segments[1] == "*" else "module <dst>"

    @property
    def to_modules(self) -> bool:
        return self.segments[0] == "module"

    @property
    def to_world(self) -> bool:
        return self.segments[0] == "world"

    @property
    def to_watchers(self) -> bool:
        """Sent only while someone subscribes: a swarm nobody watches sends none."""
        return self.segments[0] == "watch"


def view_of(name: str, fields: tuple[Field, ...]) -> type:
    """The typed view of a kind's payload: ``Obs(v, run, e, g, t, o, ...)``."""
    title = "".join(part.title() for part in name.split("-"))
    return NamedTuple(title, [("v", int), ("run", str),
                              *((f.name, f.type.py) for f in fields)])


# every message about an episode carries its generation g: the world starts a new one
# each time it sends everyone back to the start of an episode, so that nothing of the
# attempt before can mix with the one after
E = Field("e", COUNT, "episode")
G = Field("g", COUNT, "generation")
SRC = Field("src", ID, "the sender; equals `<src>` in the key")
# the outcome of the step before, carried by obs(t) and by end
OUTCOME = (Field("dx", INT, "the module's displacement along x in the step before"),
           Field("missed", BOOL, "its action of the step before missed the deadline and was "
                                 "not taken: take it out of the counts"),
           Field("links", LINKS, "who it exchanges with in the agreement (or average-theta's "
                                 "consensus step) that follows: neighbours in ascending id, or "
                                 "a pairwise partner per phase (-1 for none); [] when none "
                                 "follows"))

TABLE: dict[str, Kind] = {}
version = [0]  # bumped by register: derived lookups (Keys.parse) start again


def register(kind: Kind) -> Kind:
    """Add a kind to the table (a plugin or a test may)."""
    if kind.name in TABLE and TABLE[kind.name] != kind:
        raise ValueError(f"kind {kind.name!r} is already in the table")
    TABLE[kind.name] = kind
    version[0] += 1
    return kind


for _k in (
    # world -> module
    Kind("obs", "module/<dst>/obs", (E, G, Field("t", COUNT, "the step, 0 .. T-1"),
                                     Field("o", OBSERVATION, "the observation at its start"),
                                     *OUTCOME),
         "the observation of step t, and what the module's move of step t - 1 did",
         datagram=True),
    Kind("end", "module/<dst>/end", (E, G, Field("R", FLOAT, "the local reward x_T - x_0"),
                                     Field("mean", OPT_FLOAT, "the true mean R, for the "
                                           "conditions given it (common-reward, centralized)"),
                                     *OUTCOME),
         "the episode is over: the local reward, the last step's outcome", datagram=True),
    Kind("hello", "module/*/hello", (E, G), "be ready to run episode e in generation g"),
    Kind("abort", "module/*/abort", (Field("reason", STR),), "the world stops the run",
         once=True),
    Kind("bye", "module/*/bye", (), "the run is over", once=True),
    # module -> module
    Kind("agree", "module/<dst>/agree/<src>",
         (SRC, E, G, Field("stage", STAGE, "after a step, or at the end"),
          Field("t", COUNT, "stage step: the step after which it runs; stage end: T"),
          Field("round", ROUND), Field("phase", PHASE, "pairwise: the edge class"),
          Field("R", FLOAT, "the sender's R entering the phase"),
          Field("rows", ROWS, "the observations it has counts of"),
          Field("vals", VALS, "their counts: N_o(o), then C(o, 0..8)"),
          Field("quiet", BITS, "what it knows of the last W rounds' quiet")),
         "one phase of a round of averaging (neighbour-average, pairwise)", (_rows,)),
    Kind("relay", "module/<dst>/relay/<src>",
         (SRC, E, G, Field("round", ROUND), Field("complete", BOOL, "it holds all N records"),
          Field("have", BITS, "the ids of the records it holds"),
          Field("ids", IDS, "the records sent: those the receiver lacks"),
          Field("Rs", FLOATS), Field("ws", WEIGHTS), Field("cells", CELLS_LIST),
          Field("tallies", TALLIES_LIST), Field("sigs", SIGS, "each record's, by its origin")),
         "one round of a flood (flood, flood-mean): records of other modules", (_records,)),
    Kind("counts", "module/<dst>/counts/<src>",
         (SRC, E, G, Field("cells", CELLS_T, "the (o, a) it counted"),
          Field("tallies", TALLIES, "how often")),
         "the sender's own counts, for the central learner", (_tallies,)),
    Kind("consensus", "module/<dst>/consensus/<src>",
         (SRC, E, G, Field("degree", DEGREE, "n_j: its lattice neighbours in the episode's "
                                              "final configuration (the receiver's weights)"),
          Field("theta", FINITE_THETA, "its theta after its GAPS update of episode e")),
         "average-theta's consensus step: the sender's theta, for its neighbours to average"),
    Kind("ping", "module/*/ping/<src>", (SRC, G), "I hear the swarm, in generation g"),
    # module -> world
    Kind("ready", "world/ready/<src>",
         (SRC, E, G, Field("heard", IDS, "the other modules whose pings reached me"),
          Field("cause", STR, "how the process before it died, or empty")),
         "back at the start of e; ready to run it once ``heard`` is every other module"),
    Kind("act", "world/act/<src>", (SRC, E, G, Field("t", COUNT), Field("a", ACTION)),
         "the action of step t", datagram=True),
    Kind("report", "world/report/<src>",
         (SRC, E, G, Field("forger", ID, "the module that sent it"),
          Field("origin", ID, "the module the record claims to be from")),
         "a record whose signature is not its origin's: dropped, and told the world",
         once=True),
    Kind("ended", "world/ended/<src>", (SRC, E, G),
         "end(e) came: the world may stop sending it again", datagram=True),
    Kind("done", "world/done/<src>",
         (SRC, E, G, Field("R", FLOAT, "the R its update used"),
          Field("rounds", COUNT, "the agreement rounds of the episode")),
         "updated: episode e is over for the sender", datagram=True),
    Kind("theta", "world/theta/<src>",
         (SRC, G, Field("theta", THETA, "its final policy"),
          Field("books", BOOKS, "what it dropped and sent again")),
         "the sender's final policy"),
    # for watchers (swarm watch): sent only while one subscribes
    Kind("frame", "watch/frame",
         (E, G, Field("t", COUNT, "the time: the configuration after step t - 1, 1 .. T"),
          Field("positions", POSITIONS, "every module's cell after the step"),
          Field("moved", BITS, "the modules whose move of step t - 1 was made"),
          Field("actions", ACTIONS, "every module's action of step t - 1")),
         "the lattice after a step, as trace.jsonl has it"),
    Kind("episode", "watch/episode",
         (E, G, Field("com", FLOAT, "the CoM displacement: curve.csv's com_displacement"),
          Field("used", FLOAT, "the mean R used in the updates: reward_used"),
          Field("alpha", FLOAT), Field("beta", FLOAT),
          Field("rounds", COUNT, "agreement_rounds"),
          Field("step_ms", FLOAT, "the episode's mean timestep, in milliseconds"),
          Field("episodes", COUNT, "E, the run's episodes"),
          Field("wall", FLOAT, "seconds of the run so far"),
          Field("restarts", COUNTS, "each module's restarts so far, by id")),
         "an episode recorded in curve.csv"),
    Kind("status", "watch/module/<src>",
         (SRC, E, G, Field("bad", COUNT, "bad messages it dropped so far"),
          Field("late", COUNT, "late messages it dropped so far"),
          Field("resent", COUNT, "messages it sent again so far"),
          Field("rounds", COUNT, "the agreement rounds of episode e")),
         "the sender's own books, after its update of episode e"),
    # the reply of the world's queryable
    Kind("config", "config",
         (Field("config", MAP, "every run setting, resolved"),
          Field("deadline", FLOAT, "seconds for an action"),
          Field("timeout", FLOAT, "seconds for any other message"),
          Field("checkpoint_every", COUNT, "the world's checkpoint interval"),
          Field("keys", PUBLIC_KEYS, "every module's public key, for signed records")),
         "the run's settings, from the world", query=True),
):
    register(_k)

# liveliness tokens: not messages, but keys of the swarm too
TOKENS = {"alive/world": "the world is there", "alive/module/<i>": "module i is there"}


def kind(name: str) -> Kind:
    try:
        return TABLE[name]
    except KeyError:
        raise BadMessage(f"no kind {name!r}") from None


def sent_by_world() -> list[Kind]:
    return [k for k in TABLE.values() if not k.sent_by_module and not k.query]


def sent_by_modules() -> list[Kind]:
    return [k for k in TABLE.values() if k.sent_by_module]
