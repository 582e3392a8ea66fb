"""What a run's episodes send on the wire, message by message, predicted from the engine's
own episodes (no I/O): the messages and bytes each process of a closed swarm would send
for the first time, by kind, for the protocol the run simulates.

Everything the swarm sends per episode is fixed by the episode: the observations and
actions of every step, the ends, the dones, and the agreement, whose messages depend
only on the rounds before them (a flood's records, a round's rows), never on timing. So
the engine can count them exactly: ``swarm sim`` writes them to summary.json's
``traffic``, as ``swarm run`` writes what its processes counted (``Bus.traffic``); on a
clean run the two are equal (tests/test_swarm_traffic.py). The sizes are msgpack's, field
by field, in the table's order (bus/kinds.py; tests/test_traffic.py holds each against
``encode``). Not counted here: what depends on timing (hello, ready, ping, messages
sent again) and the policies at the end.

``block_traffic`` counts a block of episodes in one call of compiled code.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from ..rules.agreement import LINK_PAIRS, MAX_LINKS, exchange_table_into
from ..bus.kinds import PROTOCOL
from ..rules import tallies
from ..rules.lattice import grid_for, reset

# the kinds counted, in the order of block_traffic's rows
KINDS = ("obs", "act", "end", "ended", "done", "agree", "relay", "counts", "consensus")
OBS, ACT, END, ENDED, DONE, AGREE, RELAY, COUNTS, CONSENSUS = range(len(KINDS))
RUN_ID = 16  # characters of a run id (bus.new_run_id)
SIG = 64  # bytes of a record's signature in a closed swarm
FLOAT = 9  # a float64
ROW = 80  # bytes of a row of counts in ``vals`` (ROW_WIDTH float64)
# a row as float32 instead: what neighbour-average would send with its rows compressed
# (summary.json's traffic "compressed_bytes"; the same messages, only vals shorter)
ROW32 = ROW // 2
WORDS = 4  # uint64 words of a set of observations (256 bits)
THETA = 8 * 256 * 9  # bytes of a theta (float64)


# --- msgpack's sizes -----------------------------------------------------------------

@njit(cache=True)
def int_size(v):
    if 0 <= v <= 127 or -32 <= v < 0:
        return 1
    if v >= 0:
        return 2 if v <= 0xFF else 3 if v <= 0xFFFF else 5 if v <= 0xFFFFFFFF else 9
    return 2 if v >= -128 else 3 if v >= -32768 else 5 if v >= -2**31 else 9


@njit(cache=True)
def bin_size(n):
    return n + (2 if n <= 0xFF else 3 if n <= 0xFFFF else 5)


@njit(cache=True)
def str_size(n):
    return n + (1 if n <= 31 else 2 if n <= 0xFF else 3 if n <= 0xFFFF else 5)


@njit(cache=True)
def array_size(n):
    """An array's header (its elements are counted apart)."""
    return 1 if n <= 15 else 3 if n <= 0xFFFF else 5


@njit(cache=True)
def head(fields):
    """The array header, the protocol version and the run id of a payload of ``fields``."""
    return array_size(fields + 2) + int_size(PROTOCOL) + str_size(RUN_ID)


# --- each kind's size, from its values (bus/kinds.py's field order) -----------------

@njit(cache=True)
def links_size(links, n):
    s = array_size(n)
    for a in range(n):
        s += int_size(links[a])
    return s


@njit(cache=True)
def obs_size(e, t, o, dx, links, n):  # e g t o dx missed links
    return (head(7) + int_size(e) + 1 + int_size(t) + int_size(o) + int_size(dx) + 1
            + links_size(links, n))


@njit(cache=True)
def end_size(e, dx, mean, links, n):  # e g R mean dx missed links
    return head(7) + int_size(e) + 1 + FLOAT + (FLOAT if mean else 1) + int_size(dx) + 1 + \
        links_size(links, n)


@njit(cache=True)
def act_size(i, e, t, a):  # src e g t a
    return head(5) + int_size(i) + int_size(e) + 1 + int_size(t) + int_size(a)


@njit(cache=True)
def ended_size(i, e):  # src e g
    return head(3) + int_size(i) + int_size(e) + 1


