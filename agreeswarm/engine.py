"""The in-process engine: a whole learning run in one process (``swarm sim``).

Reads top to bottom like the paper: ``run_episode`` is one episode of Alg. 1 for
every module at once, followed by the condition's exchange (Sect. 3, Alg. 2) and
the GAPS update. It calls the same rule functions as the world server and the
module nodes (lattice, gaps, agreement), compiled together by Numba. Random
numbers come from MODEL.md's numpy streams, drawn in blocks outside the compiled
code, so the swarm, drawing one at a time, gets the same numbers.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from . import streams
from .agreement import (
    SCHEMES,
    agree_rewards,
    agreement_round,
    exchange_table,
    matrix_power,
    round_matrix,
)
from .config import CONDITIONS, RunConfig
from .gaps import choose_action, gaps_update, init_theta, schedule
from .lattice import (N_ACT, N_OBS, arbitrate, grid_for, local_rewards, observe_all,
                      start_positions)

DGAPS, COMMON_REWARD, AGREE_REWARD_STEP, AGREE_REWARD, AGREE_ALL, CENTRALIZED = range(6)
STEP_EXCHANGES = 2  # agree-reward-step: averaging exchanges after every timestep
BLOCK = 64  # episodes of random numbers drawn per numpy call


@njit(cache=True)
def mean_of(values):
    """Plain mean, summed in id order (the world server uses this too)."""
    s = 0.0
    for i in range(values.shape[0]):
        s += values[i]
    return s / values.shape[0]


@njit(cache=True)
def sum_counts(C, N_o, rows, scale, out_C, out_N):
    """out = scale * sum over modules (in id order) of the counts, on ``rows`` only."""
    for o in rows:
        for a in range(C.shape[2]):
            s = 0.0
            for j in range(C.shape[0]):
                s += C[j, o, a]
            out_C[o, a] = s * scale
        s = 0.0
        for j in range(C.shape[0]):
            s += N_o[j, o]
        out_N[o] = s * scale


@njit(cache=True)
def mix_counts(P, C, N_o, seen_by, out_C, out_N):
    """out[i] = sum_j P[i, j] counts[j]: the result of the agreement rounds P stands for.

    ``seen_by[j]`` lists the rows module j observed; other rows of C[j] are zero.
    ``out`` must be zero on entry.
    """
    n = C.shape[0]
    for j in range(n):
        for o in seen_by[j]:
            for i in range(n):
                p = P[i, j]
                if p != 0.0:
                    for a in range(C.shape[2]):
                        out_C[i, o, a] += p * C[j, o, a]
                    out_N[i, o] += p * N_o[j, o]


@njit(cache=True)
def reset_robot(grid, ox, pos, start):
    """Put the robot back in its start configuration."""
    for i in range(pos.shape[0]):
        grid[pos[i, 0] + ox, pos[i, 1]] = 0
    pos[:] = start
    for i in range(pos.shape[0]):
        grid[pos[i, 0] + ox, pos[i, 1]] = i + 1


@njit(cache=True)
def policy_step(grid, ox, pos, theta, table, beta, u_t, order_t, obs, act, moved, pos_before):
    """One timestep of acting: observe, choose each action from the module's table
    ``theta[table[i]]`` with its draw ``u_t[i]``, arbitrate in ``order_t``.

    Writes the observations, actions, moves and the positions at the start of the step.
    """
    observe_all(grid, ox, pos, obs)
    for i in range(pos.shape[0]):
        act[i] = choose_action(theta[table[i], obs[i]], beta, u_t[i])
    pos_before[:] = pos
    arbitrate(grid, ox, pos, act, order_t, moved)


@njit(cache=True)
def run_episode(grid, ox, pos, start, theta, table, alpha, beta, u, order,
                C, N_o, C_agreed, N_agreed, cond, scheme, tol, max_rounds, central_sum,
                tr_pos, tr_obs, tr_act, tr_moved):
    """One episode from the start configuration, then the update of every theta.

    Returns (local rewards R^i, the R each module used, agreement rounds).
    """
    n, steps = pos.shape[0], u.shape[0]
    reset_robot(grid, ox, pos, start)
    seen = np.zeros(N_OBS, dtype=np.bool_)
    r_step = np.zeros((n, 1))

    for t in range(steps):
        policy_step(grid, ox, pos, theta, table, beta, u[t], order[t],
                    tr_obs[t], tr_act[t], tr_moved[t], tr_pos[t])
        for i in range(n):
            o, a = tr_obs[t, i], tr_act[t, i]
            C[i, o, a] += 1.0
            N_o[i, o] += 1.0
            seen[o] = True
        if cond == AGREE_REWARD_STEP:
            for i in range(n):
                # add this step's own displacement (an exact integer), as a module node does
                r_step[i, 0] += pos[i, 0] - tr_pos[t, i, 0]
            links, counts = exchange_table(grid, ox, pos, scheme)
            for _ in range(STEP_EXCHANGES):
                r_step = agreement_round(r_step, links, counts, scheme)

    local = local_rewards(pos, start)
    rows = np.nonzero(seen)[0]
    rounds = 0
    used = local.copy()

    if cond == CENTRALIZED:
        R = mean_of(local)
        used[:] = R
        scale = 1.0 if central_sum else 1.0 / n
        sum_counts(C, N_o, rows, scale, C_agreed[0], N_agreed[0])
        gaps_update(theta[0], C_agreed[0], N_agreed[0], R, alpha, beta)
    else:
        if cond == COMMON_REWARD:
            used[:] = mean_of(local)
        elif cond == AGREE_REWARD_STEP:
            used[:] = r_step[:, 0]
            rounds = STEP_EXCHANGES * steps
        elif cond == AGREE_REWARD or cond == AGREE_ALL:
            links, counts = exchange_table(grid, ox, pos, scheme)
            used, rounds = agree_rewards(local, links, counts, scheme, tol, max_rounds)
        if cond == AGREE_ALL:
            P = matrix_power(round_matrix(links, counts, scheme), rounds)
            seen_by = [np.nonzero(N_o[j])[0] for j in range(n)]
            mix_counts(P, C, N_o, seen_by, C_agreed, N_agreed)
            for i in range(n):
                gaps_update(theta[table[i]], C_agreed[i], N_agreed[i], used[i], alpha, beta)
        else:
            for i in range(n):
                gaps_update(theta[table[i]], C[i], N_o[i], used[i], alpha, beta)

    for o in rows:  # leave the count tables zero for the next episode
        C[:, o, :] = 0.0
        N_o[:, o] = 0.0
        C_agreed[:, o, :] = 0.0
        N_agreed[:, o] = 0.0
    return local, used, rounds


def module_theta(cfg: RunConfig, i: int) -> np.ndarray:
    """Module i's starting theta: its own stream, or the shared one (`centralized`,
    or --shared-init)."""
    if cfg.condition == "centralized" or cfg.shared_init:
        return init_theta(streams.shared(cfg.seed))
    return init_theta(streams.module_init(cfg.seed, i))


def initial_thetas(cfg: RunConfig) -> np.ndarray:
    """(tables, 256, 9): one shared table for `centralized`, else one per module."""
    if cfg.condition == "centralized":
        return module_theta(cfg, 0)[None].copy()
    return np.stack([module_theta(cfg, i) for i in range(cfg.modules)])


def rates(cfg: RunConfig, e: int) -> tuple[float, float]:
    """(alpha used in the update, beta) for episode e; agree-all scales alpha."""
    alpha = schedule(cfg.alpha_start, cfg.alpha_end, cfg.alpha_episodes, e)
    if cfg.condition == "agree-all":
        alpha *= cfg.alpha_scale
    return alpha, schedule(cfg.beta_start, cfg.beta_end, cfg.beta_episodes, e)


@dataclass
class EpisodeRecord:
    """What one episode produced; ``steps`` arrays are (T, N) (positions (T, N, 2))."""
    episode: int
    alpha: float
    beta: float
    local_rewards: np.ndarray
    rewards: np.ndarray
    rounds: int
    positions: np.ndarray
    observations: np.ndarray
    actions: np.ndarray
    orders: np.ndarray
    moved: np.ndarray
    final_positions: np.ndarray


@dataclass
class Engine:
    """A learning run held in memory; ``episodes()`` yields one EpisodeRecord each."""
    cfg: RunConfig
    theta: np.ndarray = field(init=False)

    def __post_init__(self):
        self.cfg = self.cfg.resolved()
        c = self.cfg
        self.start = start_positions(*c.shape)
        self.pos = self.start.copy()
        self.grid, self.ox = grid_for(self.start, c.steps)
        self.theta = initial_thetas(c)
        self.table = (np.zeros if c.condition == "centralized" else np.arange)(
            c.modules, dtype=np.int64)
        n = c.modules
        self.C = np.zeros((n, N_OBS, N_ACT))
        self.N_o = np.zeros((n, N_OBS))
        self.C_agreed = np.zeros((n, N_OBS, N_ACT))
        self.N_agreed = np.zeros((n, N_OBS))
        self.action_rngs = [streams.module_actions(c.seed, i) for i in range(n)]
        self.world_rng = streams.world(c.seed)
        self.cond = CONDITIONS.index(c.condition)
        self.scheme = SCHEMES.index(c.agreement)

    def episodes(self):
        c = self.cfg
        n, T = c.modules, c.steps
        tr_pos = np.empty((T, n, 2), dtype=np.int64)
        tr_obs = np.empty((T, n), dtype=np.int64)
        tr_act = np.empty((T, n), dtype=np.int64)
        tr_moved = np.empty((T, n), dtype=np.bool_)
        for e0 in range(0, c.episodes, BLOCK):
            b = min(BLOCK, c.episodes - e0)
            u = np.stack([r.random(b * T) for r in self.action_rngs], axis=1).reshape(b, T, n)
            orders = streams.orders(self.world_rng, n, b * T).reshape(b, T, n)
            for k in range(b):
                e = e0 + k
                alpha, beta = rates(c, e)
                local, used, rounds = run_episode(
                    self.grid, self.ox, self.pos, self.start, self.theta, self.table,
                    alpha, beta, u[k], orders[k], self.C, self.N_o, self.C_agreed,
                    self.N_agreed, self.cond, self.scheme, c.agree_tol, c.agree_max_rounds,
                    c.central_form == "sum", tr_pos, tr_obs, tr_act, tr_moved)
                # copies: the buffers are reused by the next episode
                yield EpisodeRecord(e, alpha, beta, local, used, int(rounds), tr_pos.copy(),
                                    tr_obs.copy(), tr_act.copy(), orders[k], tr_moved.copy(),
                                    self.pos.copy())

    def policies(self) -> np.ndarray:
        """(N, 256, 9), the shared table repeated for `centralized`."""
        return self.theta[self.table].copy()


def episodes_per_second(cfg: RunConfig, episodes: int = 2000) -> float:
    """Throughput of the compiled engine (used by the benchmark)."""
    eng = Engine(RunConfig(**{**cfg.to_dict(), "episodes": episodes}))
    t0 = time.perf_counter()
    for _ in eng.episodes():
        pass
    return episodes / (time.perf_counter() - t0)


