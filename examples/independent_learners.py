"""Independent Q-learners on the PettingZoo env, beside swarm sim's dgaps and agree-all.

    python examples/independent_learners.py [--episodes 3000] [--seed 0]

Each module is its own tabular Q-learner (Watkins' Q-learning, epsilon-greedy) over
its 8-bit local view: it knows nothing of the others, shares nothing, and learns
from its own reward, the env's default (its displacement in each step, summing to
R^i = x_T^i - x_0^i over an episode). That is an other learner than our GAPS
code, on the same world: the env calls the lattice's own rules and seeds its
world stream as swarm sim does. Written in plain numpy, all modules at once.
"""
import argparse

import numpy as np

from agreeswarm import RunConfig, simulate
from agreeswarm.engine.env import parallel_env

# the paper's Fig. 4a rates (MODEL.md), for the two GAPS runs compared with
FIG4A = dict(alpha_start=0.1, alpha_end=0.01, alpha_episodes=1500, beta_start=1.0,
             beta_end=3.0, beta_episodes=1500, alpha_scale=1.0)


class IndependentQ:
    """N tables Q_i(o, a), one per module, each updated from its own experience only."""

    def __init__(self, n: int, rng: np.random.Generator, lr: float = 0.1, gamma: float = 0.95):
        self.Q = np.zeros((n, 256, 9))
        self.rows = np.arange(n)
        self.rng, self.lr, self.gamma = rng, lr, gamma

    def act(self, obs: np.ndarray, epsilon: float) -> np.ndarray:
        """Greedy in Q_i(o_i, .) (ties broken at random), or uniform with prob. epsilon."""
        q = self.Q[self.rows, obs] + self.rng.random((len(obs), 9)) * 1e-9
        greedy = q.argmax(axis=1)
        explore = self.rng.random(len(obs)) < epsilon
        return np.where(explore, self.rng.integers(0, 9, len(obs)), greedy)

    def learn(self, obs, act, reward, next_obs, last: bool) -> None:
        """Q(o, a) += lr * (r + gamma * max_b Q(o', b) - Q(o, a)); no bootstrap at T."""
        future = 0.0 if last else self.gamma * self.Q[self.rows, next_obs].max(axis=1)
        q = self.Q[self.rows, obs, act]
        self.Q[self.rows, obs, act] = q + self.lr * (reward + future - q)


def train(episodes: int, seed: int, modules: int, reward: str = "step") -> np.ndarray:
    """Each episode's CoM displacement, mean of R^i."""
    env = parallel_env(modules=modules, reward=reward)
    agents = env.possible_agents
    learner = IndependentQ(len(agents), np.random.default_rng([seed, 4]))
    com = np.empty(episodes)
    for e in range(episodes):
        obs_d, _ = env.reset(seed=seed) if e == 0 else env.reset()  # the world stream goes on
        obs = np.fromiter(obs_d.values(), np.int64, len(agents))
        epsilon = max(0.02, 0.3 * (1 - e / (0.8 * episodes)))  # decays over 80% of the run
        total = 0.0
        while env.agents:
            act = learner.act(obs, epsilon)
            obs_d, rew_d, _, trunc, _ = env.step(dict(zip(agents, act.tolist())))
            nxt = np.fromiter(obs_d.values(), np.int64, len(agents))
            r = np.fromiter(rew_d.values(), float, len(agents))
            learner.learn(obs, act, r, nxt, last=trunc[agents[0]])
            obs, total = nxt, total + r.mean()
        com[e] = total
    return com


def final(values: np.ndarray) -> float:
    """The mean of the last 10% of the episodes."""
    return float(np.mean(values[-max(1, len(values) // 10):]))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--episodes", type=int, default=3000, help="episodes of each learner")
    p.add_argument("--seed", type=int, default=0, help="run seed S (the world stream [S, 1])")
    p.add_argument("--modules", type=int, default=15, help="15 (5x3, T=50) or 20 (5x4, T=100)")
    p.add_argument("--reward", choices=("step", "end"), default="step",
                   help="the env's reward: each step's displacement (default), or R^i at T only "
                        "(what GAPS learns from)")
    args = p.parse_args()
    if args.episodes < 10:
        p.error("--episodes must be at least 10")
    print(f"independent Q-learners, {args.modules} modules, {args.episodes} episodes, "
          f"seed {args.seed}, reward {args.reward}")
    print("episodes      mean CoM displacement")
    com = train(args.episodes, args.seed, args.modules, args.reward)
    for e0 in range(0, args.episodes, 100):
        block = com[e0:e0 + 100]
        print(f"{e0:5d}-{e0 + len(block) - 1:<5d}  {block.mean():+.3f}")
    finals = {"independent Q": final(com)}
    for condition in ("dgaps", "agree-all"):
        run = simulate(RunConfig(modules=args.modules, condition=condition,
                                 episodes=args.episodes, seed=args.seed, **FIG4A))
        finals[condition] = final(run.curve["com_displacement"])
    print(f"\nfinal CoM displacement (mean of the last {max(1, args.episodes // 10)} "
          f"episodes), same robot and seed; GAPS runs with the Fig. 4a rates:")
    print("  ".join(f"{name}: {v:+.3f}" for name, v in finals.items()))


if __name__ == "__main__":
    main()
