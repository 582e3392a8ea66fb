"""A module's share of agreement (exchange.py), driven in memory: N state machines
exchanging messages in a random order reach exactly the engine's values and rounds,
decide the last round among themselves, and leave no message unread."""
import random

import numpy as np
import pytest

from agreeswarm.rules.agreement import LINK_NEIGHBOURS, LINK_PAIRS, agree_end, exchange_table
from agreeswarm.rules.exchange import Flood, Refused, Rounds, Values
from agreeswarm.rules.lattice import Lattice, start_positions
from agreeswarm.rules.state import Counts, Robot, Rules

ARM = [(x, y) for y in range(2) for x in range(4)] + [(4, 1), (5, 1), (6, 1), (6, 2), (6, 3)]
SHAPES = {"rectangle": start_positions(5, 3).tolist(), "arm": ARM,
          "line": [(x, 0) for x in range(7)], "alone": [(0, 0)]}
FAMILY = {"rounds": 0, "flood": 1}


def robot_counts(cells, seed):
    """A configuration, local rewards and per-module counts as after an episode."""
    lat = Lattice(cells, steps=2)
    n = lat.n
    rng = np.random.default_rng(seed)
    R = rng.integers(-2, 6, size=n).astype(float)
    C = np.zeros((n, 256, 9))
    for i in range(n):
        for _ in range(12):
            C[i, rng.integers(0, 40), rng.integers(0, 9)] += 1.0
    return lat, R, C, C.sum(axis=2)


def engine(lat, R, C, N_o, family, links, unit, counts, tol, cap):
    n = lat.n
    robot = Robot(lat.grid, lat.ox, lat.pos, lat.pos.copy())
    rules = Rules(reward=3, counts=1, step_exchanges=0, family=FAMILY[family], links=links,
                  unit_weights=unit, tol=tol, max_rounds=cap, central_sum=False)
    cnt = Counts(C.copy(), N_o.copy(), np.zeros_like(C), np.zeros_like(N_o))
    rows = np.flatnonzero(N_o.sum(axis=0)).astype(np.int64)
    out = np.empty(n)
    rounds = agree_end(robot, rules, cnt, R, rows, counts, out)
    if family == "flood":  # every module's counts, written once into row 0
        return out, cnt.C_agreed[[0] * n], cnt.N_agreed[[0] * n], rounds
    return out, cnt.C_agreed, cnt.N_agreed, rounds


def drive(machines, rng, tamper=None):
    """Run the exchanges with messages delivered at random times; return the number of
    messages sent. Every module sends its messages of a phase once, then advances when
    it has its partners' messages."""
    queue = []  # (dst, src, fields) in flight
    sent_for = {}
    sent = 0
    while not all(m.done for m in machines.values()):
        choices = []
        for i, m in machines.items():
            if m.done:
                continue
            step = (m.round, getattr(m, "phase", 0))
            if sent_for.get(i) != step:
                choices.append(("send", i))
            elif m.ready():
                choices.append(("advance", i))
        choices += [("deliver", k) for k in range(len(queue))]
        assert choices, "deadlock: nobody can move"
        what, k = rng.choice(choices)
        if what == "send":
            m = machines[k]
            sent_for[k] = (m.round, getattr(m, "phase", 0))
            for dst, fields in m.take_outgoing():
                queue.append((dst, k, dict(fields)))
                sent += 1
        elif what == "advance":
            machines[k].advance()
        else:
            dst, src, fields = queue.pop(k)
            if tamper:
                tamper(fields)
            machines[dst].accept(src, fields)
    assert not queue, "messages left waiting after everyone ended"
    return sent


def machines_for(lat, R, C, N_o, family, links, unit, counts, tol, cap):
    table, n_links = exchange_table(lat.grid, lat.ox, lat.pos, links, False)
    out = {}
    for i in range(lat.n):
        v = Values.of_counts(R[i], C[i], N_o[i]) if counts else Values.reward(R[i])
        my_links = table[i, :n_links[i]].tolist()
        if family == "rounds":
            out[i] = Rounds(i, v, my_links, links == LINK_PAIRS, n_modules=lat.n, tol=tol,
                            max_rounds=cap)
        else:
            out[i] = Flood(i, v, my_links, n_modules=lat.n, unit=unit)
    return out


CASES = [("rounds", LINK_NEIGHBOURS, False), ("rounds", LINK_PAIRS, False),
         ("flood", LINK_NEIGHBOURS, False), ("flood", LINK_NEIGHBOURS, True)]


@pytest.mark.parametrize("shape", SHAPES)
@pytest.mark.parametrize("family,links,unit", CASES,
                         ids=["neighbour-average", "pairwise", "flood", "flood-mean"])
@pytest.mark.parametrize("counts", [False, True], ids=["R", "R+counts"])
def test_modules_reach_the_engines_values_and_rounds(shape, family, links, unit, counts):
    lat, R, C, N_o = robot_counts(SHAPES[shape], seed=len(shape))
    tol, cap = 1e-6, 2000
    want_R, want_C, want_N, want_rounds = engine(lat, R, C, N_o, family, links, unit, counts,
                                                 tol, cap)
    ms = machines_for(lat, R, C, N_o, family, links, unit, counts, tol, cap)
    drive(ms, random.Random(7))
    rounds = []
    for i, m in ms.items():
        v, r = m.result()
        rounds.append(r)
        assert v.R == want_R[i]  # bit for bit
        if counts:
            Ci, Ni = v.dense()
            if family == "flood":  # exact: the same sums in the same order
                assert np.array_equal(Ci, want_C[i]) and np.array_equal(Ni, want_N[i])
            else:  # the engine applies W**r to the counts: equal to rounding
                assert np.abs(Ci - want_C[i]).max() < 1e-9
    assert max(rounds) == want_rounds
    if family == "rounds":
        assert len(set(rounds)) == 1  # every module found the same last round


