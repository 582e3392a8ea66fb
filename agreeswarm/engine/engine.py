"""The in-process engine: a whole learning run in one process (``swarm sim``).

Reads top to bottom like the paper: ``run_episode`` is one episode of Alg. 1 for
every module at once, then ``end_of_episode``: the condition's exchange (Sect. 3,
Alg. 2), the GAPS update and (average-theta) the consensus step on theta. It calls
the same rule functions as the world server and the module nodes (lattice, gaps,
agreement), compiled together by Numba, and it branches only on the condition's and
the scheme's records (``state.Rules``). Random numbers come from MODEL.md's numpy
streams, drawn in blocks outside the compiled code, so the swarm, drawing one at a
time, gets the same numbers; ``run_block`` runs a block of episodes in one call, so
Python is visited once per block, not per episode.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from ..rules import streams
from ..rules.agreement import (FLOOD, MAX_LINKS, agree_end, average_thetas, central_counts,
                               exchange_table_into, mean_of, round_into)
from ..rules.conditions import condition
from ..rules.config import RunConfig
from ..rules.gaps import cached_action, gaps_update, initial_thetas, rates
from ..rules.lattice import (N_ACT, N_OBS, arbitrate_into, grid_for, local_rewards, observe_all,
                             reset, start_positions)
from ..rules.schemes import scheme
from ..rules.state import (C_AGREED, C_CENTRAL, C_OWN, HANDLES, R_AGREED, R_MEAN, R_RUNNING, Counts,
                           Draws, Learners, Results, Robot, Rules, Scratch, Trace, inlined_leaf,
                           leaf)

BLOCK = 64  # episodes of random numbers drawn per numpy call


@njit(cache=True)
def scratch_for(n):
    """lattice.arbitrate_into's scratch for n modules."""
    return Scratch(np.empty(2 * n, np.int64), np.empty(n, np.bool_), np.empty((n, 2), np.int64),
                   np.empty(n, np.bool_), np.empty((n, 2), np.int64))


@njit(cache=True)
def policy_step(robot, learners, beta, u_t, order_t, trace, t):
    """One timestep of acting: observe, choose each action from the module's table
    with its draw ``u_t[i]``, arbitrate in ``order_t``. Writes row t of ``trace``
    (the positions at the start of the step)."""
    policy_step_into(robot, learners, beta, u_t, order_t, trace, t,
                     scratch_for(robot.pos.shape[0]))


@inlined_leaf
def policy_step_into(robot, learners, beta, u_t, order_t, trace, t, scratch):
    """policy_step with arbitrate's scratch (lattice.arbitrate_into), allocated once an
    episode: the engine's steps run without reference counts."""
    obs, act = trace.obs[t], trace.act[t]
    observe_all(robot.grid, robot.ox, robot.pos, robot.phys, obs)
    theta, table, pi, known = learners
    for i in range(robot.pos.shape[0]):
        act[i] = cached_action(theta, pi, known, beta, table[i], obs[i], u_t[i])
        trace.pos[t, i, 0], trace.pos[t, i, 1] = robot.pos[i, 0], robot.pos[i, 1]
    w = scratch
    arbitrate_into(robot.grid, robot.ox, robot.pos, act, order_t, trace.moved[t], robot.phys,
                   w.work, w.go, w.to, w.clash, w.start)


@njit(cache=True)
def run_episode(robot, learners, counts, rules, draws, alpha, beta, trace):
    """One episode from the start configuration, then the update of every theta.

    Returns (local rewards R^i, the R each module used, agreement rounds).
    """
    n, steps = robot.pos.shape[0], draws.u.shape[0]
    reset(robot.grid, robot.ox, robot.pos, robot.start)
    seen = np.zeros(N_OBS, dtype=np.bool_)
    running = np.zeros((n, 1))  # agree-reward-step's estimates, and room for its rounds
    links = (np.empty((n, MAX_LINKS), np.int64), np.empty(n, np.int64), np.empty((n, 1)),
             np.empty((n, 1)))  # the step exchanges' table, counts and rounds' buffers
    steps_into(robot, learners, counts, rules, draws, beta, trace, seen, running, links,
               scratch_for(n))
    local = local_rewards(robot.pos, robot.start)
    rows = np.nonzero(seen)[0]
    used, rounds = end_of_episode(robot, learners, counts, rules, local, running[:, 0], rows,
                                  alpha, beta)
    rounds += rules.step_exchanges * steps
    clear_rows(counts, learners, rows)
    return local, used, rounds


