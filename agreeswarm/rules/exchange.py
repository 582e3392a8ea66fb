"""One module's share of an agreement, as a state machine a module node drives (no I/O).

The node only moves messages: it sends what ``take_outgoing()`` hands it, hands every
message that arrives to ``accept()``, and calls ``advance()`` once ``ready()``.
Everything a module computes goes through the functions of ``agreement.py``, the
same ones the engine runs for a whole robot, so the values are identical bit for
bit and the modules end at the round the engine reports.

- ``Rounds``: rounds of averaging (neighbour-average, pairwise). At the end of an
  episode the modules themselves decide the last round, with no observer. Round r
  is the last when no module's R changed by more than the tolerance (or r hit the
  cap). Each module knows whether its own R was quiet; every message carries the
  AND of what the sender knows for the last W = N - 1 rounds (``quiet``), and each
  module ANDs what it hears. After round r + W the knowledge about round r has
  crossed any connected robot (its diameter is at most N - 1), so every module
  knows, at the same round, whether r was quiet everywhere. Each keeps its last W
  results and goes back to the last round's. All stop at the same round, so no
  message is ever left waiting.
- ``Flood``: every module relays the records ``(j, R_j, w_j, C_j)`` it knows to the
  neighbours that lack them, until all hold all N; then each takes the weighted
  mean (``agreement.weighted_mean``), summing in ascending id.

Both are an ``Exchange``, the protocol a module node drives.
"""
from __future__ import annotations

from typing import ClassVar, NamedTuple, Protocol

import numpy as np

from .agreement import (LINK_PAIRS, flood_scale, neighbour_average, pair_average,
                        weighted_counts, weighted_mean)
from .lattice import N_ACT, N_OBS
from .tallies import ROW_WIDTH, encode_tallies, tally_table, tally_tables
from .tallies import N_ACT as WIRE_ACT, N_OBS as WIRE_OBS

assert (WIRE_OBS, WIRE_ACT) == (N_OBS, N_ACT)  # the wire's sizes are the lattice's
WIDTH = 1 + N_OBS * ROW_WIDTH  # R, then per observation o its row


class Refused(ValueError):
    """A message the exchange cannot take: the reason names why (the node counts it)."""


