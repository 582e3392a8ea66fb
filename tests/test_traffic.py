"""The engine's count of the wire (agreeswarm/engine/traffic.py): each kind's size is msgpack's
for the payload ``encode`` makes, and a flood's relays are those exchange.Flood sends.
(tests/test_swarm_equivalence.py holds the whole prediction against real swarms.)"""
import random

import numpy as np
import pytest

from agreeswarm.engine import traffic as T
from agreeswarm.rules.agreement import LINK_NEIGHBOURS, exchange_table
from agreeswarm.bus import encode
from agreeswarm.rules.exchange import Flood, Values
from agreeswarm.rules.lattice import Lattice

RUN = "0123456789abcdef"
rng = random.Random(5)


def ints(k, low=0, high=300):
    return [rng.randint(low, high) for _ in range(k)]


@pytest.mark.parametrize("e", [0, 5, 127, 128, 255, 256, 70000])
def test_each_kind_is_the_size_encode_makes(e):
    for _ in range(20):
        t, o, i, a, r = rng.randint(0, 200), rng.randint(0, 255), rng.randint(0, 150), \
            rng.randint(0, 8), rng.randint(1, 600)
        dx = rng.choice([-1, 0, 1])
        links = np.array(ints(rng.randint(0, 8), -1, 150), np.int64)
        assert T.obs_size(e, t, o, dx, links, len(links)) == len(encode(
            "obs", RUN, e=e, g=0, t=t, o=o, dx=dx, missed=False, links=links.tolist()))
        for mean in (None, 0.5):
            assert T.end_size(e, dx, mean is not None, links, len(links)) == len(encode(
                "end", RUN, e=e, g=0, R=1.5, mean=mean, dx=dx, missed=False,
                links=links.tolist()))
        assert T.act_size(i, e, t, a) == len(encode("act", RUN, src=i, e=e, g=0, t=t, a=a))
        assert T.ended_size(i, e) == len(encode("ended", RUN, src=i, e=e, g=0))
        assert T.done_size(i, e, r) == len(encode("done", RUN, src=i, e=e, g=0, R=0.25,
                                                  rounds=r))
        rows, quiet = rng.randint(0, 40), rng.randint(0, 20)
        for step in (True, False):
            assert T.agree_size(i, e, step, t, r, a % 8, rows, quiet) == len(encode(
                "agree", RUN, src=i, e=e, g=0, stage="step" if step else "end", t=t, round=r,
                phase=a % 8, R=0.5, rows=bytes(rows), vals=bytes(80 * rows),
                quiet=bytes(quiet)))
        cells, width = rng.randint(0, 90), rng.choice([1, 2, 4])
        assert T.counts_size(i, e, cells, width) == len(encode(
            "counts", RUN, src=i, e=e, g=0, cells=bytes(2 * cells),
            tallies=bytes(width * cells)))
        degree = rng.randint(0, 8)
        assert T.consensus_size(i, e, degree) == len(encode(
            "consensus", RUN, src=i, e=e, g=0, degree=degree, theta=bytes(8 * 256 * 9)))
        ids = sorted(rng.sample(range(150), rng.randint(0, 40)))
        cs = {j: (rng.randint(0, 90), rng.choice([1, 2, 4])) for j in ids}
        for signed in (True, False):
            got = T.relay_size(i, e, r, 150, len(ids)) + sum(
                T.record_size(j, *cs[j], signed) for j in ids)
            assert got == len(encode(
                "relay", RUN, src=i, e=e, g=0, round=r, complete=False, have=bytes(19),
                ids=ids, Rs=[1.0] * len(ids), ws=[2.0] * len(ids),
                cells=[bytes(2 * cs[j][0]) for j in ids],
                tallies=[bytes(cs[j][0] * cs[j][1]) for j in ids],
                sigs=[bytes(64 if signed else 0)] * len(ids)))


def test_a_floods_relays_are_those_the_modules_send():
    """A robot of 12 modules, each with counts: the relays exchange.Flood's machines send
    (count and bytes, through encode), and each module's rounds, are the prediction's."""
    cells = [(0, 0), (1, 0), (2, 0), (3, 0), (4, 0), (4, 1), (4, 2), (5, 2), (6, 2), (2, 1),
             (2, 2), (2, 3)]
    lat = Lattice(np.array(cells, np.int64), 2)
    n = len(cells)
    table, counts = exchange_table(lat.grid, lat.ox, lat.pos, LINK_NEIGHBOURS, False)
    C = np.zeros((n, 256, 9))
    for i in range(n):
        for _ in range(1 + i % 5):
            C[i, rng.randint(0, 255), rng.randint(0, 8)] += 1.0
    ms = {i: Flood(i, Values.of_counts(0.5, C[i], C[i].sum(axis=1)),
                   table[i, :counts[i]].tolist(), n_modules=n, unit=False) for i in range(n)}
    sent = size = 0
    while not all(m.done for m in ms.values()):
        out = {i: m.take_outgoing() for i, m in ms.items() if not m.done}
        for i, msgs in out.items():
            for dst, fields in msgs:
                sent += 1
                size += len(encode("relay", RUN, src=i, e=3, g=0, **fields))
                ms[dst].accept(i, dict(fields))
        for m in ms.values():
            if not m.done and m.ready():
                m.advance()
    out = np.zeros((len(T.KINDS), 2), np.int64)
    rounds = np.zeros(n, np.int64)
    T.flood(3, table, counts, np.count_nonzero(C.reshape(n, -1), axis=1).astype(np.int64),
            np.ones(n, np.int64), False, out, rounds)
    assert tuple(out[T.RELAY]) == (sent, size)
    assert rounds.tolist() == [ms[i].result()[1] for i in range(n)]