@leaf
def steps_into(robot, learners, counts, rules, draws, beta, trace, seen, running, links,
               scratch):
    """run_episode's T steps: act, count, and run the step exchanges if any."""
    n = robot.pos.shape[0]
    table, n_links, after, spare = links
    for t in range(draws.u.shape[0]):
        policy_step_into(robot, learners, beta, draws.u[t], draws.order[t], trace, t, scratch)
        for i in range(n):
            o, a = trace.obs[t, i], trace.act[t, i]
            counts.C[i, o, a] += 1.0
            counts.N_o[i, o] += 1.0
            seen[o] = True
        if rules.step_exchanges > 0:
            for i in range(n):
                # this step's own displacement (an exact integer), as a module node adds it
                running[i, 0] += robot.pos[i, 0] - trace.pos[t, i, 0]
            exchange_table_into(robot.grid, robot.ox, robot.pos, rules.links,
                                robot.phys.connectivity == 8, table, n_links)
            for _ in range(rules.step_exchanges):
                round_into(running, table, n_links, rules.links, after, spare)
                for i in range(n):
                    running[i, 0] = after[i, 0]


@njit(cache=True)
def clear_rows(counts, learners, rows):
    """Leave the own count tables zero, and the policy cache empty, for the next episode
    (element by element: a slice per row would cost reference counts). The agreed
    counts are written afresh on the rows of the next episode, and only those are read."""
    C, N_o, known = counts.C, counts.N_o, learners.known
    for o in rows:
        for i in range(C.shape[0]):
            if N_o[i, o] != 0.0:  # else module i's row is zero already
                for a in range(C.shape[2]):
                    C[i, o, a] = 0.0
                N_o[i, o] = 0.0
        for k in range(known.shape[0]):
            known[k, o] = False


@njit(cache=True)
def end_of_episode(robot, learners, counts, rules, local, running, rows, alpha, beta):
    """The condition's exchange and every module's GAPS update; returns (R used, rounds)."""
    n = local.shape[0]
    used = local.copy()
    rounds = 0
    agreed = np.empty(n)
    if rules.reward == R_AGREED or rules.counts == C_AGREED:
        rounds = agree_end(robot, rules, counts, local, rows, rules.counts == C_AGREED, agreed)
    if rules.reward == R_MEAN:
        used[:] = mean_of(local)
    elif rules.reward == R_RUNNING:
        used[:] = running
    elif rules.reward == R_AGREED:
        used[:] = agreed
    if rules.counts == C_CENTRAL:
        central_counts(counts.C, counts.N_o, rows, rules.central_sum, counts.C_agreed[0],
                       counts.N_agreed[0])
    # the central counts, and a flood's, are every module's: agree_end wrote them once
    one = rules.counts == C_CENTRAL or rules.family == FLOOD
    theta, table, pi, known = learners
    # one shared table makes one update: every module's would be the same
    for i in range(1 if theta.shape[0] == 1 else n):
        if rules.counts == C_OWN:
            C, N_o = counts.C[i], counts.N_o[i]
        else:
            C, N_o = counts.C_agreed[0 if one else i], counts.N_agreed[0 if one else i]
        k = table[i]
        gaps_update(theta[k], C, N_o, used[i], alpha, beta, pi[k], known[k], rows)
    if rules.average_theta:  # after every update (the policy cache is cleared after it)
        average_thetas(robot, theta, rules.metropolis)
        rounds += 1
    return used, rounds