class Values:
    """What a module agrees on, ⟨R, C_o, C_oa⟩, as one vector ``x``.

    ``x[0]`` is R; with counts, ``x[1:]`` holds row o = ``[N_o(o), C(o, 0..8)]`` for
    every observation o (zeros where nobody has seen it). On the wire, values mixed in
    rounds of averaging travel as the rows with N_o > 0, in float64 (``wire`` /
    ``from_wire``); a module's own counts, whole numbers, travel as tallies: each (o, a)
    counted and its count (``tallies`` / ``from_tallies``), about a sixth of the bytes.
    """
    __slots__ = ("x",)

    def __init__(self, x: np.ndarray):
        self.x = x

    @classmethod
    def reward(cls, R: float) -> "Values":
        return cls(np.array([R], dtype=np.float64))

    @classmethod
    def of_counts(cls, R: float, C: np.ndarray, N_o: np.ndarray) -> "Values":
        x = np.empty(WIDTH)
        x[0] = R
        t = x[1:].reshape(N_OBS, ROW_WIDTH)
        t[:, 0] = N_o
        t[:, 1:] = C
        return cls(x)

    @property
    def R(self) -> float:
        return float(self.x[0])

    @property
    def has_counts(self) -> bool:
        return len(self.x) > 1

    def table(self) -> np.ndarray | None:
        return self.x[1:].reshape(N_OBS, ROW_WIDTH) if self.has_counts else None

    def dense(self) -> tuple[np.ndarray, np.ndarray]:
        """(C (256, 9), N_o (256,)), contiguous copies."""
        t = self.table()
        return np.ascontiguousarray(t[:, 1:]), np.ascontiguousarray(t[:, 0])

    def wire(self) -> tuple[bytes, bytes]:
        """(rows: the observations with counts as uint8, vals: their rows as float64)."""
        t = self.table()
        if t is None:
            return b"", b""
        rows = np.flatnonzero(t[:, 0])
        return rows.astype(np.uint8).tobytes(), t[rows].astype("<f8").tobytes()

    def tallies(self) -> tuple[bytes, bytes]:
        """A module's own counts on the wire: (cells, tallies), the cell o * 9 + a of each
        (o, a) counted (uint16, ascending) and C(o, a) (uint8, 16 or 32: as wide as the
        largest needs). N_o does not travel: it is its row's sum, exactly (whole numbers
        below 2**53 sum exactly in any order). Values that are not such counts (averages)
        cannot travel so: ValueError."""
        t = self.table()
        if t is None:
            return b"", b""
        C = t[:, 1:]
        n = C[C != 0]
        if not (np.all((n == np.rint(n)) & (n > 0) & (n < 2**32))
                and np.array_equal(t[:, 0], t[:, 1:].sum(axis=1))):
            raise ValueError("only a module's own counts (whole numbers, N_o the sum of "
                             "its row) travel as tallies")
        return encode_tallies(C)

    @classmethod
    def from_tallies(cls, R: float, cells: bytes, tallies: bytes, counts: bool) -> "Values":
        if not counts:
            return cls.reward(R)
        C = tally_table(cells, tallies)
        return cls.of_counts(R, C, C.sum(axis=1))

    @classmethod
    def from_wire(cls, R: float, rows: bytes, vals: bytes, counts: bool) -> "Values":
        if not counts:
            return cls.reward(R)
        x = np.zeros(WIDTH)
        x[0] = R
        r = np.frombuffer(rows, np.uint8)
        x[1:].reshape(N_OBS, ROW_WIDTH)[r] = np.frombuffer(vals, "<f8").reshape(len(r),
                                                                               ROW_WIDTH)
        return cls(x)


class Exchange(Protocol):
    """One module's share of one agreement, as a module node drives it: it sends what
    ``take_outgoing()`` hands it to ``partners()``, once a phase, hands each neighbour's
    message (its fields, as that neighbour's ``take_outgoing()`` made them) to
    ``accept()``, and calls ``advance()`` once ``ready()``, until ``done``; then
    ``result()``."""
    round: int  # the round under way, from 1
    phase: int  # the phase of the round under way (pairwise has several)
    done: bool
    forged: list[tuple[int, int]]  # (sender, origin) of records whose signature failed

    @classmethod
    def begin(cls, i: int, values: Values, links: list[int], scheme, cfg, fixed: int = 0,
              sign=None, check=None) -> "Exchange":
        """Module i's exchange of ``scheme`` with ``links`` in a run of ``cfg``."""

    def partners(self) -> list[int]:
        """Who I exchange with in the phase under way."""

    def take_outgoing(self) -> list[tuple[int, dict]]:
        """The messages of the phase under way, to be sent now: (destination, fields).
        Taken once a phase: taking them may change what the next phase sends."""

    def accept(self, src: int, m: dict) -> bool:
        """File a partner's message: True; False for a copy of one filed or combined
        already; Refused for anything else."""

    def ready(self) -> bool:
        """Has every message of the phase under way come?"""

    def missing(self) -> list[int]:
        """The partners whose message of the phase under way has not come."""

    def advance(self) -> None:
        """Combine the phase's messages; on to the next phase, the next round, or done."""

    def result(self) -> tuple[Values, int]:
        """(my values at the end, the rounds it took)."""


def _bits(flags: list[bool]) -> bytes:
    return np.packbits(np.asarray(flags, dtype=bool), bitorder="little").tobytes()


def _unbits(data: bytes, n: int) -> np.ndarray:
    """The first ``n`` bits of ``data``, least significant first, as 0 and 1 (uint8)."""
    return np.unpackbits(np.frombuffer(data, np.uint8), count=n, bitorder="little")


