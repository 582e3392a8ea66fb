"""The engine's speed with ``--tensorboard`` beside its speed without, side by side.

    python benchmarks/tensorboard_cost.py [--episodes 3000] [--pairs 5]
    python benchmarks/tensorboard_cost.py --parts [--pairs 5]

Each turn runs ``simulate()`` (the path of ``swarm sim``, with an output folder) once
without event files and once with them (images every 100 episodes), in alternating
order, for dgaps (the fastest condition: the largest share for the writes) and
agree-all with flood. Printed: episodes per second of each, and per condition the
median and range over the turns of the speed with event files as a fraction of the
speed without.

``--parts`` times the writer's parts instead, in turns: a block of 64 scalar events by
the compiled encoder (``tblog.encode_scalars``) against the same 64 events through
tensorboardX's protocol buffers and its record framing, and one image (an end
configuration, PNG through tensorboardX). A report, not a test: it asserts nothing.
"""
from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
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


def per_call(f, seconds: float = 0.3) -> float:
    """Seconds per call of ``f``, over about ``seconds``."""
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        f()
        n += 1
    return (time.perf_counter() - t0) / n


def parts(pairs: int) -> None:
    import struct
    import numpy as np
    from tensorboardX.proto import event_pb2, summary_pb2
    from tensorboardX.record_writer import masked_crc32c
    from agreeswarm.lattice import start_positions
    from agreeswarm.tblog import TAGS, EventWriter, encode_scalars
    cols = [np.random.default_rng(k).normal(size=64) for k in range(len(TAGS))]
    steps = np.arange(1000, 1064)

    def ours():
        encode_scalars(TAGS, steps, 1.8e9, cols)

    def protobuf():
        for b, step in enumerate(steps):
            data = event_pb2.Event(wall_time=1.8e9, step=int(step), summary=summary_pb2.Summary(
                value=[summary_pb2.Summary.Value(tag=t, simple_value=float(c[b]))
                       for t, c in zip(TAGS, cols)])).SerializeToString()
            head = struct.pack("<Q", len(data))
            record = head + struct.pack("<I", masked_crc32c(head)) + data + \
                struct.pack("<I", masked_crc32c(data))
        return record
    with tempfile.TemporaryDirectory() as d:
        w = EventWriter(Path(d), TAGS)
        pos = start_positions(5, 3)
        ours()  # compiled before the turns
        got = {"ours": [], "protobuf": [], "image": []}
        print(f"20M-iteration Python loop {python_loop_s():.2f} s", flush=True)
        for turn in range(pairs):
            for name, f in ((("ours", ours), ("protobuf", protobuf)) if turn % 2 == 0 else
                            (("protobuf", protobuf), ("ours", ours))):
                got[name].append(per_call(f) / 64 * 1e6)
            got["image"].append(per_call(lambda: w.image(0, pos)) * 1e6)
            print(f"turn {turn + 1}: a scalar event {got['ours'][-1]:.2f} us compiled, "
                  f"{got['protobuf'][-1]:.2f} us through protobuf; an image "
                  f"{got['image'][-1]:.0f} us", flush=True)
        w.close()
    ratio = [p / o for p, o in zip(got["protobuf"], got["ours"])]

    def m(v, fmt=".2f"):
        return f"{statistics.median(v):{fmt}} [{min(v):{fmt}}, {max(v):{fmt}}]"
    print(f"\nmedian [range] over {pairs} turns (loop now {python_loop_s():.2f} s): a scalar "
          f"event {m(got['ours'])} us compiled, {m(got['protobuf'])} us through protobuf "
          f"({m(ratio, '.1f')} times as long); an image {m(got['image'], '.0f')} us")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--episodes", type=int, default=3000)
    p.add_argument("--pairs", type=int, default=5)
    p.add_argument("--parts", action="store_true", help="time the writer's parts instead")
    a = p.parse_args()
    if a.parts:
        parts(a.pairs)
        return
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
