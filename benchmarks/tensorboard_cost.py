"""The engine's speed with ``--tensorboard`` beside its speed without, side by side.

    python benchmarks/tensorboard_cost.py [--episodes 3000] [--pairs 5]

Each turn runs ``simulate()`` (the path of ``swarm sim``, with an output folder) once
without event files and once with them (images every 100 episodes), in alternating
order, for dgaps (the fastest condition: the largest share for the writes) and
agree-all with flood. Printed: episodes per second of each, and per condition the
median and range over the turns of the speed with event files as a fraction of the
speed without. A report, not a test: it asserts nothing.
"""
from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from floors import python_loop_s  # noqa: E402

from agreeswarm import RunConfig, simulate  # noqa: E402

CONDITIONS = (("dgaps", "neighbour-average"), ("agree-all", "flood"))


def speed(cfg: RunConfig, tensorboard: int | None) -> float:
    with tempfile.TemporaryDirectory() as d:
        s = simulate(cfg, Path(d) / "run", tensorboard=tensorboard, plot=False).summary
    return cfg.episodes / s["wall_time_s"]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--episodes", type=int, default=3000)
    p.add_argument("--pairs", type=int, default=5)
    a = p.parse_args()
    print(f"15 modules, T = 50, {a.episodes} episodes a run; 20M-iteration Python loop "
          f"{python_loop_s():.2f} s", flush=True)
    cfgs = [RunConfig(condition=c, agreement=s, episodes=a.episodes, seed=1)
            for c, s in CONDITIONS]
    for cfg in cfgs:  # compiled once before the turns
        speed(RunConfig(condition=cfg.condition, agreement=cfg.agreement, episodes=64), 100)
    ratios: dict[str, list[float]] = {c.condition: [] for c in cfgs}
    for turn in range(a.pairs):
        for cfg in cfgs:
            order = (None, 100) if turn % 2 == 0 else (100, None)
            got = {tb: speed(cfg, tb) for tb in order}
            ratios[cfg.condition].append(got[100] / got[None])
            print(f"turn {turn + 1}: {cfg.condition:9s} without {got[None]:7.0f} ep/s, with "
                  f"{got[100]:7.0f} ep/s: {got[100] / got[None]:.3f}", flush=True)
    print(f"\nwith event files / without, median [range] over {a.pairs} turns "
          f"(loop now {python_loop_s():.2f} s):")
    for name, r in ratios.items():
        print(f"  {name:9s} {statistics.median(r):.3f} [{min(r):.3f}, {max(r):.3f}]")


if __name__ == "__main__":
    main()
