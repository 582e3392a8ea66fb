"""The msgpack schema: payloads encoded and checked as the table of kinds says, the
zenoh-cli decoder, and the reference tables of docs/protocol.md.

A payload is one msgpack array: the protocol version, the run id, then the kind's
fields in the table's order (an array packs and checks faster than a map, and each
timestep sends two per module)."""
from __future__ import annotations

import json
import secrets
import threading
from typing import NamedTuple

import msgpack
import numpy as np

from . import kinds as K
from ..rules.tallies import tally_values
from .kinds import PROTOCOL, ROW_WIDTH, BadMessage


def encode(kind: str, run: str, **fields) -> bytes:
    """A payload of ``kind`` with ``fields`` (every one the kind has, by name)."""
    pack = getattr(_thread, "pack", None)
    if pack is None:
        pack = _thread.pack = msgpack.Packer(use_bin_type=True).pack
    return pack([PROTOCOL, run, *map(fields.__getitem__, _plan(kind).fields)])


# a packer made once a thread, not once a message (a Packer is not to be shared by threads)
_thread = threading.local()


class Plan(NamedTuple):
    """How a kind's payload is made and checked, worked out once a kind (``_plan``)."""
    kind: K.Kind
    fields: tuple[str, ...]  # the kind's own fields, in order
    names: tuple[str, ...]  # v, run, then those
    types: tuple[type, ...]  # the Python type of each
    deep: tuple  # (index, field) of those whose type checks more (elements, finite)
    bounds: tuple  # (index, low, high or None or N) of the int fields with bounds
    rules: tuple  # the other fields' rules
    src: int | None  # the index of src, if the kind has it


_plans: dict[str, Plan] = {}
_version = [-1]


def _plan(name: str) -> Plan:
    """A kind's plan, by its name: one dict lookup a message (the table is read again
    when a kind is registered)."""
    if _version[0] != K.version[0]:
        _plans.clear()
        _version[0] = K.version[0]
    plan = _plans.get(name)
    if plan is None:
        k = K.kind(name)
        fields = tuple(f.name for f in k.fields)
        bounds = tuple((i + 2, *f.type.rule.bounds) for i, f in enumerate(k.fields)
                       if hasattr(f.type.rule, "bounds"))
        plan = _plans[name] = Plan(
            k, fields, ("v", "run", *fields), (int, str, *(f.type.py for f in k.fields)),
            tuple((i + 2, f) for i, f in enumerate(k.fields) if f.type.ok is not None),
            bounds, tuple(f for f in k.fields if f.type.rule is not None
                          and not hasattr(f.type.rule, "bounds")),
            fields.index("src") + 2 if "src" in fields else None)
    return plan


def decode(kind: str, payload: bytes, run: str | None = None, n_modules: int | None = None,
           src: int | None = None):
    """Check a payload of ``kind`` and return its typed view (``Kind.view``: ``m.e``,
    ``m.rows``, ...); BadMessage names what is wrong. ``run`` and ``n_modules`` are checked
    when given; ``src``, the sender id of the key, must equal the payload's."""
    plan = _plan(kind)
    try:
        values = unpackb(payload)
    except Exception as e:  # msgpack raises several kinds
        raise BadMessage(f"not msgpack ({type(e).__name__})") from None
    if type(values) is not list:
        raise BadMessage("not a msgpack array")
    if not values or values[0] != PROTOCOL:
        raise BadMessage(f"protocol version {values[0] if values else None!r}, expected "
                         f"{PROTOCOL}")
    k, names, types, deep = plan.kind, plan.names, plan.types, plan.deep
    if len(values) != len(names):
        if len(values) < len(names):
            raise BadMessage(f"missing field {names[len(values)]!r}")
        raise BadMessage(f"unknown field(s): {len(values) - len(names)} more than {kind} has")
    # the fast check first: every field's Python type at once
    if tuple(map(type, values)) != types or (deep and not all(f.type.ok(values[i])
                                                              for i, f in deep)):
        for name, t, v, f in zip(names, types, values, (None, None, *k.fields)):
            if t is not object and type(v) is not t:
                raise BadMessage(f"field {name!r} must be {t.__name__}, got {type(v).__name__}")
            if f is not None and f.type.ok is not None and not f.type.ok(v):
                raise BadMessage(f"field {name!r} must be {f.type.name}, got {type(v).__name__}")
    if run is not None and values[1] != run:
        raise BadMessage("from another run (run id differs)")
    if src is not None and (plan.src is None or values[plan.src] != src):
        raise BadMessage(f"sender id {None if plan.src is None else values[plan.src]!r} "
                         f"does not match the key's {src}")
    for i, low, high in plan.bounds:
        v = values[i]
        if high is K.N:
            high = None if n_modules is None else n_modules - 1
        if v < low or (high is not None and v > high):
            f = k.fields[i - 2]
            raise BadMessage(f.type.rule(f.name, v, n_modules))
    msg = k.view._make(values)
    for f in plan.rules:
        why = f.type.rule(f.name, getattr(msg, f.name), n_modules)
        if why:
            raise BadMessage(why)
    for check in k.checks:
        why = check(msg)
        if why:
            raise BadMessage(why)
    return msg


