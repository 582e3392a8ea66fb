"""Steps per second of the PettingZoo env (agreeswarm/env.py) beside the compiled engine's.

    python benchmarks/env_speed.py [--steps 50000] [--modules 15]

The env's actions are random, drawn beforehand with numpy so that only ``step``
(and ``reset`` every T steps) is timed. The engine's figure is ``swarm sim``'s
dgaps throughput (``engine.episodes_per_second``) times T: each of its steps also
chooses every action and counts it, and each episode ends with the GAPS update,
so the ratio is an upper bound of what the env's Python layer costs. Each figure is
the best of ``--repeat`` runs, the one least disturbed by other work on the machine.
"""
import argparse
import time

import numpy as np

from agreeswarm import RunConfig
from agreeswarm.engine import episodes_per_second
from agreeswarm.env import parallel_env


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
    p.add_argument("--repeat", type=int, default=3, help="runs of each; the best counts")
    args = p.parse_args()
    env_rate = max(env_steps_per_second(args.modules, args.steps) for _ in range(args.repeat))
    cfg = RunConfig(modules=args.modules, condition="dgaps", seed=1, alpha_start=0.1,
                    alpha_end=0.01, alpha_episodes=1500, beta_episodes=1500, alpha_scale=1.0)
    T = cfg.resolved().steps
    episodes_per_second(cfg, 2)  # warm up
    engine_rate = T * max(episodes_per_second(cfg, args.episodes) for _ in range(args.repeat))
    print(f"{args.modules} modules, T = {T}, one core, best of {args.repeat}")
    print(f"env    (PettingZoo step, random actions): {env_rate:10,.0f} steps/s "
          f"{1e6 / env_rate:7.2f} us/step")
    print(f"engine (swarm sim, dgaps, learning):      {engine_rate:10,.0f} steps/s "
          f"{1e6 / engine_rate:7.2f} us/step")
    print(f"env overhead: {engine_rate / env_rate:.1f}x the engine's time per step")


if __name__ == "__main__":
    main()