@njit(cache=True)
def run_block(robot, learners, counts, rules, u, order, alphas, betas, traces, out):
    """Episodes one after another, as many as ``alphas``: episode b draws ``u[b]`` and
    ``order[b]``, writes its steps into ``traces`` (arrays with a leading episode axis)
    and its results into row b of ``out`` (a Results)."""
    for b in range(alphas.shape[0]):
        trace = Trace(traces.pos[b], traces.obs[b], traces.act[b], traces.moved[b])
        local, used, rounds = run_episode(robot, learners, counts, rules,
                                          Draws(u[b], order[b]), alphas[b], betas[b], trace)
        out.local[b] = local
        out.used[b] = used
        out.rounds[b] = rounds
        out.final[b] = robot.pos


def rules_of(cfg: RunConfig) -> Rules:
    """The run's condition and scheme as the compiled code reads them."""
    cond, sch = condition(cfg.condition), scheme(cfg.agreement)
    return Rules(reward=HANDLES["reward"][cond.reward], counts=HANDLES["counts"][cond.counts],
                 step_exchanges=cond.step_exchanges, family=sch.fam.engine, links=sch.links,
                 unit_weights=sch.unit_weights,
                 tol=float(cfg.agree_tol), max_rounds=int(cfg.agree_max_rounds),
                 central_sum=cfg.central_form == "sum", average_theta=cond.average_theta,
                 metropolis=cfg.theta_weights == "metropolis")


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
class Block:
    """Episodes ``first .. first + len(alpha) - 1``, run by one call of the compiled
    code; every array has a leading episode axis. The arrays are the engine's buffers:
    the next ``Engine.run`` writes over them."""
    first: int
    alpha: np.ndarray
    beta: np.ndarray
    results: Results
    trace: Trace
    orders: np.ndarray

    def __len__(self) -> int:
        return len(self.alpha)

    def record(self, b: int) -> EpisodeRecord:
        """Episode ``first + b``, copied out of the buffers."""
        r, t = self.results, self.trace
        return EpisodeRecord(self.first + b, float(self.alpha[b]), float(self.beta[b]),
                             r.local[b].copy(), r.used[b].copy(), int(r.rounds[b]),
                             t.pos[b].copy(), t.obs[b].copy(), t.act[b].copy(),
                             self.orders[b].copy(), t.moved[b].copy(), r.final[b].copy())


