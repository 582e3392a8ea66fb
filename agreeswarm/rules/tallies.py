"""A module's counts as they travel: rows of averaged counts, and tallies of its own.

The one codec of both layouts, pure (numpy, no I/O): the module's exchange encodes
with it, every decoder reads with it (``exchange.py``, the message checks of
``bus/kinds.py``, the zenoh-cli decoder of ``bus/schema.py``), and the traffic
prediction sizes tallies by its rule.

- rows: a row of counts per observation o seen, ``[N_o(o), C(o, 0..8)]`` in float64
  (``ROW_WIDTH`` of them);
- tallies: each (o, a) counted, as the cell o * 9 + a (ascending uint16), and its count
  C(o, a) > 0, every tally of a record as wide as its largest count needs: 1, 2 or 4
  bytes, little-endian. The width is not sent: it is the tallies' bytes over the cells'.
"""
from __future__ import annotations

import numpy as np

N_OBS, N_ACT = 256, 9  # lattice.N_OBS, lattice.N_ACT: the wire's sizes, checked there
ROW_WIDTH = 1 + N_ACT  # a row of counts on the wire: N_o(o), then C(o, a) for each action
CELLS = N_OBS * N_ACT  # the (o, a) pairs of a module's counts: cell o * 9 + a
TALLY_TYPES = {1: "u1", 2: "<u2", 4: "<u4"}  # a tally's width in bytes: its dtype


def tally_width(largest: int) -> int:
    """The bytes of each tally of a record whose largest count is ``largest``."""
    return 1 if largest <= 0xFF else 2 if largest <= 0xFFFF else 4


def encode_tallies(C: np.ndarray) -> tuple[bytes, bytes]:
    """(cells, tallies) of counts ``C``, (N_OBS, N_ACT) whole numbers in [0, 2**32)."""
    flat = np.asarray(C).ravel()
    cells = np.flatnonzero(flat)
    n = flat[cells]
    width = tally_width(int(n.max())) if len(n) else 1
    return cells.astype("<u2").tobytes(), n.astype(TALLY_TYPES[width]).tobytes()


def tally_values(cells: bytes, tallies: bytes) -> np.ndarray:
    """The counts of ``tallies``, one per cell, read at their width (a layout that
    ``tallies_layout`` passed)."""
    n = len(cells) // 2
    return np.frombuffer(tallies, TALLY_TYPES[len(tallies) // n]) if n else np.zeros(0, "u1")


def tally_table(cells: bytes, tallies: bytes) -> np.ndarray:
    """The (N_OBS, N_ACT) counts C(o, a) that ``cells`` and ``tallies`` carry."""
    C = np.zeros(CELLS)
    C[np.frombuffer(cells, "<u2")] = tally_values(cells, tallies)
    return C.reshape(N_OBS, N_ACT)


def tally_tables(cells: list[bytes], tallies: list[bytes]) -> tuple[np.ndarray, np.ndarray]:
    """(C (k, N_OBS, N_ACT), N_o (k, N_OBS)): the counts of k records' tallies (each
    ``tally_table``) and their rows' sums, made in one pass over all of them (a flood's
    result: N records). The sums are of whole numbers: exact in any order."""
    k = len(cells)
    C = np.zeros(k * CELLS)
    n = [len(c) // 2 for c in cells]
    where = np.frombuffer(b"".join(cells), "<u2").astype(np.intp)
    where += np.repeat(np.arange(0, k * CELLS, CELLS), n)
    if all(len(t) == m for t, m in zip(tallies, n)):  # every tally one byte (T < 256)
        got = np.frombuffer(b"".join(tallies), "u1")
    else:
        got = np.concatenate([tally_values(c, t) for c, t in zip(cells, tallies)] or [[]])
    C[where] = got
    N_o = np.bincount(where // N_ACT, weights=got, minlength=k * N_OBS)
    return C.reshape(k, N_OBS, N_ACT), N_o.reshape(k, N_OBS)


def tallies_layout(cells: bytes, tallies: bytes) -> str | None:
    """Why ``cells`` and ``tallies`` are not a record's tallies, or None: cells ascending
    uint16 below CELLS; one tally > 0 for each, all of 1, 2 or 4 bytes."""
    n = len(cells) // 2
    if len(cells) % 2 or (n and len(tallies) // n not in TALLY_TYPES) or \
            len(tallies) % max(n, 1) or (not n and tallies):
        return (f"cells and tallies hold {len(cells)} and {len(tallies)} bytes: 2 a cell, "
                f"and 1, 2 or 4 a tally")
    if not cells:
        return None
    c = np.frombuffer(cells, "<u2")
    if c[-1] >= CELLS or (len(c) > 1 and not (c[1:] > c[:-1]).all()):
        return f"cells must be ascending, each below {CELLS}"
    if not tally_values(cells, tallies).all():
        return "a tally of 0"
    return None


def records_layout(cells: list[bytes], tallies: list[bytes]) -> str | None:
    """``tallies_layout`` of each record of a relay: the first reason, or None. The usual
    relay, every tally one byte (every count below 256: T < 256), is checked in one pass
    over all its records' cells; any other, and the reason, as ``tallies_layout`` says."""
    starts, at = [], 0
    for c, t in zip(cells, tallies):
        n = len(c) // 2
        if len(c) % 2 or len(t) != n or 0 in t or \
                (n and int.from_bytes(c[-2:], "little") >= CELLS):
            return _each_layout(cells, tallies)  # not one byte a tally, or not valid
        starts.append(at)
        at += n
    if at > 1:
        c = np.frombuffer(b"".join(cells), "<u2")
        # every cell above the one before it, but where a record starts
        up = c[1:] > c[:-1]
        up[[s - 1 for s in starts if 0 < s < at]] = True
        if not up.all():
            return _each_layout(cells, tallies)
    return None


def _each_layout(cells: list[bytes], tallies: list[bytes]) -> str | None:
    for c, t in zip(cells, tallies):
        why = tallies_layout(c, t)
        if why:
            return why
    return None
