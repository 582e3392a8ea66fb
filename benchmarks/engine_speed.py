"""Episodes per second of the in-process engine, on one core, for every condition.

    python benchmarks/engine_speed.py [--episodes 3000] [--modules 15]

The goal is at least 1,000 episodes per second for 15 modules, T = 50.
The first call of each condition compiles (or loads Numba's cache) and is not timed.
"""
import argparse
import time

import numpy as np

from agreeswarm import RunConfig
from agreeswarm import CONDITIONS
from agreeswarm.engine import Engine


def measure(cfg: RunConfig) -> tuple[float, float, float]:
    """(episodes/s, mean agreement rounds, mean CoM displacement)."""
    for _ in Engine(RunConfig(**{**cfg.to_dict(), "episodes": 2})).episodes():
        pass  # warm up: load the compiled code
    eng = Engine(cfg)
    rounds, com = [], []
    t0 = time.perf_counter()
    for rec in eng.episodes():
        rounds.append(rec.rounds)
        com.append(rec.local_rewards.mean())
    dt = time.perf_counter() - t0
    return cfg.episodes / dt, float(np.mean(rounds)), float(np.mean(com))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--episodes", type=int, default=3000)
    p.add_argument("--modules", type=int, default=15)
    p.add_argument("--agreement", default="neighbour-average")
    args = p.parse_args()
    print(f"{args.modules} modules, {args.episodes} episodes per condition, one core, "
          f"Fig. 4 rates (alpha 0.1->0.01, beta 1->3 over 1,500 episodes), {args.agreement}")
    print(f"{'condition':<18} {'episodes/s':>10} {'us/module-step':>15} {'rounds':>7} {'CoM':>6}")
    for cond in CONDITIONS:
        cfg = RunConfig(modules=args.modules, episodes=args.episodes, condition=cond,
                        agreement=args.agreement, alpha_start=0.1, alpha_end=0.01,
                        alpha_episodes=1500, beta_episodes=1500, alpha_scale=1.0, seed=1)
        eps, rounds, com = measure(cfg)
        steps = cfg.resolved().steps
        print(f"{cond:<18} {eps:10.0f} {1e6 / (eps * steps * args.modules):15.3f} "
              f"{rounds:7.0f} {com:6.2f}", flush=True)


if __name__ == "__main__":
    main()
