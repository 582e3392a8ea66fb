"""Steps per second of the PettingZoo env (agreeswarm/engine/env.py) beside the compiled engine's.

    python benchmarks/env_speed.py [--steps 50000] [--modules 15] [--pairs 3]

The env's actions are random, drawn beforehand with numpy so that only ``step``
(and ``reset`` every T steps) is timed. The engine's figure is ``swarm sim``'s
dgaps throughput (``engine.episodes_per_second``) times T: each of its steps also
chooses every action and counts it, and each episode ends with the GAPS update,
so the ratio is an upper bound of what the env's Python layer costs. The two run in
``--pairs`` turns, each turn starting with the other (``benchmarks/harness.py``).
Printed: each figure's median [min, max] over the turns, with a 20-million-iteration
Python loop's time before and after, and then the best of the turns (the run least
disturbed by other work on the machine) and their ratio.
"""
import argparse
import sys
import time
from pathlib import Path

import numpy as np

from agreeswarm import RunConfig
from agreeswarm.engine.engine import episodes_per_second
from agreeswarm.engine.env import parallel_env

sys.path.insert(0, str(Path(__file__).resolve().parent))
import harness  # noqa: E402

ENV = "env    (PettingZoo step, random actions)"
ENGINE = "engine (swarm sim, dgaps, learning)"


def env_steps_per_second(modules: int, steps: int, seed: int = 0) -> float:
    """Random actions through ``step``, ``reset()`` at every truncation."""
    env = parallel_env(modules=modules)
    agents = env.possible_agents
    actions = np.random.default_rng(seed).integers(0, 9, (steps, modules)).tolist()
    env.reset(seed=seed)
    env.step(dict(zip(agents, actions[0])))  # warm up: load the compiled step
    env.reset(seed=seed)
    t0 = time.perf_counter()
    for row in actions:
        if not env.agents:
            env.reset()
        env.step(dict(zip(agents, row)))
    return steps / (time.perf_counter() - t0)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--steps", type=int, default=50_000, help="env steps to time")
    p.add_argument("--episodes", type=int, default=2000, help="engine episodes to time")
    p.add_argument("--modules", type=int, default=15, help="15 (5x3, T=50) or 20 (5x4, T=100)")
    p.add_argument("--pairs", "--repeat", dest="pairs", type=int, default=3,
                   help="turns of the two (--repeat: the same)")
    args = p.parse_args()
    cfg = RunConfig(modules=args.modules, condition="dgaps", seed=1, alpha_start=0.1,
                    alpha_end=0.01, alpha_episodes=1500, beta_episodes=1500, alpha_scale=1.0)
    T = cfg.resolved().steps
    episodes_per_second(cfg, 2)  # warm up
    arms = {ENV: lambda: env_steps_per_second(args.modules, args.steps),
            ENGINE: lambda: T * episodes_per_second(cfg, args.episodes)}
    report = harness.Report(f"{args.modules} modules, T = {T}, one core, {args.pairs} turns")
    best = dict.fromkeys(arms, 0.0)
    for _, order in harness.turns(list(arms), args.pairs):
        rate = {arm: arms[arm]() for arm in order}
        for arm in arms:
            report.add(arm, "steps/s", rate[arm], ",.0f")
            report.add(arm, "us/step", 1e6 / rate[arm])
            best[arm] = max(best[arm], rate[arm])
        report.add("env overhead", "x the engine's time", rate[ENGINE] / rate[ENV], ".1f")
    report.end()
    print(f"\nbest of {args.pairs}:")
    for arm in arms:
        print(f"{arm + ':':42s}{best[arm]:10,.0f} steps/s {1e6 / best[arm]:7.2f} us/step")
    print(f"env overhead: {best[ENGINE] / best[ENV]:.1f}x the engine's time per step")


if __name__ == "__main__":
    main()
