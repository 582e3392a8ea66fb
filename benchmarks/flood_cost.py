"""The flood's CPU a record, in one process: every module of a robot runs its end-of-episode
flood through a module node's own path, with no network, beside the cost of the check alone.

    python benchmarks/flood_cost.py [--modules 100 --shape 10x10] [--floods 3] [--pairs 3]
        [--build NAME=PYTHON ...] [--profile N]

Each module's ``Flood`` (signed, as in a closed swarm) is fed as a module node feeds it:
its round's fields encoded once (``bus.encode``, as ``outbox.Neighbours.send_round``),
each payload decoded and checked at its receiver (``bus.decode`` with the run and N, as
``Endpoint._decoded``), filed (``Inbox.file_agreement``), the round advanced once ready,
and at the end the weighted mean taken (``result``). Messages go first in, first out;
none is lost. The robot is the start rectangle (``--shape``), its counts T = 100 steps
of random (o, a) over 40 observations of 100 that the robot sees.

Printed, per build (``--build``, each the interpreter of a venv where that build is
installed; default this one), in turns (each turn starting with the next): the CPU-seconds
of the process (``time.process_time``) per record delivered (N (N - 1) a flood), and per
module per flood; beside it, one Ed25519 check of a record (``signing.Verifier.ok``) in
the same process. ``--profile N``: this build's cProfile, the top N functions by own time.
A report, not a test: it asserts nothing.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from collections import deque
from pathlib import Path
from types import SimpleNamespace

import numpy as np

HERE = str(Path(__file__).resolve().parent)
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(HERE)]
import cProfile  # noqa: E402 (the stdlib's, not benchmarks/profile.py)
import pstats  # noqa: E402
sys.path.insert(0, HERE)


def robot(w: int, h: int) -> list[list[int]]:
    """Face neighbours of each module of a w x h rectangle, ids row by row, ascending."""
    out = []
    for i in range(w * h):
        x, y = i % w, i // w
        out.append(sorted(j for j, ok in ((i - 1, x > 0), (i + 1, x < w - 1), (i - w, y > 0),
                                          (i + w, y < h - 1)) if ok))
    return out


def values(n: int, steps: int = 100, seen: int = 40, pool: int = 100, seed: int = 0) -> list:
    """Each module's counts: ``steps`` (o, a), o among ``seen`` of a ``pool`` that the
    robot sees."""
    from agreeswarm.rules.exchange import Values
    rng = np.random.default_rng(seed)
    common = rng.choice(256, pool, replace=False)
    out = []
    for _ in range(n):
        C = np.zeros((256, 9))
        obs = rng.choice(common, seen, replace=False)
        np.add.at(C, (rng.choice(obs, steps), rng.integers(0, 9, steps)), 1.0)
        out.append(Values.of_counts(float(rng.normal()), C, C.sum(axis=1)))
    return out


def setup(w: int, h: int):
    from agreeswarm.bus import signing
    links = robot(w, h)
    n = len(links)
    keys = [signing.new_key() for _ in range(n)]
    signers = [signing.Signer(k[0]) for k in keys]
    verifier = signing.Verifier([k[1] for k in keys])
    return links, signers, verifier, values(n)


class Timed:
    """A verifier whose checks' CPU is summed (``spent``, ns), to tell the check's share.
    (The CPU clock is a system call: ``clock_ns`` is what reading it costs, taken off.)"""

    def __init__(self, verifier):
        self.verifier, self.spent, self.checks = verifier, 0, 0
        t0 = time.process_time_ns()
        for _ in range(10000):
            time.process_time_ns()
        self.clock_ns = (time.process_time_ns() - t0) / 10000

    def ok(self, *args) -> bool:
        t0 = time.process_time_ns()
        good = self.verifier.ok(*args)
        self.spent += time.process_time_ns() - t0 - self.clock_ns
        self.checks += 1
        return good


def flood(links, signers, verifier, vals, e: int = 7):
    """One flood of every module, delivered first in first out; each module's result."""
    from agreeswarm.bus import decode, encode
    from agreeswarm.bus.signing import for_episode
    from agreeswarm.rules.schemes import scheme
    from agreeswarm.module_node.inbox import Exchanges, Inbox
    n, run, g, T = len(links), "0123456789abcdef", 0, 100
    sch = scheme("flood")
    cfg = SimpleNamespace(modules=n)
    key = (e, "end", T)
    plan = Exchanges(T, False, True, "relay", "flood")
    inboxes, floods = [], []
    queue: deque = deque()

    def send(i):
        ex = floods[i]
        payloads = {}
        for dst, fields in ex.take_outgoing():
            p = payloads.get(id(fields))
            if p is None:
                p = payloads[id(fields)] = encode("relay", run, src=i, e=e, g=g, **fields)
            queue.append((dst, i, p))

    for i in range(n):
        ex = sch.fam.protocol.begin(i, vals[i], links[i], sch, cfg,
                                    **for_episode(signers[i], verifier, run, g, e, i))
        inbox = Inbox(plan, e, g)
        inbox.begin(key, ex)
        inboxes.append(inbox)
        floods.append(ex)
    for i in range(n):
        send(i)
    while queue:
        dst, src, p = queue.popleft()
        ex = floods[dst]
        if ex.done:
            continue
        m = decode("relay", p, run, n, src)
        inboxes[dst].file_agreement("relay", key, src, m)
        while not ex.done and ex.ready():
            ex.advance()
            if not ex.done:
                send(dst)
    return [ex.result() for ex in floods]