@njit(cache=True)
def done_size(i, e, rounds):  # src e g R rounds
    return head(5) + int_size(i) + int_size(e) + 1 + FLOAT + int_size(rounds)


@njit(cache=True)
def agree_size(i, e, step, t, r, phase, rows, quiet):
    # src e g stage t round phase R rows vals quiet
    return (head(11) + int_size(i) + int_size(e) + 1 + str_size(4 if step else 3)
            + int_size(t) + int_size(r) + int_size(phase) + FLOAT + bin_size(rows)
            + bin_size(ROW * rows) + bin_size(quiet))


tally_width = njit(cache=True)(tallies.tally_width)  # the wire's own rule, compiled


@njit(cache=True)
def counts_size(i, e, cells, width):  # src e g cells tallies
    return head(5) + int_size(i) + int_size(e) + 1 + bin_size(2 * cells) + \
        bin_size(width * cells)


@njit(cache=True)
def consensus_size(i, e, degree):  # src e g degree theta
    return head(5) + int_size(i) + int_size(e) + 1 + int_size(degree) + bin_size(THETA)


@njit(cache=True)
def record_size(j, cells, width, signed):
    """A record's share of a relay: its id, R, w, cells, tallies and signature."""
    return int_size(j) + 2 * FLOAT + bin_size(2 * cells) + bin_size(width * cells) + \
        bin_size(SIG if signed else 0)


