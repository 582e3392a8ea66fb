"""The engine's speed with ``--tensorboard`` beside its speed without, side by side.

    python benchmarks/tensorboard_cost.py [--episodes 3000] [--pairs 5]
    python benchmarks/tensorboard_cost.py --parts [--pairs 5]

Each turn runs ``simulate()`` (the path of ``swarm sim``, with an output folder) once
without event files and once with them (images every 100 episodes), each turn starting
with the other (``benchmarks/harness.py``), for dgaps (the fastest condition: the
largest share for the writes) and agree-all with flood. Printed: episodes per second of
each, and per condition the median [min, max] over the turns of both speeds and of the
speed with event files as a fraction of the speed without.

``--parts`` times the writer's parts instead, in turns: a block of 64 scalar events by
the compiled encoder (``tblog.encode_scalars``) against the same 64 events through
tensorboardX's protocol buffers and its record framing, and one image (an end
configuration, PNG through tensorboardX). Either way a 20-million-iteration Python
loop's time is printed before and after. A report, not a test: it asserts nothing.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

from agreeswarm import RunConfig, simulate

sys.path.insert(0, str(Path(__file__).resolve().parent))
import harness  # noqa: E402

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
    from agreeswarm.rules.lattice import start_positions
    from agreeswarm.files.tblog import TAGS, EventWriter, encode_scalars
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
        arms = {"compiled": lambda: per_call(ours) / 64,  # seconds an event, or an image
                "protobuf": lambda: per_call(protobuf) / 64,
                "image": lambda: per_call(lambda: w.image(0, pos))}
        report = harness.Report(f"the event writer's parts, {pairs} turns")
        for turn, order in harness.turns(list(arms), pairs):
            us = {name: 1e6 * arms[name]() for name in order}
            report.add("a scalar event, compiled", "us", us["compiled"])
            report.add("a scalar event, through protobuf", "us", us["protobuf"])
            report.add("a scalar event, through protobuf", "times as long",
                       us["protobuf"] / us["compiled"], ".1f")
            report.add("an image", "us", us["image"], ".0f")
            print(f"turn {turn + 1}: a scalar event {us['compiled']:.2f} us compiled, "
                  f"{us['protobuf']:.2f} us through protobuf; an image "
                  f"{us['image']:.0f} us", flush=True)
        w.close()
    report.end()


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--episodes", type=int, default=3000)
    p.add_argument("--pairs", type=int, default=5)
    p.add_argument("--parts", action="store_true", help="time the writer's parts instead")
    a = p.parse_args()
    if a.parts:
        parts(a.pairs)
        return
    cfgs = [RunConfig(condition=c, agreement=s, episodes=a.episodes, seed=1)
            for c, s in CONDITIONS]
    for cfg in cfgs:  # compiled once before the turns
        speed(RunConfig(condition=cfg.condition, agreement=cfg.agreement, episodes=64), 100)
    report = harness.Report(f"15 modules, T = 50, {a.episodes} episodes a run, {a.pairs} turns")
    for turn, order in harness.turns((None, 100), a.pairs):
        for cfg in cfgs:
            got = {tb: speed(cfg, tb) for tb in order}
            report.add(cfg.condition, "without ep/s", got[None], ".0f")
            report.add(cfg.condition, "with ep/s", got[100], ".0f")
            report.add(cfg.condition, "with / without", got[100] / got[None], ".3f")
            print(f"turn {turn + 1}: {cfg.condition:9s} without {got[None]:7.0f} ep/s, with "
                  f"{got[100]:7.0f} ep/s: {got[100] / got[None]:.3f}", flush=True)
    report.end()


if __name__ == "__main__":
    main()
