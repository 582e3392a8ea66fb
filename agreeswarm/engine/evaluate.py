"""Test episodes of learned policies: gait or stuck, and the Fig. 3a agreement effect.

``swarm eval RUN_DIR`` (``cli/evaluate.py``) and ``swarm reproduce`` (Fig. 3b, Table 1)
both use this code.

A test episode (defaults; all are options):
- starts from the run's start configuration and lasts ``3 T`` steps;
- every module samples its actions from its learned Boltzmann policy at the run's
  final beta (the beta of its last learning episode), learning nothing;
- draws its numbers from MODEL.md's test stream ``[S, 3, k]`` for test ``k``: per
  step, ``permutation(N)`` (the arbitration order) and then ``random(N)`` (one
  number for each module's action, module i takes the i-th);
- is **stuck** (a non-gait local optimum) when the centre of mass advances less
  than 1 cell over its last ``T`` steps; otherwise it is a **gait**.

The compiled rollout takes its steps with the engine's own ``policy_step``
(observe, choose, arbitrate).

Fig. 3a: after ``T`` steps of a test episode (the length of a learning episode),
the local rewards ``R^i = x_T^i - x_0^i`` of that configuration are averaged by
``neighbour-average`` agreement run to convergence (MODEL.md's rule, the same
``agree_rewards`` as the learners); the report sets that agreed value beside the
true mean reward.
"""
from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from numba import njit

from ..rules import streams
from ..rules.agreement import LINK_NEIGHBOURS, agree_rewards, exchange_table
from ..rules.config import RunConfig
from .criterion import CRITERION, DEFAULT_MIN_ADVANCE, DEFAULT_TESTS, TEST_LENGTH_FACTOR
from .engine import policy_step
from ..rules.gaps import rates
from ..rules.lattice import grid_for, local_rewards, reset, start_positions
from ..rules.state import Draws, Learners, Robot, Trace


@njit(cache=True)
def rollout(robot, learners, beta, draws, trace):
    """One test episode of ``draws.u.shape[0]`` steps from the start, no learning.

    Writes the positions at the start of every step and at the end (``trace.pos``
    has steps + 1 rows), and each step's observations, actions and moves.
    """
    steps = draws.u.shape[0]
    reset(robot.grid, robot.ox, robot.pos, robot.start)
    for t in range(steps):
        policy_step(robot, learners, beta, draws.u[t], draws.order[t], trace, t)
    trace.pos[steps] = robot.pos