class Rounds:
    """Module ``i``'s rounds of averaging with ``links`` (its neighbours in ascending id,
    or for pairwise one partner per phase, -1 for none).

    ``fixed``: run exactly that many rounds (the exchanges after a step). Otherwise run
    to MODEL.md's convergence rule, decided among the modules as the module docstring
    says; ``n_modules`` sets the window W = N - 1.
    """
    # each message carries only its sender's own values, which the access list binds to
    # it: nothing is signed, so nothing is forged
    forged: ClassVar[tuple] = ()

    def __init__(self, i: int, values: Values, links: list[int], pairwise: bool, *,
                 n_modules: int, tol: float = 0.0, max_rounds: int = 1, fixed: int = 0):
        self.i, self.pairwise = i, pairwise
        self.links = list(links)
        self.fixed, self.tol, self.cap = fixed, tol, max_rounds
        self.W = 0 if fixed else max(n_modules - 1, 0)
        self.phases = len(self.links) if pairwise else 1  # a partner (or -1) per phase
        self.round, self.phase = 1, 0  # under way
        self.v = values  # my values, after the phases done so far
        self.hist = {0: values}  # results of the last W + 1 rounds
        self.know: dict[int, bool] = {}  # round -> AND of the quiet flags I know
        self.inbox: dict[tuple[int, int, int], dict] = {}  # (round, phase, src) -> message
        self.heard: set[tuple[int, int, int]] = set()  # what was combined already
        self.done = False
        self.last: int | None = None  # the last round, once known
        self._skip_empty_phases()

    @classmethod
    def begin(cls, i: int, values: Values, links: list[int], scheme, cfg,
              fixed: int = 0, sign=None, check=None) -> "Rounds":
        """Module i's exchange of ``scheme`` (schemes.Scheme) in a run of ``cfg``:
        ``fixed`` rounds after a step, or to convergence at the end. (Each message
        carries only its sender's own values, which the access list binds to it:
        nothing to sign.)"""
        return cls(i, values, links, scheme.links == LINK_PAIRS, n_modules=cfg.modules,
                   tol=cfg.agree_tol, max_rounds=cfg.agree_max_rounds, fixed=fixed)

    # -- what the node asks ---------------------------------------------------------------

    def partners(self) -> list[int]:
        """Who I exchange with in the phase under way."""
        if self.pairwise:
            j = self.links[self.phase]
            return [j] if j >= 0 else []
        return self.links

    def take_outgoing(self) -> list[tuple[int, dict]]:
        """The messages of the phase under way, to be sent now: (destination, fields)."""
        rows, vals = self.v.wire()
        fields = {"round": self.round, "phase": self.phase, "R": self.v.R, "rows": rows,
                  "vals": vals, "quiet": self._quiet_bits()}
        return [(j, fields) for j in self.partners()]

    def accept(self, src: int, m: dict) -> bool:
        """File a neighbour's message for this round or the next: True; a copy of one
        filed or combined already (sent again): False; refuse anything else."""
        r, p = m["round"], m["phase"]
        if (r, p, src) in self.heard or self.inbox.get((r, p, src)) == m:
            return False
        if self.done or not (r == self.round or r == self.round + 1):
            raise Refused(f"round {r} is neither the current round {self.round} nor the next")
        if not 0 <= p < self.phases:
            raise Refused(f"phase {p} outside 0..{self.phases - 1}")
        if src not in (self.links if not self.pairwise else [self.links[p]]):
            raise Refused(f"module {src} is not my partner in phase {p}")
        # (no rows where counts are agreed on is a module that counted nothing: all its
        # actions missed their deadlines)
        if m["rows"] and not self.v.has_counts:
            raise Refused("counts where only a reward is agreed on")
        if len(m["quiet"]) != (self.W + 7) // 8:
            raise Refused(f"quiet holds {len(m['quiet'])} bytes, expected {(self.W + 7) // 8}")
        if (r, p, src) in self.inbox:
            raise Refused("a second message for the same exchange")
        self.inbox[(r, p, src)] = m
        return True

    def ready(self) -> bool:
        return all((self.round, self.phase, j) in self.inbox for j in self.partners())

    def missing(self) -> list[int]:
        """The partners of the phase under way whose message has not come."""
        return [j for j in self.partners() if (self.round, self.phase, j) not in self.inbox]

    def advance(self) -> None:
        """Combine the phase's messages into my values; after a round's last phase, decide."""
        got = [self.inbox.pop((self.round, self.phase, j)) for j in self.partners()]
        self.heard.update((self.round, self.phase, j) for j in self.partners())
        vals = [Values.from_wire(m["R"], m["rows"], m["vals"], self.v.has_counts) for m in got]
        if self.pairwise:
            if vals:
                self.v = _mix(pair_average, self.v, vals)
        else:
            self.v = _mix(neighbour_average, self.v, vals)
        for m in got:
            self._hear(m["quiet"], self.round)
        self.phase += 1
        self._skip_empty_phases()

    def result(self) -> tuple[Values, int]:
        """(my values after the last round, the number of rounds)."""
        return self.hist[self.last], self.last

    # -- inside ---------------------------------------------------------------------------

    def _skip_empty_phases(self) -> None:
        if self.pairwise:
            while self.phase < self.phases and self.links[self.phase] < 0:
                self.phase += 1  # no partner: my values stay as they are
        if self.phase == self.phases:
            self._end_round()

    def _end_round(self) -> None:
        r = self.round
        prev = self.hist[r - 1]
        self.hist[r] = self.v
        self.hist.pop(r - 1 - self.W, None)
        if self.fixed:
            if r == self.fixed:
                self.done, self.last = True, r
        else:
            self.know[r] = abs(self.v.R - prev.R) <= self.tol
            decided = r - self.W  # what I know of this round now holds for every module
            if decided >= 1 and (self.know.pop(decided) or decided >= self.cap):
                self.done, self.last = True, decided
        if not self.done:
            self.round, self.phase = r + 1, 0
            self._skip_empty_phases()

    def _quiet_bits(self) -> bytes:
        """Bit b: what I know of round (round - 1 - b), for the W rounds not yet decided."""
        r = self.round
        return _bits([self.know.get(r - 1 - b, True) for b in range(self.W)])

    def _hear(self, data: bytes, r: int) -> None:
        for b, q in enumerate(_unbits(data, self.W)):
            k = r - 1 - b
            if k in self.know and not q:
                self.know[k] = False


