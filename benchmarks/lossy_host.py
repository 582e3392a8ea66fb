"""A swarm on one host that drops a share of every packet it sends, by transport, in turns.

    python benchmarks/lossy_host.py [--arms quic:0,quic:3,quic:10,tcp:0,tcp:3,quic:3:2]
                                    [--episodes 10] [--pairs 3] [-- OPTION ...]

An arm is TRANSPORT:LOSS[:COPIES]. Each run is `swarm run --transport TRANSPORT
--copies COPIES` (6 modules, 3x2, T = 20, agree-all with flood, a closed swarm) in a
network namespace of its own (tests/netbed.py; root) whose output chain drops LOSS% of
every packet, loopback included: any message, or its answer, may be lost. Each turn
runs every arm once, each turn starting with the next arm (``harness.turns``). Per run:
the mean step, round and end (ms), the episode (wall time over episodes), what was sent
again; per turn, each arm's step and episode as a ratio to the loss-free arm of its
transport (COPIES 1) in the same turn, and a ``:2`` arm's to its ``:1`` twin. Every
figure is the median [min, max] over the turns, with a 20-million-iteration Python
loop's time before and after. Options after ``--`` go to every run. A report, not a
test: it asserts nothing.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests"))
sys.path.insert(0, str(HERE))
import harness  # noqa: E402
from netbed import NetBed, nft  # noqa: E402

RUN = ["--modules", "6", "--shape", "3x2", "--steps", "20", "--condition", "agree-all",
       "--agreement", "flood", "--seed", "1"]


def arm(text: str) -> tuple[str, int, int]:
    transport, loss, *copies = text.split(":")
    return transport, int(loss), int(copies[0]) if copies else 1


def name(a: tuple[str, int, int]) -> str:
    return f"{a[0]} {a[1]}%" + (f" x{a[2]}" if a[2] > 1 else "")


def drop_everything(ns: str, percent: int) -> None:
    """Drop ``percent`` of every packet namespace ``ns`` sends, on loopback too."""
    nft(ns, "add table inet lossy",
        "add chain inet lossy out { type filter hook output priority 0; }",
        f"add rule inet lossy out numgen random mod 100 < {percent} drop")


def run(a: tuple[str, int, int], episodes: int, extra: list[str]) -> dict:
    transport, loss, copies = a
    with NetBed(0) as bed, tempfile.TemporaryDirectory() as tmp:
        if loss:
            drop_everything(bed.router, loss)
        out = Path(tmp) / "run"
        p = bed.start(bed.router, [sys.executable, "-m", "agreeswarm.cli", "run", *RUN,
                                   "--episodes", str(episodes), "--quiet", "--out", str(out),
                                   "--listen", "tcp/127.0.0.1:7447", "--name", "lossy",
                                   "--checkpoint-every", "0", "--transport", transport,
                                   "--copies", str(copies), *extra],
                      stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                      text=True)
        _, err = p.communicate(timeout=3600)
        if p.returncode:
            sys.exit(f"{name(a)} failed:\n{err[-2000:]}")
        s = json.loads((out / "summary.json").read_text())
    s["episode_ms"] = 1e3 * s["wall_time_s"] / s["episodes"]
    r = s["recovered"]
    s["resent"] = sum(sum(r[w]["resent"].values()) for w in ("world", "modules"))
    return s


def main() -> None:
    p = argparse.ArgumentParser(description="a swarm on a host that drops a share of every "
                                            "packet, by transport, in turns")
    p.add_argument("--arms", default="quic:0,quic:3,quic:10,tcp:0,tcp:3,quic:3:2",
                   help="TRANSPORT:LOSS[:COPIES], comma-separated")
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--pairs", type=int, default=3, help="turns of every arm")
    p.add_argument("extra", nargs="*", help="after --: options for every run")
    a = p.parse_args()
    arms = [arm(x) for x in a.arms.split(",")]
    report = harness.Report(f"6 modules, T = 20, {a.episodes} episodes, on a host dropping "
                            f"a share of every packet; {a.pairs} turns of every arm")
    for turn, order in harness.turns(arms, a.pairs):
        got = {}
        for x in order:
            s = got[x] = run(x, a.episodes, a.extra)
            print(f"turn {turn + 1} {name(x)}: step {s['mean_step_ms']:.2f} ms, round "
                  f"{s.get('mean_round_ms') or 0:.2f} ms, end {s['mean_end_ms']:.1f} ms, "
                  f"episode {s['episode_ms']:.1f} ms, resent {s['resent']}, replays "
                  f"{len(s['replays'])}", flush=True)
        for x, s in got.items():
            row = name(x)
            for column, key, fmt in (("step ms", "mean_step_ms", ".2f"),
                                     ("round ms", "mean_round_ms", ".2f"),
                                     ("end ms", "mean_end_ms", ".1f"),
                                     ("episode ms", "episode_ms", ".1f"),
                                     ("resent", "resent", ".0f")):
                report.add(row, column, s.get(key) or 0.0, fmt)
            for label, base in (("/loss-free", (x[0], 0, 1)), ("/x1", (x[0], x[1], 1))):
                if base != x and base in got and (label == "/loss-free" or x[2] > 1):
                    b = got[base]
                    report.add(row, f"step {label}", s["mean_step_ms"] / b["mean_step_ms"])
                    report.add(row, f"episode {label}", s["episode_ms"] / b["episode_ms"])
    report.end()


if __name__ == "__main__":
    main()