def episode_draws(seed: int, k: int, n: int, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """(u (steps, N), orders (steps, N)) of test episode k: per step permutation(N),
    then random(N), from stream [S, 3, k]. The two draws interleave within a step,
    so they are taken step by step."""
    rng = streams.test_episode(seed, k)
    u = np.empty((steps, n))
    order = np.empty((steps, n), dtype=np.int64)
    for t in range(steps):
        order[t] = rng.permutation(n)
        u[t] = rng.random(n)
    return u, order


@dataclass
class EvalEpisode:
    """One test episode: ``positions`` (L + 1, N, 2); the others (L, N)."""
    k: int
    positions: np.ndarray
    observations: np.ndarray
    actions: np.ndarray
    orders: np.ndarray
    moved: np.ndarray

    @property
    def com(self) -> np.ndarray:
        """Centre-of-mass displacement at every time 0..L."""
        x = self.positions[:, :, 0].astype(float)
        return x.mean(axis=1) - x[0].mean()


def run_test_episode(theta: np.ndarray, cfg: RunConfig, k: int, length: int | None = None,
                     beta: float | None = None) -> EvalEpisode:
    """Test episode k of the policies ``theta`` (N, 256, 9) of the run ``cfg``."""
    cfg = cfg.resolved()
    n, T = cfg.modules, cfg.steps
    L = TEST_LENGTH_FACTOR * T if length is None else int(length)
    b = final_beta(cfg) if beta is None else float(beta)
    theta = np.ascontiguousarray(theta, dtype=float)
    if theta.shape != (n, 256, 9):
        raise ValueError(f"policies have shape {theta.shape}, expected ({n}, 256, 9)")
    start = start_positions(*cfg.shape)
    grid, ox = grid_for(start, L)
    robot = Robot(grid=grid, ox=ox, pos=start.copy(), start=start, phys=cfg.physics())
    u, order = episode_draws(cfg.seed, k, n, L)
    trace = Trace.empty(L, n, extra_row=True)
    rollout(robot, Learners.of(theta, np.arange(n, dtype=np.int64)), b, Draws(u, order), trace)
    return EvalEpisode(k, trace.pos, trace.obs, trace.act, order, trace.moved)


def final_beta(cfg: RunConfig) -> float:
    """The beta of the run's last learning episode."""
    return rates(cfg, cfg.episodes - 1)[1]


def classify(com: np.ndarray, window: int, min_advance: float = DEFAULT_MIN_ADVANCE) -> bool:
    """True (stuck) when the CoM advanced less than ``min_advance`` over the last ``window``
    steps of the trajectory ``com`` (times 0..L)."""
    window = min(int(window), len(com) - 1)
    return bool(com[-1] - com[-1 - window] < min_advance)


def agreed_reward(positions: np.ndarray, rewards: np.ndarray, tol: float = 1e-6,
                  max_rounds: int = 2000) -> tuple[float, int]:
    """(value, rounds): neighbour-average agreement on ``rewards`` to convergence on the
    configuration ``positions``; the value is the mean of the agreed estimates."""
    pos = np.ascontiguousarray(positions, dtype=np.int64)
    grid, ox = grid_for(pos, 0)
    links, counts = exchange_table(grid, ox, pos, LINK_NEIGHBOURS, False)
    agreed, rounds = agree_rewards(np.asarray(rewards, dtype=float), links, counts,
                                   LINK_NEIGHBOURS, tol, max_rounds)
    return float(np.mean(agreed)), int(rounds)


def mean_face_neighbours(positions: np.ndarray) -> np.ndarray:
    """Mean number of face neighbours per module, for each configuration in (L, N, 2)."""
    p = np.asarray(positions)
    d = np.abs(p[:, :, None, :] - p[:, None, :, :]).sum(axis=-1)
    return (d == 1).sum(axis=(1, 2)) / p.shape[1]


@dataclass
class EvalResult:
    k: int
    stuck: bool
    com_final: float  # CoM displacement after the whole test
    advance_last_window: float  # CoM advance over the last `window` steps
    reward_T: float  # true mean of R^i = x_T^i - x_0^i after T steps (Fig. 3a)
    agreed_T: float  # what neighbour-average agreement converges to on that configuration
    agreement_rounds_T: int
    neighbours_T: float  # mean face neighbours per module at T (2E / N: the Fig. 3a bound)
    min_reward_T: float  # the least R^i at T (the bound holds when none is negative)
    neighbours_last_window: float  # mean face neighbours per module over the last window
    width_final: int  # x-extent of the final configuration (cells)
    height_final: int


def evaluate_policies(theta: np.ndarray, cfg: RunConfig, tests: int = DEFAULT_TESTS,
                      length: int | None = None, window: int | None = None,
                      min_advance: float = DEFAULT_MIN_ADVANCE,
                      beta: float | None = None) -> dict:
    """Run ``tests`` test episodes (k = 0..tests-1) and classify each; a JSON-able dict."""
    cfg = cfg.resolved()
    T = cfg.steps
    L = TEST_LENGTH_FACTOR * T if length is None else int(length)
    W = T if window is None else int(window)
    b = final_beta(cfg) if beta is None else float(beta)
    tT = min(T, L)
    results = []
    for k in range(tests):
        ep = run_test_episode(theta, cfg, k, L, b)
        com = ep.com
        stuck = classify(com, W, min_advance)
        w = min(W, L)
        R = local_rewards(ep.positions[tT], ep.positions[0])
        agreed, rounds = agreed_reward(ep.positions[tT], R, cfg.agree_tol, cfg.agree_max_rounds)
        last = ep.positions[-1]
        results.append(EvalResult(
            k=k, stuck=stuck, com_final=float(com[-1]),
            advance_last_window=float(com[-1] - com[-1 - w]),
            reward_T=float(R.mean()), agreed_T=agreed, agreement_rounds_T=rounds,
            neighbours_T=float(mean_face_neighbours(ep.positions[tT:tT + 1])[0]),
            min_reward_T=float(R.min()),
            neighbours_last_window=float(mean_face_neighbours(ep.positions[-1 - w:]).mean()),
            width_final=int(np.ptp(last[:, 0]) + 1), height_final=int(last[:, 1].max() + 1)))
    n_stuck = sum(r.stuck for r in results)
    return {
        "condition": cfg.condition, "agreement": cfg.agreement, "modules": cfg.modules,
        "steps": T, "seed": cfg.seed, "episodes_learned": cfg.episodes,
        "tests": tests, "length": L, "window": W, "min_advance": min_advance, "beta": b,
        "stuck": n_stuck, "gaits": tests - n_stuck,
        "mean_com_final": float(np.mean([r.com_final for r in results])) if results else None,
        "criterion": CRITERION,
        "per_test": [asdict(r) for r in results],
    }


def load_policies(run_dir: str | Path) -> tuple[RunConfig, np.ndarray]:
    """(config, theta (N, 256, 9)) of a finished run folder."""
    d = Path(run_dir)
    if not (d / "config.json").exists() or not (d / "policies.npz").exists():
        raise FileNotFoundError(f"{d} is not a finished run folder (needs config.json and "
                                f"policies.npz)")
    conf = json.loads((d / "config.json").read_text())
    fields = set(RunConfig.__dataclass_fields__)
    cfg = RunConfig.from_dict({k: v for k, v in conf.items() if k in fields}, str(d))
    with np.load(d / "policies.npz") as z:
        theta = z["theta"]
    return cfg.resolved(), theta


def evaluate_run(run_dir: str | Path, **options) -> dict:
    cfg, theta = load_policies(run_dir)
    res = evaluate_policies(theta, cfg, **options)
    res["run"] = str(run_dir)
    return res


def summary_lines(res: dict) -> list[str]:
    lines = [f"{res['run']}: {res['condition']} ({res['agreement']}), {res['modules']} modules, "
             f"T={res['steps']}, seed {res['seed']}, {res['episodes_learned']} episodes learned",
             f"{res['tests']} test episodes of {res['length']} steps at beta {res['beta']:.3g}: "
             f"{res['stuck']} stuck, {res['gaits']} gaits "
             f"(stuck = CoM advance < {res['min_advance']:g} over the last {res['window']} "
             f"steps)",
             "  test  result  CoM(end)  advance(last window)  R(T)  agreed R(T)"]
    for r in res["per_test"]:
        lines.append(f"  {r['k']:4d}  {'stuck' if r['stuck'] else 'gait ':6s}  "
                     f"{r['com_final']:8.2f}  {r['advance_last_window']:20.2f}  "
                     f"{r['reward_T']:4.2f}  {r['agreed_T']:11.2f}")
    return lines