def _mix(rule, own: Values, others: list[Values]) -> Values:
    """My share of one exchange: ``rule`` (neighbour_average or pair_average) applied to
    my row and the others' rows, stacked in the order given."""
    M = np.stack([own.x, *(v.x for v in others)])
    out = np.empty((1, M.shape[1]))
    if rule is pair_average:
        pair_average(M, 0, 1, out)
    else:
        n = len(others)
        neighbour_average(M, 0, np.arange(1, n + 1, dtype=np.int64)[None], n, out)
    return Values(out[0])


class Record(NamedTuple):
    """Module j's record in a flood, as it travels: relayed as received, unpacked once."""
    R: float
    w: float  # n_j + 1, or 1 for the plain mean
    cells: bytes  # its own counts on the wire (Values.tallies)
    tallies: bytes
    sig: bytes  # by its origin, over the rest (signing.py); empty when unsigned

    @property
    def signed(self) -> tuple:
        """What the signature covers (with the run, the generation, the episode and j)."""
        return self[:4]


def _covers(rec: Record | None, R: float, w: float, cells: bytes, tallies: bytes) -> bool:
    """Does ``rec`` say what a record of (R, w, cells, tallies) says (its signature's
    cover)?"""
    return rec is not None and rec.R == R and rec.w == w and rec.cells == cells and \
        rec.tallies == tallies