@njit(cache=True)
def relay_size(i, e, r, n_modules, k):
    """A relay of k records, but for the records' own shares (record_size)."""
    # src e g round complete have ids Rs ws cells tallies sigs
    return (head(12) + int_size(i) + int_size(e) + 1 + int_size(r) + 1
            + bin_size((n_modules + 7) // 8) + 6 * array_size(k))


# --- an episode's exchanges ------------------------------------------------------------

@njit(cache=True)
def _popcount(sets, i):
    n = 0
    for w in range(sets.shape[1]):
        x = sets[i, w]
        while x:
            x &= x - np.uint64(1)
            n += 1
    return n


@njit(cache=True)
def _relays(i, a, e, r, n, start, has, sent, rec, out):
    """Module i's relay of round r on its a-th link: the records it knew entering the
    round that it does not know the link has; counted into ``out[RELAY]``."""
    k, size = 0, 0
    for w in range(start.shape[1]):
        s = start[i, w] & ~has[i, a, w]
        sent[i, a, w] = s
        has[i, a, w] |= s
        for byte in range(8):  # the records sent: the bits set, a byte at a time
            x = (s >> np.uint64(8 * byte)) & np.uint64(0xFF)
            j = w * 64 + 8 * byte
            while x:
                if x & np.uint64(1):
                    k += 1
                    size += rec[j]
                x >>= np.uint64(1)
                j += 1
    out[RELAY, 0] += 1
    out[RELAY, 1] += relay_size(i, e, r, n, k) + size


@njit(cache=True)
def _take(i, a, table, start, known, has, sent):
    """What module i takes of its a-th link's relay: its records, and what it had."""
    j = table[i, a]
    b = 0
    while table[j, b] != i:
        b += 1
    for w in range(start.shape[1]):
        known[i, w] |= sent[j, b, w]
        has[i, a, w] |= start[j, w] | sent[j, b, w]


@njit(cache=True)
def flood(e, table, counts, cells, widths, signed, out, rounds_of):
    """A flood on the exchange graph ``table``/``counts`` (neighbours in ascending id), as
    exchange.Flood runs it: its relays' count and bytes into ``out[RELAY]``, each module's
    rounds into ``rounds_of``. A link closes after a round in which both ends said they
    held every record; a module is done when all its links are closed."""
    n = table.shape[0]
    words = (n + 63) // 64
    rec = np.empty(words * 64, np.int64)  # each record's share of a relay
    known = np.zeros((n, words), np.uint64)
    has = np.zeros((n, MAX_LINKS, words), np.uint64)  # what i knows its a-th link has
    opened = np.zeros((n, MAX_LINKS), np.bool_)
    for i in range(n):
        rec[i] = record_size(i, cells[i], widths[i], signed)
        known[i, i >> 6] |= np.uint64(1) << np.uint64(i & 63)
        opened[i, :counts[i]] = True
        rounds_of[i] = 0
    sent = np.zeros((n, MAX_LINKS, words), np.uint64)
    start = np.empty((n, words), np.uint64)
    complete = np.empty(n, np.bool_)
    r = 0
    while opened.any():
        r += 1
        start[:] = known
        for i in range(n):
            complete[i] = _popcount(start, i) == n
        for i in range(n):  # round r's relays, from what each knew entering it
            for a in range(counts[i]):
                if opened[i, a]:
                    _relays(i, a, e, r, n, start, has, sent, rec, out)
        for i in range(n):  # and what each takes of them
            for a in range(counts[i]):
                if opened[i, a]:
                    _take(i, a, table, start, known, has, sent)
        for i in range(n):
            for a in range(counts[i]):
                if opened[i, a] and complete[i] and complete[table[i, a]]:
                    opened[i, a] = False
            if rounds_of[i] == 0 and counts[i] > 0 and not opened[i, :counts[i]].any():
                rounds_of[i] = r


@njit(cache=True)
def _sum_int_size(a, b):
    """int_size(r) summed over r = a .. b (a >= 1)."""
    s = 0
    for low, high, size in ((1, 127, 1), (128, 255, 2), (256, 65535, 3),
                            (65536, 4294967295, 5)):
        lo, hi = max(a, low), min(b, high)
        if lo <= hi:
            s += (hi - lo + 1) * size
    return s


@njit(cache=True)
def _round_messages(e, step, t, table, counts, pairs, phases, r, quiet, cur, nxt, out):
    """Round r's agree messages into ``out``, from the rows ``cur``, which become the rows
    after the round (``nxt``: scratch, the rows entering each phase). Returns (the
    messages, their bytes but for int_size(r), what float32 rows would save of them,
    whether the rows changed); ``out``'s third column, if it has one, counts the bytes
    with float32 rows."""
    n = table.shape[0]
    msgs, size, shorter = 0, 0, 0  # shorter: what float32 rows would save
    changed = False
    nxt[:] = cur
    for p in range(phases if pairs else 1):
        for i in range(n):
            k = (1 if table[i, p] >= 0 else 0) if pairs else counts[i]
            if k:
                rows = _popcount(nxt, i)
                msgs += k
                size += k * (agree_size(i, e, step, t, r, p, rows, quiet) - int_size(r))
                shorter += k * (bin_size(ROW * rows) - bin_size(ROW32 * rows))
        for i in range(n):
            for w in range(WORDS):
                v = nxt[i, w]
                if pairs:
                    j = table[i, p]
                    if j >= 0:
                        v |= nxt[j, w]
                else:
                    for a in range(counts[i]):
                        v |= nxt[table[i, a], w]  # the rows entering the round
                changed = changed or v != nxt[i, w]
                cur[i, w] = v
        if pairs:
            nxt[:] = cur
    if not pairs:
        nxt[:] = cur
    out[AGREE, 0] += msgs
    out[AGREE, 1] += size + msgs * int_size(r)
    if out.shape[1] > 2:  # the same messages with float32 rows
        out[AGREE, 2] += size - shorter + msgs * int_size(r)
    return msgs, size, shorter, changed


@njit(cache=True)
def rounds_of_averaging(e, step, t, table, counts, pairs, phases, rounds, quiet, rows,
                        out):
    """``rounds`` rounds of averaging (neighbour-average, or pairwise in ``phases``
    phases) on ``table``: their agree messages into ``out[AGREE]``. ``rows`` (N, WORDS):
    the observations each module's values hold rows of, entering the first round, grown
    as the rounds mix them (empty: a reward only). Once a round leaves the rows as they
    were, the rounds after it send the same messages: summed at once."""
    cur = rows.copy()
    nxt = rows.copy()
    for r in range(1, rounds + 1):
        msgs, size, shorter, changed = _round_messages(e, step, t, table, counts, pairs,
                                                       phases, r, quiet, cur, nxt, out)
        if not changed and r < rounds:
            tail = msgs * _sum_int_size(r + 1, rounds)
            out[AGREE, 0] += msgs * (rounds - r)
            out[AGREE, 1] += size * (rounds - r) + tail
            if out.shape[1] > 2:
                out[AGREE, 2] += (size - shorter) * (rounds - r) + tail
            return


@njit(cache=True)
def _links(table, counts, i, pairs, phases, buf):
    m = phases if pairs else counts[i]
    for a in range(m):
        buf[a] = table[i, a]
    return m


@njit(cache=True)
def _steps(e, pos, obs, final, step_x, pairs, phases, diag, grid, ox, spare, table, counts,
           out):
    """Every step's observations and actions, and the exchanges after each (with step
    exchanges), into ``out``."""
    T, n = obs.shape
    links_kind = LINK_PAIRS if pairs else 0
    buf = np.empty(MAX_LINKS, np.int64)
    none = np.empty(0, np.int64)
    # every step's observations and actions, in sums: a step's t, a module's id, an
    # observation's value and a link list's length are what sizes vary with
    nt, steps, ids = n * T, 1 + _sum_int_size(1, T - 1), 0
    for i in range(n):
        ids += int_size(i)
    o_extra = 0
    for t in range(T):
        for i in range(n):
            o_extra += int_size(obs[t, i]) - 1
    out[OBS, 0] += nt
    out[OBS, 1] += nt * (obs_size(e, 0, 0, 0, none, 0) - 1) + n * steps + o_extra
    out[ACT, 0] += nt
    out[ACT, 1] += nt * (act_size(0, e, 0, 0) - 2) + T * ids + n * steps
    for t in range(T if step_x > 0 else 0):
        if t > 0:  # obs(t) carries the links after step t - 1
            reset(grid, ox, spare, pos[t])
            exchange_table_into(grid, ox, spare, links_kind, diag, table, counts)
            for i in range(n):
                m = _links(table, counts, i, pairs, phases, buf)
                out[OBS, 1] += links_size(buf, m) - links_size(none, 0)
        if step_x > 0:  # the exchanges after step t, on the configuration after it
            reset(grid, ox, spare, pos[t + 1] if t + 1 < T else final)
            exchange_table_into(grid, ox, spare, links_kind, diag, table, counts)
            rounds_of_averaging(e, True, t, table, counts, pairs, phases, step_x, 0,
                                np.zeros((n, WORDS), np.uint64), out)


@njit(cache=True)
def _own_counts(obs, act, cells, widths, seen):
    """Each module's own counts: how many (o, a) it counted (``cells``), the width of its
    tallies (``widths``), and the o it saw (``seen``, a set of observations)."""
    T, n = obs.shape
    mark = np.zeros(256 * 9, np.int64)  # module i + 1 where i counted it
    tally = np.zeros(256 * 9, np.int64)
    for i in range(n):
        largest = 0
        for t in range(T):
            o, a = obs[t, i], act[t, i]
            c = o * 9 + a
            if mark[c] != i + 1:
                mark[c], tally[c] = i + 1, 0
                cells[i] += 1
            tally[c] += 1
            largest = max(largest, tally[c])
            seen[i, o >> 6] |= np.uint64(1) << np.uint64(o & 63)
        widths[i] = tally_width(largest)


@njit(cache=True)
def episode_traffic(e, pos, obs, act, final, local, rounds, rules, grid, ox, out, spare):
    """One episode's messages and bytes by kind into ``out`` (len(KINDS), 2). ``rules``:
    (step exchanges, agrees at end, flood, pairs, connectivity 8, mean given, gathers
    all, agreed counts, signed, averages theta)."""
    (step_x, at_end, is_flood, pairs, diag, mean, gathers, agreed, signed, averages) = rules
    T, n = obs.shape
    phases = (8 if diag else 4) if pairs else 0  # agreement.pair_phases
    links_kind = LINK_PAIRS if pairs else 0
    table = np.empty((n, MAX_LINKS), np.int64)
    counts = np.empty(n, np.int64)
    buf = np.empty(MAX_LINKS, np.int64)
    cells, widths = np.zeros(n, np.int64), np.ones(n, np.int64)
    seen = np.zeros((n, WORDS), np.uint64)
    if agreed or gathers:
        _own_counts(obs, act, cells, widths, seen)
    _steps(e, pos, obs, final, step_x, pairs, phases, diag, grid, ox, spare, table, counts,
           out)
    reset(grid, ox, spare, final)
    exchange_table_into(grid, ox, spare, links_kind, diag, table, counts)
    for i in range(n):
        m = _links(table, counts, i, pairs, phases, buf) \
            if (at_end or step_x > 0 or averages) else 0
        out[END, 0] += 1
        out[END, 1] += end_size(e, final[i, 0] - pos[T - 1, i, 0], mean, buf, m)
        out[ENDED, 0] += 1
        out[ENDED, 1] += ended_size(i, e)
    own_rounds = np.zeros(n, np.int64)
    last = rounds - step_x * T  # the end exchange's last round
    if at_end and is_flood:  # each record carries its origin's counts, if agreed on
        flood(e, table, counts, cells if agreed else np.zeros(n, np.int64), widths, signed,
              out, own_rounds)
    elif at_end:  # rounds of averaging: on for W = N - 1 rounds past the last
        rounds_of_averaging(e, False, T, table, counts, pairs, phases, last + n - 1,
                            (n - 1 + 7) // 8, seen if agreed else np.zeros((n, WORDS),
                                                                           np.uint64), out)
        own_rounds[:] = last
    if gathers:
        for i in range(n):
            out[COUNTS, 0] += n - 1
            out[COUNTS, 1] += (n - 1) * counts_size(i, e, cells[i], widths[i])
    if averages:  # the consensus step: one theta to each neighbour, and its round
        for i in range(n):
            out[CONSENSUS, 0] += counts[i]
            out[CONSENSUS, 1] += counts[i] * consensus_size(i, e, counts[i])
            own_rounds[i] = 1
    for i in range(n):
        out[DONE, 0] += 1
        out[DONE, 1] += done_size(i, e, own_rounds[i] + step_x * T)


@njit(cache=True)
def _block(first, pos, obs, act, final, local, rounds, rules, grid, ox, out, spare):
    """``grid`` holds the configuration ``spare`` (the start, at first)."""
    for b in range(obs.shape[0]):
        episode_traffic(first + b, pos[b], obs[b], act[b], final[b], local[b], rounds[b],
                        rules, grid, ox, out, spare)


class Traffic:
    """A run's predicted traffic, summed block by block (``add``), for summary.json."""

    def __init__(self, cfg, signed: bool = True, counted: dict | None = None):
        from ..rules.conditions import condition
        from ..rules.inputs import GATHERS_ALL
        from ..rules.schemes import scheme
        cond, sch = condition(cfg.condition), scheme(cfg.agreement)
        # (average-theta's links are the lattice neighbours, whatever the scheme)
        self.rules = (int(cond.step_exchanges), bool(cond.agrees_at_end),
                      sch.family == "flood", sch.links == LINK_PAIRS and not
                      cond.average_theta, cfg.connectivity == "8", bool(cond.needs_mean),
                      cond.counts in GATHERS_ALL, cond.counts == "agreed", bool(signed),
                      bool(cond.average_theta))
        from ..rules.lattice import start_positions
        start = start_positions(*cfg.shape)
        self.grid, self.ox = grid_for(start, cfg.steps)
        self.spare = start.copy()  # the configuration on the grid
        # messages, bytes, and bytes with float32 rows (agree only)
        self.out = np.zeros((len(KINDS), 3), np.int64)
        if counted:  # a resumed run's, so far
            for k, kind in enumerate(KINDS):
                self.out[k] = (counted["messages"].get(kind, 0), counted["bytes"].get(kind, 0),
                               counted.get("compressed_bytes", {}).get(kind, 0))

    def add(self, blk) -> None:
        """The episodes of an engine.Block."""
        r, t = blk.results, blk.trace
        _block(blk.first, t.pos, t.obs, t.act, r.final, r.local, r.rounds, self.rules,
               self.grid, self.ox, self.out, self.spare)

    def summary(self) -> dict:
        """{"messages": {kind: n}, "bytes": {kind: n}} of the kinds sent at all."""
        sent = [(kind, int(m), int(b)) for kind, (m, b, _) in zip(KINDS, self.out) if m]
        out = {"messages": {k: m for k, m, _ in sent}, "bytes": {k: b for k, _, b in sent}}
        if self.out[AGREE, 2]:  # rounds of averaging: their bytes with float32 rows too
            out["compressed_bytes"] = {"agree": int(self.out[AGREE, 2])}
        return out
