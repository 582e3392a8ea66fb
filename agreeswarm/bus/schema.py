"""The msgpack schema: payloads encoded and checked as the table of kinds says, the
zenoh-cli decoder, and the reference tables of docs/protocol.md.

A payload is one msgpack array: the protocol version, the run id, then the kind's
fields in the table's order (an array packs and checks faster than a map, and each
timestep sends two per module)."""
from __future__ import annotations

import json
import secrets

import msgpack
import numpy as np

from . import kinds as K
from ..rules.tallies import tally_values
from .kinds import PROTOCOL, ROW_WIDTH, BadMessage


def encode(kind: str, run: str, **fields) -> bytes:
    """A payload of ``kind`` with ``fields`` (every one the kind has, by name)."""
    return msgpack.packb([PROTOCOL, run, *(fields[f.name] for f in K.kind(kind).fields)],
                         use_bin_type=True)


def _plan(k: K.Kind):
    """(names, Python types, deep checks, value rules) of a kind, worked out once."""
    plan = getattr(k, "_plan", None)
    if plan is None:
        names = ("v", "run", *(f.name for f in k.fields))
        types = (int, str, *(f.type.py for f in k.fields))
        deep = tuple((i + 2, f) for i, f in enumerate(k.fields) if f.type.ok is not None)
        rules = tuple(f for f in k.fields if f.type.rule is not None)
        plan = (names, types, deep, rules)
        object.__setattr__(k, "_plan", plan)
    return plan


def decode(kind: str, payload: bytes, run: str | None = None, n_modules: int | None = None,
           src: int | None = None):
    """Check a payload of ``kind`` and return its typed view (``Kind.view``: ``m.e``,
    ``m.rows``, ...); BadMessage names what is wrong. ``run`` and ``n_modules`` are checked
    when given; ``src``, the sender id of the key, must equal the payload's."""
    k = K.kind(kind)
    try:
        values = msgpack.unpackb(payload)
    except Exception as e:  # msgpack raises several kinds
        raise BadMessage(f"not msgpack ({type(e).__name__})") from None
    if type(values) is not list:
        raise BadMessage("not a msgpack array")
    if not values or values[0] != PROTOCOL:
        raise BadMessage(f"protocol version {values[0] if values else None!r}, expected "
                         f"{PROTOCOL}")
    names, types, deep, rules = _plan(k)
    if len(values) != len(names):
        if len(values) < len(names):
            raise BadMessage(f"missing field {names[len(values)]!r}")
        raise BadMessage(f"unknown field(s): {len(values) - len(names)} more than {kind} has")
    # the fast check first: every field's Python type at once
    if tuple(map(type, values)) != types or not all(f.type.ok(values[i]) for i, f in deep):
        for name, t, v, f in zip(names, types, values, (None, None, *k.fields)):
            if t is not object and type(v) is not t:
                raise BadMessage(f"field {name!r} must be {t.__name__}, got {type(v).__name__}")
            if f is not None and f.type.ok is not None and not f.type.ok(v):
                raise BadMessage(f"field {name!r} must be {f.type.name}, got {type(v).__name__}")
    msg = k.view._make(values)
    if run is not None and msg.run != run:
        raise BadMessage("from another run (run id differs)")
    if src is not None and getattr(msg, "src", None) != src:
        raise BadMessage(f"sender id {getattr(msg, 'src', None)!r} does not match the key's "
                         f"{src}")
    for f in rules:
        why = f.type.rule(f.name, getattr(msg, f.name), n_modules)
        if why:
            raise BadMessage(why)
    for check in k.checks:
        why = check(msg)
        if why:
            raise BadMessage(why)
    return msg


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