class Flood:
    """Module ``i``'s relay of records to its lattice neighbours ``links`` (ascending ids).

    A record is ``(R_j, w_j, counts_j)``; ``w_j`` is n_j + 1, or 1 with ``unit``. Every
    message of round k to a neighbour carries the ids I knew entering round k
    (``have``), whether that was all N (``complete``), and the records that neighbour
    lacks as far as I know. A link closes after a round in which both ends said
    complete; I am done when all my links are closed.

    ``sign(R, w, cells, tallies)`` signs my record; ``check(j, sig, R, w, cells, tallies)``
    checks a record of origin j before I take it, even from j itself: a record I take I relay,
    and a bad signature found downstream would name me. A record is checked once, as its
    message arrives (not in a burst when the round's last message comes): the same
    record relayed again, by another neighbour or in another round, is known by its
    bytes. A record that fails is not taken, and ``forged`` lists it as (who sent it,
    whose it claims to be): I go on waiting for the true one, from another neighbour.
    """

    def __init__(self, i: int, values: Values, links: list[int], *, n_modules: int,
                 unit: bool, sign=None, check=None):
        self.i, self.n = i, n_modules
        self.links = list(links)
        w = 1.0 if unit else len(self.links) + 1.0
        cells, tallies = values.tallies()
        sig = sign(values.R, w, cells, tallies) if sign else b""
        self.known: dict[int, Record] = {i: Record(values.R, w, cells, tallies, sig)}
        self.check = check
        self.checked: dict[int, Record] = {}  # origin -> its last record whose signature held
        self.forged: list[tuple[int, int]] = []
        self.counts = values.has_counts
        self.has: dict[int, set[int]] = {j: set() for j in self.links}  # what j has, I know
        self.open = set(self.links)
        self.round = 1
        self.inbox: dict[tuple[int, int], tuple[dict, set]] = {}  # -> (message, bad ids)
        self.heard: set[tuple[int, int]] = set()
        self.phase = 0  # a flood round has one phase
        self.done = not self.links
        self.rounds = 0

    @classmethod
    def begin(cls, i: int, values: Values, links: list[int], scheme, cfg,
              fixed: int = 0, sign=None, check=None) -> "Flood":
        """Module i's flood of ``scheme`` (schemes.Scheme) in a run of ``cfg``."""
        if fixed:
            raise ValueError("a flood has no rounds to stop after")
        return cls(i, values, links, n_modules=cfg.modules, unit=scheme.unit_weights,
                   sign=sign, check=check)

    def partners(self) -> list[int]:
        return sorted(self.open)

    def take_outgoing(self) -> list[tuple[int, dict]]:
        """The messages of the round under way, to be sent now: (destination, fields).
        Each partner is counted as holding, from now on, the records it is sent (``has``):
        the next round sends it only what it still lacks."""
        known = self.known
        complete = len(known) == self.n
        have = _bits([j in known for j in range(self.n)])
        held = known.keys()
        out = []
        for j in self.partners():
            send = sorted(held - self.has[j])
            self.has[j].update(send)
            recs = [known[k] for k in send]
            out.append((j, {"round": self.round, "complete": complete, "have": have,
                            "ids": send, "Rs": [r.R for r in recs],
                            "ws": [r.w for r in recs], "cells": [r.cells for r in recs],
                            "tallies": [r.tallies for r in recs],
                            "sigs": [r.sig for r in recs]}))
        return out

    def accept(self, src: int, m: dict) -> bool:
        """As Rounds.accept."""
        r = m["round"]
        if (r, src) in self.heard or self.inbox.get((r, src), (None,))[0] == m:
            return False
        if self.done or not (r == self.round or r == self.round + 1):
            raise Refused(f"round {r} is neither the current round {self.round} nor the next")
        if src not in self.open:
            raise Refused(f"module {src} is not an open link of mine")
        if len(m["have"]) != (self.n + 7) // 8:
            raise Refused(f"have holds {len(m['have'])} bytes, expected {(self.n + 7) // 8}")
        if max(m["ids"], default=-1) >= self.n:
            raise Refused("a record of a module that is not in this run")
        if not self.counts and any(m["cells"]):  # (no cells with counts: nothing counted)
            raise Refused("counts where only a reward is agreed on")
        if (r, src) in self.inbox:
            raise Refused("a second message for the same round")
        self.inbox[(r, src)] = (m, self._forged_in(m))
        return True

    def _forged_in(self, m: dict) -> set[int]:
        """The ids of the records of ``m`` that are not signed by their origin. Each record
        is checked once: one I hold, or checked before, is known by what its signature
        covers (R, w and its counts' bytes, compared field by field: no tuple is made)."""
        bad: set[int] = set()
        if self.check is None:
            return bad
        known, checked = self.known, self.checked
        for k, R, w, cells, tallies, sig in zip(m["ids"], m["Rs"], m["ws"], m["cells"],
                                                m["tallies"], m["sigs"]):
            if _covers(checked.get(k), R, w, cells, tallies) or \
                    _covers(known.get(k), R, w, cells, tallies):
                continue
            if self.check(k, sig, R, w, cells, tallies):
                checked[k] = Record(R, w, cells, tallies, sig)
            else:
                bad.add(k)
        return bad

    def ready(self) -> bool:
        # a flood that has not ended after N + 1 rounds cannot: a record that never comes
        # (a forger between me and its origin). Waiting, not going round for ever, lets
        # the world see the stall.
        if self.round > self.n + 1:
            return False
        r, inbox = self.round, self.inbox
        for j in self.open:
            if (r, j) not in inbox:
                return False
        return True

    def missing(self) -> list[int]:
        return [j for j in self.partners() if (self.round, j) not in self.inbox]

    def advance(self) -> None:
        known = self.known
        complete = len(known) == self.n  # as my messages of this round said
        closing = []
        for j in self.partners():
            m, bad = self.inbox.pop((self.round, j))
            self.heard.add((self.round, j))
            ids = m["ids"]
            sent = set(ids)  # what j holds now, as far as I can believe it
            if bad or not sent.issubset(known):  # a Record only for each one I take
                for at, k in enumerate(ids):
                    if k in bad:
                        self.forged.append((j, k))
                        sent.discard(k)  # j may lack the true one: it gets it from me
                    elif k not in known:
                        known[k] = Record(m["Rs"][at], m["ws"][at], m["cells"][at],
                                          m["tallies"][at], m["sigs"][at])
            has = self.has[j]
            has.update(np.flatnonzero(_unbits(m["have"], self.n)).tolist())
            has.update(sent)
            if complete and m["complete"]:
                closing.append(j)
        self.open.difference_update(closing)
        self.rounds = self.round
        self.round += 1
        if not self.open:
            self.done = True

    def result(self) -> tuple[Values, int]:
        """(the weighted mean of every record, the rounds I took)."""
        recs = [self.known[j] for j in sorted(self.known)]
        R = np.array([r.R for r in recs])
        w = np.array([r.w for r in recs])
        if not self.counts:
            return Values.reward(float(weighted_mean(R, w))), self.rounds
        C, N_o = tally_tables([r.cells for r in recs], [r.tallies for r in recs])
        rows = np.flatnonzero(N_o.sum(axis=0)).astype(np.int64)
        out_C, out_N = np.zeros((N_OBS, N_ACT)), np.zeros(N_OBS)
        weighted_counts(C, N_o, w, rows, flood_scale(w), out_C, out_N)
        return Values.of_counts(float(weighted_mean(R, w)), out_C, out_N), self.rounds