@pytest.mark.parametrize("family,links,unit", CASES,
                         ids=["neighbour-average", "pairwise", "flood", "flood-mean"])
def test_a_module_that_counted_nothing_takes_part(family, links, unit):
    """All of module 2's actions missed their deadlines: it brings zero counts (no rows on
    the wire), and everyone still reaches the engine's values."""
    lat, R, C, N_o = robot_counts(SHAPES["rectangle"], seed=3)
    C[2], N_o[2] = 0.0, 0.0
    want_R, want_C, _, _ = engine(lat, R, C, N_o, family, links, unit, True, 1e-6, 2000)
    ms = machines_for(lat, R, C, N_o, family, links, unit, True, 1e-6, 2000)
    drive(ms, random.Random(5))
    for i, m in ms.items():
        v, _ = m.result()
        assert v.R == want_R[i]
        assert np.abs(v.dense()[0] - want_C[i]).max() < 1e-9


def test_the_round_cap_is_found_without_an_observer():
    lat, R, C, N_o = robot_counts(ARM, seed=3)
    ms = machines_for(lat, R, C, N_o, "rounds", LINK_NEIGHBOURS, False, False, 1e-12, 9)
    drive(ms, random.Random(1))
    assert {m.result()[1] for m in ms.values()} == {9}
    want, _, _, rounds = engine(lat, R, C, N_o, "rounds", LINK_NEIGHBOURS, False, False,
                                1e-12, 9)
    assert rounds == 9 and all(m.result()[0].R == want[i] for i, m in ms.items())


def test_flood_ends_within_the_diameter_plus_one():
    lat, R, C, N_o = robot_counts(SHAPES["line"], seed=1)  # a line of 7: diameter 6
    ms = machines_for(lat, R, C, N_o, "flood", LINK_NEIGHBOURS, True, False, 0, 1)
    sent = drive(ms, random.Random(2))
    ends = sorted(m.result()[1] for m in ms.values())
    assert ends[-1] == 7 and ends[0] >= 4  # the middle module is done sooner
    assert sent < 7 * 2 * 8  # each link carries a few messages, not one per round and record


def test_a_signed_flood_drops_a_badly_signed_record_even_from_its_origin():
    """A line of 3, signed: module 0 signs its own record with a key of another run.
    Module 1 checks it though it came from module 0 itself, drops it and lists (0, 0);
    so module 2 never gets it, and never blames module 1. Without the bad signature every
    module takes every record."""
    from agreeswarm.bus import signing
    keys = [signing.new_key() for _ in range(3)]
    verifier = signing.Verifier([pub for _, pub in keys])
    lat, R, C, N_o = robot_counts(SHAPES["line"][:3], seed=4)

    def flood(bad: bool):
        table, n_links = exchange_table(lat.grid, lat.ox, lat.pos, LINK_NEIGHBOURS, False)
        ms = {}
        for i in range(3):
            who = signing.Signer(signing.new_key()[0] if bad and i == 0 else keys[i][0])
            ms[i] = Flood(i, Values.reward(R[i]), table[i, :n_links[i]].tolist(), n_modules=3,
                          unit=False, **signing.for_episode(who, verifier, "run", 0, 0, i))
        return ms
    ms = flood(bad=False)
    drive(ms, random.Random(4))
    assert all(sorted(m.known) == [0, 1, 2] and m.forged == [] for m in ms.values())
    ms = flood(bad=True)
    for _ in range(4):  # by hand: the flood cannot end without module 0's record
        out = {i: m.take_outgoing() for i, m in ms.items()}
        for i, sent in out.items():
            for dst, fields in sent:
                ms[dst].accept(i, dict(fields))
        for m in ms.values():
            if m.ready():
                m.advance()
    assert 0 not in ms[1].known and (0, 0) in ms[1].forged
    assert 0 not in ms[2].known and ms[2].forged == []


def test_fixed_rounds_are_the_step_exchanges():
    lat, R, C, N_o = robot_counts(ARM, seed=5)
    table, n_links = exchange_table(lat.grid, lat.ox, lat.pos, LINK_NEIGHBOURS, False)
    ms = {i: Rounds(i, Values.reward(R[i]), table[i, :n_links[i]].tolist(), False,
                    n_modules=lat.n, fixed=2) for i in range(lat.n)}
    drive(ms, random.Random(3))
    from agreeswarm.rules.agreement import agreement_round
    x = R.reshape(-1, 1)
    for _ in range(2):
        x = agreement_round(x, table, n_links, LINK_NEIGHBOURS)
    assert [ms[i].result() [0].R for i in range(lat.n)] == x[:, 0].tolist()


def test_messages_outside_the_window_are_refused_and_copies_are_duplicates():
    lat, R, C, N_o = robot_counts(SHAPES["rectangle"], seed=2)
    ms = machines_for(lat, R, C, N_o, "rounds", LINK_NEIGHBOURS, False, False, 1e-6, 2000)
    m = ms[0]  # module 0's neighbours are 1 and 5
    (dst, fields), *_ = ms[1].take_outgoing()
    with pytest.raises(Refused, match="neither the current round"):
        m.accept(1, {**fields, "round": 3})
    with pytest.raises(Refused, match="not my partner"):
        m.accept(7, fields)
    with pytest.raises(Refused, match="counts where only a reward"):
        m.accept(1, {**fields, "rows": b"\x01", "vals": bytes(80)})
    assert m.accept(1, fields) is True
    assert m.accept(1, fields) is False  # a copy, sent again: a duplicate, not a bad one
    with pytest.raises(Refused, match="a second message"):
        m.accept(1, {**fields, "R": fields["R"] + 1.0})  # another message for its slot
