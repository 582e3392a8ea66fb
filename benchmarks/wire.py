"""What agreement costs on the wire, encoding by encoding: the bytes an episode's agreement
messages take as the swarm sends them (protocol 6), as protocol 5 sent them, and with
the paper's and the issue's ideas for fewer bytes, each measured on real messages.

    python benchmarks/wire.py [--episodes 20] [--modules 15] [--schemes flood]
                              [--pairs 1]

For each of ``--episodes`` episodes of a ``swarm sim`` run (default: the default run,
agree-all, 15 modules, a closed swarm), the episode's agreement is driven in process,
module by module, through exchange.Flood or exchange.Rounds on the episode's final
configuration and counts, and every message is encoded as it would travel. The arms
are the ``--schemes`` (a comma list), measured in ``--pairs`` turns that rotate which
goes first (``benchmarks/harness.py``). Printed, with the loop's time before and after
as every benchmark prints it: each turn's bytes, then for each scheme and variant its
bytes per episode and its ratio to protocol 6's, median [min, max] over the turns.

Variants (flood: records; neighbour-average: rounds):
- ``protocol 6``: what the swarm sends (a record's counts as tallies: each (o, a)
  counted, uint16, and its count, as wide as the largest needs: a byte when T < 256);
- ``uint32 tallies``: the same, each count in four bytes;
- ``protocol 5``: what it sent before (each seen row's N_o and nine C, float64);
- ``+ zlib 1`` / ``+ zlib 6``: protocol 6's payloads through zlib (a standard lossless
  compressor), at levels 1 and 6;
- neighbour-average only: ``changed entries``: each message carries only the values
  that differ, bit for bit, from the sender's message of the round before (a bit per
  entry says which), the receiver keeping the rest: theta stays bit for bit.
A report, not a test: it asserts nothing. Bytes are counts, not times: they are the same
in every turn (the run is seeded), and no loop of this script is timed.
"""
from __future__ import annotations

import argparse
import sys
import zlib
from pathlib import Path

import msgpack
import numpy as np

from agreeswarm.bus import signing
from agreeswarm.rules.agreement import LINK_NEIGHBOURS, exchange_table
from agreeswarm.bus import encode
from agreeswarm.rules.config import RunConfig
from agreeswarm.engine.engine import Engine
from agreeswarm.rules.exchange import Flood, Rounds, Values
from agreeswarm.rules.tallies import tally_values
from agreeswarm.rules.lattice import Lattice

sys.path.insert(0, str(Path(__file__).resolve().parent))
import harness  # noqa: E402

SCHEMES = ("flood", "neighbour-average")
SHAPES = {15: (5, 3), 20: (5, 4), 40: (8, 5), 100: (10, 10)}
RUN = "0123456789abcdef"


def episode_values(cfg: RunConfig, ep) -> tuple[list[Values], np.ndarray, np.ndarray]:
    """Each module's own ⟨R, C, N_o⟩ of an episode, and the exchange table at its end."""
    n = cfg.modules
    C = np.zeros((n, 256, 9))
    for t in range(cfg.steps):
        for i in range(n):
            C[i, ep.observations[t, i], ep.actions[t, i]] += 1.0
    vals = [Values.of_counts(float(ep.local_rewards[i]), C[i], C[i].sum(axis=1))
            for i in range(n)]
    lat = Lattice(ep.final_positions, 1)
    table, counts = exchange_table(lat.grid, lat.ox, lat.pos, LINK_NEIGHBOURS, False)
    return vals, table, counts


def drive(machines) -> list[tuple[int, int, dict]]:
    """Run an exchange to its end, round by round; every message (src, dst, fields)."""
    sent = []
    while not all(m.done for m in machines.values()):
        out = {i: m.take_outgoing() for i, m in machines.items() if not m.done}
        for i, msgs in out.items():
            for dst, fields in msgs:
                sent.append((i, dst, dict(fields)))
                machines[dst].accept(i, dict(fields))
        for m in machines.values():
            if not m.done and m.ready():
                m.advance()
    return sent


def flood_bytes(vals, table, counts, n, keys, verifier) -> dict[str, int]:
    ms = {i: Flood(i, vals[i], table[i, :counts[i]].tolist(), n_modules=n, unit=False,
                   **signing.for_episode(signing.Signer(keys[i][0]), verifier, RUN, 0, 0, i))
          for i in range(n)}
    out = dict.fromkeys(["protocol 6", "uint32 tallies", "protocol 5", "+ zlib 1",
                         "+ zlib 6"], 0)
    for i, dst, f in drive(ms):
        p = encode("relay", RUN, src=i, e=0, g=0, **f)
        out["protocol 6"] += len(p)
        out["+ zlib 1"] += len(zlib.compress(p, 1))
        out["+ zlib 6"] += len(zlib.compress(p, 6))
        wide = [tally_values(c, t).astype("<u4").tobytes()
                for c, t in zip(f["cells"], f["tallies"])]
        out["uint32 tallies"] += len(encode("relay", RUN, src=i, e=0, g=0,
                                            **{**f, "tallies": wide}))
        rows = [vals[k].wire() for k in f["ids"]]  # protocol 5: rows and float64 vals
        old = [6, RUN, i, 0, 0, f["round"], f["complete"], f["have"], f["ids"], f["Rs"],
               f["ws"], [r for r, _ in rows], [v for _, v in rows], f["sigs"]]
        out["protocol 5"] += len(msgpack.packb(old, use_bin_type=True))
    return out