def check_us(signers, verifier, vals, seconds: float = 0.5) -> float:
    """Microseconds one Ed25519 check of a record takes (Verifier.ok)."""
    v = vals[1]
    cells, tallies = v.tallies()
    w = 4.0
    sig = signers[1].sign("0123456789abcdef", 0, 7, 1, v.R, w, cells, tallies)
    args = (sig, "0123456789abcdef", 0, 7, 1, v.R, w, cells, tallies)
    assert verifier.ok(*args)
    k, t0 = 0, time.process_time()
    while time.process_time() - t0 < seconds:
        verifier.ok(*args)
        k += 1
    return 1e6 * (time.process_time() - t0) / k


def measure(w: int, h: int, floods: int, profile: int) -> dict:
    """This build's figures (run by each build's interpreter)."""
    links, signers, verifier, vals = setup(w, h)
    n = len(links)
    flood(links, signers, verifier, vals)  # warm: numba's caches, imports
    prof = cProfile.Profile() if profile else None
    timed = Timed(verifier)
    t0 = time.process_time()
    if prof:
        prof.enable()
    for k in range(floods):
        out = flood(links, signers, timed, vals, e=8 + k)
    if prof:
        prof.disable()
    cpu = (time.process_time() - t0 - 2e-9 * timed.clock_ns * timed.checks) / floods
    digest = float(sum(float(v.x.sum()) for v, _ in out))  # the same values in every build
    rounds = max(r for _, r in out)
    records = floods * n * (n - 1)
    res = {"record_us": 1e6 * cpu / (n * (n - 1)), "module_ms": 1e3 * cpu / n,
           "in_checks_us": 1e-3 * timed.spent / records, "checks": timed.checks / records,
           "besides_us": 1e6 * cpu / (n * (n - 1)) - 1e-3 * timed.spent / records,
           "check_us": check_us(signers, verifier, vals), "rounds": rounds,
           "digest": repr(digest)}
    if prof:
        import io
        s = io.StringIO()
        pstats.Stats(prof, stream=s).sort_stats("tottime").print_stats(profile)
        res["profile"] = s.getvalue()
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--modules", type=int, default=100)
    ap.add_argument("--shape", default="10x10")
    ap.add_argument("--floods", type=int, default=3, help="floods a turn (default 3)")
    ap.add_argument("--pairs", type=int, default=3, help="turns (default 3)")
    ap.add_argument("--build", action="append", default=[], help="NAME=PYTHON, once or more")
    ap.add_argument("--profile", type=int, default=0, help="cProfile's top N (this build)")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args()
    w, h = (int(x) for x in a.shape.split("x"))
    if w * h != a.modules:
        ap.error("--shape must hold --modules")
    if a.child:
        print(json.dumps(measure(w, h, a.floods, a.profile)))
        return
    if a.profile:
        r = measure(w, h, a.floods, a.profile)
        print(r.pop("profile"))
        print(json.dumps(r))
        return
    import harness
    builds = [b.split("=", 1) for b in a.build] or [["now", sys.executable]]
    report = harness.Report(f"flood of {a.modules} modules ({a.shape}), signed, {a.floods} "
                            f"floods a turn, {a.pairs} turns")
    first = {}
    for turn, order in harness.turns([b[0] for b in builds], a.pairs):
        got = {}
        for name in order:
            py = dict(builds)[name]
            out = subprocess.run([py, __file__, "--child", "--modules", str(a.modules),
                                  "--shape", a.shape, "--floods", str(a.floods)],
                                 capture_output=True, text=True, check=True)
            got[name] = json.loads(out.stdout.splitlines()[-1])
            first.setdefault(name, got[name])
        base = got[builds[0][0]]
        for name, _ in builds:
            r = got[name]
            report.add(name, "CPU us/record", r["record_us"], ".1f")
            report.add(name, "CPU ms/module-flood", r["module_ms"], ".2f")
            report.add(name, "its checks us/record", r["in_checks_us"], ".1f")
            report.add(name, "besides us/record", r["besides_us"], ".1f")
            report.add(name, "check us (alone)", r["check_us"], ".1f")
            report.add(name, "record/check", r["record_us"] / r["check_us"])
            report.add(name, f"/ {builds[0][0]}", r["record_us"] / base["record_us"], ".3f")
            report.add(name, f"besides / {builds[0][0]}", r["besides_us"] / base["besides_us"],
                       ".3f")
        print(f"turn {turn + 1}: " + ", ".join(
            f"{k} {got[k]['record_us']:.1f} us a record (check {got[k]['check_us']:.1f})"
            for k in order), flush=True)
    for name, r in first.items():
        print(f"{name}: rounds {r['rounds']}, digest {r['digest']}")
    report.end()


if __name__ == "__main__":
    main()
