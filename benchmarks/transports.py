"""QUIC against TCP on a clean loopback: `swarm run`'s defaults, fewer episodes, in turns.

    python benchmarks/transports.py [--episodes 30] [--pairs 4] [--baseline BUILD]
                                    [-- OPTION ...]

Each turn runs `swarm run --transport tcp` and `swarm run --transport quic` once (the
defaults: 15 modules, agree-all with flood, T = 50, a closed swarm, on 127.0.0.1), each
turn starting with the other transport (``harness.turns``). Per run: the mean step, the
agreement round and the end phase (ms), the episode (the run's wall time over its
episodes) and what was sent again; per turn, QUIC's step and episode as a ratio to
TCP's of the same turn. With ``--baseline BUILD`` (a commit, an interpreter or a
checkout: ``harness.BUILD_HELP``), each turn also runs QUIC of that build: its step and
episode over TCP's, and this build's QUIC over it (``quic / baseline``). Every figure
is the median [min, max] over the turns, with a 20-million-iteration Python loop's
time before and after. Options after ``--`` go to
both runs (``-- --modules 6 --shape 3x2``). A report, not a test: it asserts nothing.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import harness  # noqa: E402


def resent(s: dict) -> int:
    r = s["recovered"]
    return sum(sum(r[w]["resent"].values()) for w in ("world", "modules"))


def run(build: harness.Build, transport: str, episodes: int, extra: list[str]) -> dict:
    with harness.Swarm(build, ["--episodes", str(episodes), "--transport", transport,
                               *extra]) as sw:
        s = sw.summary()
    s["episode_ms"] = 1e3 * s["wall_time_s"] / s["episodes"]
    return s


def main() -> None:
    p = argparse.ArgumentParser(description="swarm run over QUIC against TCP on a clean "
                                            "loopback, in turns")
    p.add_argument("--episodes", type=int, default=30)
    p.add_argument("--pairs", type=int, default=4, help="turns of both transports")
    p.add_argument("--baseline", type=harness.build_spec, metavar="BUILD",
                   help="QUIC of this build too, in each turn; " + harness.BUILD_HELP)
    p.add_argument("extra", nargs="*", help="after --: options for both runs")
    a = p.parse_args()
    this = harness.Build("this", sys.executable)
    builds = {"tcp": (this, "tcp"), "quic": (this, "quic")}  # arm -> (build, transport)
    if a.baseline:
        builds["baseline quic"] = (harness.build("baseline", a.baseline), "quic")
    arms = list(builds)
    report = harness.Report(f"swarm run's defaults, {a.episodes} episodes "
                            f"{' '.join(a.extra)}; {a.pairs} turns of {', '.join(arms)}")
    for turn, order in harness.turns(arms, a.pairs):
        got = {t: run(*builds[t], a.episodes, a.extra) for t in order}
        for t in arms:
            s = got[t]
            for column, key, fmt in (("step ms", "mean_step_ms", ".2f"),
                                     ("round ms", "mean_round_ms", ".2f"),
                                     ("end ms", "mean_end_ms", ".1f"),
                                     ("episode ms", "episode_ms", ".1f")):
                report.add(t, column, s.get(key) or float("nan"), fmt)
            report.add(t, "resent", resent(s), ".0f")
        q, c = got["quic"], got["tcp"]
        for t in arms[1:]:
            report.add(t, "step / tcp", got[t]["mean_step_ms"] / c["mean_step_ms"], ".3f")
            report.add(t, "episode / tcp", got[t]["episode_ms"] / c["episode_ms"], ".3f")
        if a.baseline:
            report.add("quic", "quic / baseline", q["episode_ms"] /
                       got["baseline quic"]["episode_ms"], ".3f")
        step, ep = q["mean_step_ms"] / c["mean_step_ms"], q["episode_ms"] / c["episode_ms"]
        print(f"turn {turn + 1} ({' then '.join(order)}): step tcp {c['mean_step_ms']:.2f} ms, "
              f"quic {q['mean_step_ms']:.2f} ms ({step:.3f}x); episode tcp "
              f"{c['episode_ms']:.1f} ms, quic {q['episode_ms']:.1f} ms ({ep:.3f}x)",
              flush=True)
    report.end()


if __name__ == "__main__":
    main()