def _bin(n: int) -> int:
    """msgpack's header of a bin of n bytes."""
    return 2 if n <= 0xFF else 3 if n <= 0xFFFF else 5


def rounds_bytes(vals, table, counts, n, cfg) -> dict[str, int]:
    ms = {i: Rounds(i, vals[i], table[i, :counts[i]].tolist(), False, n_modules=n,
                    tol=cfg.agree_tol, max_rounds=cfg.agree_max_rounds) for i in range(n)}
    out = dict.fromkeys(["protocol 6", "+ zlib 1", "+ zlib 6", "changed entries"], 0)
    last: dict[int, np.ndarray] = {}  # each sender's vals of the round before
    seen_round: dict[int, int] = {}
    for i, dst, f in drive(ms):
        p = encode("agree", RUN, src=i, e=0, g=0, stage="end", t=cfg.steps, **f)
        out["protocol 6"] += len(p)
        out["+ zlib 1"] += len(zlib.compress(p, 1))
        out["+ zlib 6"] += len(zlib.compress(p, 6))
        table_now = np.zeros((256, 10))
        rows = np.frombuffer(f["rows"], np.uint8)
        table_now[rows] = np.frombuffer(f["vals"], "<f8").reshape(-1, 10)
        before = last.get(i)
        if before is None:
            changed = table_now != 0
        else:
            changed = table_now.view(np.uint64) != before.view(np.uint64)
        if seen_round.get(i) != f["round"]:  # the same payload goes to every neighbour
            seen_round[i] = f["round"]
            last[i] = table_now
        k = int(changed.sum())
        mask = (changed.any(axis=1).sum() * 10 + 7) // 8  # a bit per entry of rows changed
        out["changed entries"] += len(p) - len(f["vals"]) - _bin(len(f["vals"])) + \
            _bin(8 * k) + 8 * k + _bin(mask) + mask
    return out


def episode_bytes(cfg: RunConfig, scheme: str) -> dict[str, int]:
    """Each variant's bytes over every episode of ``cfg``'s run, agreed by ``scheme``."""
    n = cfg.modules
    keys = [signing.new_key() for _ in range(n)]
    verifier = signing.Verifier([pub for _, pub in keys])
    totals: dict[str, int] = {}
    for ep in Engine(cfg).episodes():
        vals, table, counts = episode_values(cfg, ep)
        got = flood_bytes(vals, table, counts, n, keys, verifier) if scheme == "flood" \
            else rounds_bytes(vals, table, counts, n, cfg)
        for k, v in got.items():
            totals[k] = totals.get(k, 0) + v
    return totals


def schemes(text: str) -> list[str]:
    """argparse's type for --schemes: a comma list of SCHEMES."""
    got = text.split(",")
    wrong = [s for s in got if s not in SCHEMES]
    if wrong:
        raise argparse.ArgumentTypeError(f"not a scheme: {wrong} (one of {', '.join(SCHEMES)})")
    return got


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--modules", type=int, choices=sorted(SHAPES), default=15)
    p.add_argument("--schemes", type=schemes, default=["flood"],
                   help=f"a comma list of {', '.join(SCHEMES)} (default flood)")
    p.add_argument("--pairs", type=int, default=1, help="turns (default 1: bytes do not drift)")
    a = p.parse_args()
    cfgs = {s: RunConfig(modules=a.modules, shape=SHAPES[a.modules],
                         steps=50 if a.modules == 15 else 100, episodes=a.episodes,
                         agreement=s).resolved() for s in a.schemes}
    T = cfgs[a.schemes[0]].steps
    report = harness.Report(f"agree-all, {a.modules} modules, T = {T}, {a.episodes} episodes "
                            f"of swarm sim's run, {a.pairs} turns: the agreement's bytes per "
                            "episode")
    for turn, order in harness.turns(a.schemes, a.pairs):
        for scheme in order:
            totals = episode_bytes(cfgs[scheme], scheme)
            base = totals["protocol 6"]
            for k, v in totals.items():
                report.add(f"{scheme}: {k}", "B an episode", v / a.episodes, ",.0f")
                report.add(f"{scheme}: {k}", "x protocol 6", v / base, ".3f")
            print(f"turn {turn + 1}, {scheme}: {base / a.episodes:,.0f} B an episode "
                  "(protocol 6)", flush=True)
    report.end()


if __name__ == "__main__":
    main()