@dataclass
class Engine:
    """A learning run held in memory.

    ``run()`` runs the next episodes, as many as one call of the compiled code can take
    (up to the end of the block of draws under way), and returns them as a Block;
    ``episodes()`` yields one EpisodeRecord at a time, each with theta updated to its
    end. ``snapshot()`` and ``restore()`` take and give back everything that goes on
    bit for bit: theta, and the streams' states at the start of the block of draws
    under way with the episode to run next.
    """
    cfg: RunConfig
    theta: np.ndarray = field(init=False)

    def __post_init__(self):
        self.cfg = c = self.cfg.resolved()
        n = c.modules
        start = start_positions(*c.shape)
        grid, ox = grid_for(start, c.steps)
        self.robot = Robot(grid=grid, ox=ox, pos=start.copy(), start=start, phys=c.physics())
        self.theta = initial_thetas(c)
        table = np.zeros(n, np.int64) if len(self.theta) == 1 else np.arange(n, dtype=np.int64)
        self.learners = Learners.of(self.theta, table)
        self.counts = Counts(np.zeros((n, N_OBS, N_ACT)), np.zeros((n, N_OBS)),
                             np.zeros((n, N_OBS, N_ACT)), np.zeros((n, N_OBS)))
        self.rules = rules_of(c)
        self.scaled = condition(c.condition).scaled_alpha
        self.action_rngs = [streams.module_actions(c.seed, i) for i in range(n)]
        self.world_rng = streams.world(c.seed)
        self.next = 0  # the episode to run next
        # the draws made: (first episode, streams' states before it, u, orders, alpha, beta)
        self.block = None
        self._trace = Trace.empty(c.steps, n, episodes=BLOCK)
        self._results = Results.empty(BLOCK, n)

    def _draw(self, e0: int):
        """Draw the numbers of the episodes from e0 on, a block at a time."""
        c, n, T = self.cfg, self.cfg.modules, self.cfg.steps
        b = min(BLOCK, c.episodes - e0)
        states = self._states()
        u = np.stack([r.random(b * T) for r in self.action_rngs], axis=1).reshape(b, T, n)
        orders = streams.orders(self.world_rng, n, b * T).reshape(b, T, n)
        alpha, beta = np.array([rates(c, e, self.scaled) for e in range(e0, e0 + b)]).T
        self.block = (e0, states, u, orders, alpha.copy(), beta.copy())

    def _states(self) -> dict:
        return {"actions": [r.bit_generator.state for r in self.action_rngs],
                "world": self.world_rng.bit_generator.state}

    def run(self, stop: int | None = None) -> Block:
        """Run the episodes from ``self.next`` until ``stop`` (default: the run's end) or
        the end of the block of draws under way, whichever comes first."""
        stop = self.cfg.episodes if stop is None else min(stop, self.cfg.episodes)
        e = self.next
        if e >= stop:
            raise ValueError(f"no episode to run: the next is {e}, the stop {stop}")
        if self.block is None or not 0 <= e - self.block[0] < len(self.block[2]):
            self._draw(e)
        e0, _, u, orders, alpha, beta = self.block
        b0, b1 = e - e0, min(stop - e0, len(u))
        k = b1 - b0
        trace = Trace(*(a[:k] for a in self._trace))
        results = Results(*(a[:k] for a in self._results))
        run_block(self.robot, self.learners, self.counts, self.rules, u[b0:b1], orders[b0:b1],
                  alpha[b0:b1], beta[b0:b1], trace, results)
        self.next = e + k
        return Block(e, alpha[b0:b1], beta[b0:b1], results, trace, orders[b0:b1])

    def blocks(self, every: int = 0):
        """Run to the end a Block at a time; with ``every``, no block crosses a multiple
        of it (where a caller takes its checkpoints)."""
        while self.next < self.cfg.episodes:
            yield self.run((self.next // every + 1) * every if every else None)

    def episodes(self):
        """Run to the end one episode at a time: theta is that after each as it comes."""
        while self.next < self.cfg.episodes:
            yield self.run(self.next + 1).record(0)

    def snapshot(self) -> tuple[dict, dict]:
        """(JSON-able stream state, arrays) to go on from episode ``self.next``."""
        e = self.next
        if self.block is not None and 0 <= e - self.block[0] < len(self.block[2]):
            first, states = self.block[0], self.block[1]
        else:  # the next block is not drawn yet
            first, states = e, self._states()
        return {"episode": e, "block": first, "streams": states}, {"theta": self.theta.copy()}

    def restore(self, state: dict, arrays: dict) -> None:
        """Go back to a snapshot: episode ``state['episode']`` runs next."""
        if arrays["theta"].shape != self.theta.shape:
            raise ValueError(f"theta has shape {arrays['theta'].shape}, this run's is "
                             f"{self.theta.shape}")
        self.theta[:] = arrays["theta"]
        st = state["streams"]
        for r, s in zip(self.action_rngs, st["actions"]):
            r.bit_generator.state = s
        self.world_rng.bit_generator.state = st["world"]
        self.block = None
        self.next = state["block"]
        self._draw(state["block"])
        self.next = state["episode"]

    def policies(self) -> np.ndarray:
        """(N, 256, 9), the shared table repeated when the modules share one."""
        return self.theta[self.learners.table].copy()


def episodes_per_second(cfg: RunConfig, episodes: int = 2000) -> float:
    """Throughput of the compiled engine (used by the benchmark)."""
    eng = Engine(RunConfig(**{**cfg.to_dict(), "episodes": episodes}))
    t0 = time.perf_counter()
    for _ in eng.episodes():
        pass
    return episodes / (time.perf_counter() - t0)