unpackb = msgpack.unpackb


def floats(data: bytes) -> np.ndarray:
    """A ``bin`` field of little-endian float64 as an array (read-only view)."""
    return np.frombuffer(data, "<f8")


def frame_fields(positions, moved, actions) -> dict:
    """A frame's ``positions``, ``moved`` and ``actions`` fields, from (N, 2) cells, (N,)
    bools and (N,) actions (-1: none taken)."""
    acts = np.asarray(actions)
    return {"positions": np.asarray(positions, dtype="<i2").tobytes(),
            "moved": np.packbits(np.asarray(moved, dtype=bool), bitorder="little").tobytes(),
            "actions": np.where(acts < 0, 255, acts).astype(np.uint8).tobytes()}


def frame_arrays(msg) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(positions (N, 2), moved (N,), actions (N,), -1 where none was taken) of a frame."""
    pos = np.frombuffer(msg.positions, "<i2").reshape(-1, 2).astype(np.int64)
    n = len(pos)
    moved = np.unpackbits(np.frombuffer(msg.moved, np.uint8), bitorder="little")[:n]
    acts = np.frombuffer(msg.actions, np.uint8).astype(np.int64)
    return pos, moved.astype(bool), np.where(acts == 255, -1, acts)


def new_run_id() -> str:
    return secrets.token_hex(8)


# --- the zenoh-cli decoder -------------------------------------------------------------

def _show(f: K.Field, v, msg):
    """A field as JSON shows it; tallies are read at their width, with the cells of
    their message."""
    t = f.type
    if t is K.ROWS:
        return list(v)
    if t is K.VALS:
        return floats(v).reshape(-1, ROW_WIDTH).tolist()
    if t in (K.CELLS_T, K.CELLS_LIST):  # as [o, a] pairs
        pairs = lambda x: [divmod(int(c), 9) for c in np.frombuffer(x, "<u2")]  # noqa: E731
        return [pairs(x) for x in v] if isinstance(v, list) else pairs(v)
    if t is K.TALLIES:
        return tally_values(msg.cells, v).tolist()
    if t is K.TALLIES_LIST:
        return [tally_values(c, x).tolist() for c, x in zip(msg.cells, v)]
    if t is K.BITS:
        return np.unpackbits(np.frombuffer(v, np.uint8), bitorder="little").tolist()
    if t in (K.THETA, K.FINITE_THETA):
        th = floats(v)
        return {"shape": [256, 9], "min": float(th.min()), "max": float(th.max())}
    return _plain(v)


def _plain(v):
    """JSON's own types: other bytes (signatures, keys) as hex."""
    if isinstance(v, bytes):
        return v.hex()
    if isinstance(v, list):
        return [_plain(x) for x in v]
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items()}
    return v


def zenoh_cli_decoder(key, payload: bytes) -> str:
    """zenoh-cli decoder ``swarm``: one message as one line of JSON.

    Binary fields of floats are shown as lists (``theta`` by its shape and range), other
    bytes as hex. A payload that is not one of ours is shown with the reason."""
    key = str(key)
    parts = key.split("/")
    name = None
    if len(parts) >= 3 and parts[0] == "swarm":
        from .keys import Keys
        try:
            name = Keys(parts[1]).parse(key)[0]
        except (BadMessage, ValueError):
            name = None
    out: dict = {"kind": name}
    try:
        if name is None:
            raise BadMessage("unknown key")
        msg = decode(name, payload)
    except BadMessage as e:
        out.update(error=str(e), bytes=len(payload))
        return json.dumps(out)
    fields = {f.name: f for f in K.kind(name).fields}
    for k, v in msg._asdict().items():
        out[k] = _show(fields[k], v, msg) if k in fields else _plain(v)
    return json.dumps(out, separators=(",", ":"))


# --- the reference tables of docs/protocol.md -------------------------------------------

def markdown() -> str:
    """The keys and the payloads of every kind, as docs/protocol.md shows them."""
    lines = ["| kind | key (under `swarm/<name>/`) | from | to | over QUIC | what |",
             "|---|---|---|---|---|---|"]
    for k in K.TABLE.values():
        link = "datagram" if k.datagram else "stream"
        lines.append(f"| `{k.name}` | `{k.key}` | {k.sender} | {k.receiver} | {link} | "
                     f"{k.about} |")
    lines += ["", "| kind | # | field | type | meaning |", "|---|---|---|---|---|"]
    for k in K.TABLE.values():
        for i, f in enumerate(k.fields, start=2):
            t = f.type.name + (f" ({f.type.about})" if f.type.about else "")
            lines.append(f"| `{k.name}` | {i} | `{f.name}` | {t} | {f.about} |")
    return "\n".join(lines) + "\n"
