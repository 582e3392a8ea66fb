"""What checkpoints cost a long ``swarm sim``: the same run with and without them.

    python benchmarks/checkpoint_cost.py [--episodes 20000] [--pairs 5] [--every 2000]

Each pair runs the run twice in this process, in turn: with a checkpoint every
``--every`` episodes (the default of ``swarm sim``), and with checkpoints only at the
end (``--checkpoint-every 0``). It prints each pair's wall times, the median
overhead, and the checkpoint's size and the time one save takes. The goal
is an overhead under 2%.
"""
import argparse
import statistics
import tempfile
import time
from pathlib import Path

from agreeswarm import RunConfig, checkpoint
from agreeswarm.engine import Engine
from agreeswarm.sim import CHECKPOINT_EVERY, simulate


def timed(cfg: RunConfig, out: Path, every: int) -> float:
    t0 = time.perf_counter()
    simulate(cfg, out, force=True, checkpoint_every=every)
    return time.perf_counter() - t0


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--episodes", type=int, default=20000)
    p.add_argument("--pairs", type=int, default=5)
    p.add_argument("--every", type=int, default=CHECKPOINT_EVERY)
    p.add_argument("--condition", default="agree-all")
    args = p.parse_args()
    cfg = RunConfig(episodes=args.episodes, condition=args.condition)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run"
        simulate(RunConfig(episodes=20, condition=args.condition), out, force=True)  # compile
        print(f"{args.condition}, {args.episodes} episodes, checkpoint every {args.every} "
              f"vs only at the end; {args.pairs} pairs")
        ratios = []
        for k in range(args.pairs):
            a = timed(cfg, out, args.every)
            b = timed(cfg, out, 0)
            ratios.append(a / b)
            print(f"pair {k + 1}: {a:7.2f} s with, {b:7.2f} s without  ({(a / b - 1) * 100:+.2f}%)",
                  flush=True)
        size = (out / checkpoint.NAME).stat().st_size
        eng = Engine(RunConfig(episodes=1, condition=args.condition).resolved())
        state, arrays = eng.snapshot()
        saves = []
        for _ in range(20):
            t0 = time.perf_counter()
            checkpoint.Checkpoint(0, cfg.resolved().to_dict(), {"engine": state}, arrays).save(
                Path(tmp) / checkpoint.NAME)
            saves.append(time.perf_counter() - t0)
    saves_per_run = args.episodes // args.every if args.every else 0
    print(f"median overhead {(statistics.median(ratios) - 1) * 100:+.2f}% "
          f"(min {(min(ratios) - 1) * 100:+.2f}%, max {(max(ratios) - 1) * 100:+.2f}%)")
    print(f"checkpoint {size / 1e6:.2f} MB; one save {statistics.median(saves) * 1e3:.1f} ms "
          f"(median of 20), {saves_per_run} saves a run")


if __name__ == "__main__":
    main()
