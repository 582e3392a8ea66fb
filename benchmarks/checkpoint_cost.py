"""What checkpoints cost a long ``swarm sim``: the same run with and without them.

    python benchmarks/checkpoint_cost.py [--episodes 20000] [--pairs 5] [--every 2000]

Each turn runs the run twice in this process: with a checkpoint every ``--every``
episodes (the default of ``swarm sim``), and with checkpoints only at the end
(``--checkpoint-every 0``), each turn starting with the other (``benchmarks/harness.py``).
It prints each turn's wall times, their median [min, max] and the overhead's, the
checkpoint's size and the time one save takes, with a 20-million-iteration Python
loop's time before and after. The goal is an overhead under 2%.
"""
import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

from agreeswarm import RunConfig
from agreeswarm.files import checkpoint
from agreeswarm.engine.engine import Engine
from agreeswarm.engine.sim import CHECKPOINT_EVERY, simulate

sys.path.insert(0, str(Path(__file__).resolve().parent))
import harness  # noqa: E402


def timed(cfg: RunConfig, out: Path, every: int) -> float:
    t0 = time.perf_counter()
    simulate(cfg, out, force=True, checkpoint_every=every)
    return time.perf_counter() - t0


def one_save(cfg: RunConfig, where: Path) -> float:
    """The median of 20 saves of a checkpoint of ``cfg``'s engine, in seconds."""
    state, arrays = Engine(RunConfig(episodes=1, condition=cfg.condition).resolved()).snapshot()
    saves = []
    for _ in range(20):
        t0 = time.perf_counter()
        checkpoint.Checkpoint(0, cfg.resolved().to_dict(), {"engine": state}, arrays).save(
            where)
        saves.append(time.perf_counter() - t0)
    return statistics.median(saves)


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
        report = harness.Report(f"{args.condition}, {args.episodes} episodes, checkpoint every "
                                f"{args.every} vs only at the end; {args.pairs} turns")
        for turn, order in harness.turns([("with", args.every), ("without", 0)], args.pairs):
            wall = {name: timed(cfg, out, every) for name, every in order}
            a = report.add("checkpoints", "with s", wall["with"])
            b = report.add("checkpoints", "without s", wall["without"])
            report.add("checkpoints", "overhead %", (a / b - 1) * 100, "+.2f")
            print(f"turn {turn + 1}: {a:7.2f} s with, {b:7.2f} s without  "
                  f"({(a / b - 1) * 100:+.2f}%)", flush=True)
        size = (out / checkpoint.NAME).stat().st_size
        save = one_save(cfg, Path(tmp) / checkpoint.NAME)
    report.end()
    saves_per_run = args.episodes // args.every if args.every else 0
    print(f"checkpoint {size / 1e6:.2f} MB; one save {save * 1e3:.1f} ms "
          f"(median of 20), {saves_per_run} saves a run")


if __name__ == "__main__":
    main()
