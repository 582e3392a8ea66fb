"""MODEL.md's world as a PettingZoo ``ParallelEnv``, so that other learners can try the task.

    from agreeswarm.engine.env import parallel_env
    env = parallel_env(modules=15, reward="step")  # 5x3, T = 50
    obs, infos = env.reset(seed=0)
    obs, rewards, terminations, truncations, infos = env.step(
        {a: env.action_space(a).sample() for a in env.agents})

The env holds the world only: the lattice and its rules (``lattice.arbitrate``,
``observe_all``, ``local_rewards``, ``reset``, compiled once in lattice.py and
called here, never copied) and the world stream ``[S, 1]`` that draws each step's
arbitration order. The learners are the caller's. One ``step`` is one timestep of
MODEL.md: the observations handed out are those of the configuration at the start
of the step; the actions are arbitrated in that step's order with the configured
Physics.

- Agents ``module_0`` .. ``module_{N-1}``; module i is agent ``module_i``.
- Observation: the 8-bit local view ``o``, ``Discrete(256)`` (an np.int64), or
  with ``observation="binary"`` ``MultiBinary(8)`` (int8), entry k - 1 being cell k
  (bit k - 1 of ``o``).
- Action: ``Discrete(9)``, 0 stays, k moves into cell k.
- Reward (``reward``, ``common_reward``): ``"step"`` gives each module its
  displacement in the step, x after - x before, so an episode sums to
  ``R^i = x_T^i - x_0^i``; ``"end"`` gives ``R^i`` at step T and 0 before. With
  ``common_reward=True`` every module gets the mean over modules instead (the
  ``common-reward`` condition's setting).
- Episodes end by truncation at T: ``truncations`` are all True at step T,
  ``terminations`` never; then ``agents`` is empty until ``reset``.
- Seeding: ``reset(seed=S)`` starts the world stream ``default_rng([S, 1])``; a
  ``reset()`` without a seed goes on with the same stream, as the engine's next
  episode does, so a run of E episodes sees exactly the engine's orders. A first
  reset without any seed uses S = 0, ``swarm sim``'s default seed.
- Info of each agent: ``cell`` (its own (x, y)), ``moved`` (its chosen move was
  made; False at reset), ``t`` (steps taken), and ``positions``: the whole
  configuration, one read-only (N, 2) int64 array shared by every agent's info.
- ``render_mode``: ``"ansi"`` (``render.text_frame``'s text) or ``"rgb_array"``
  (``render.draw_frame`` on a matplotlib Agg canvas), ``swarm render``'s code.

Bad input (a missing, unknown or out-of-range action; a step before reset or after
the end) raises before any state changes.
"""
from __future__ import annotations

import operator
from collections.abc import Mapping
from typing import Any

import numpy as np
from numba import njit

try:
    from gymnasium import spaces
    from gymnasium.error import ResetNeeded
    from pettingzoo import ParallelEnv
    from pettingzoo.utils.conversions import parallel_to_aec
except ImportError as e:  # the optional extra
    raise ImportError(f"agreeswarm.engine.env needs pettingzoo and gymnasium ({e.name} is "
                      f"missing): pip install -e '.[env]'") from e

from ..rules import streams
from ..rules.agreement import mean_of
from ..rules.config import ConfigError, RunConfig, parse_shape
from ..rules.lattice import (N_ACT, N_OBS, arbitrate, grid_for, local_rewards, observe_all, reset,
                             start_positions)

OBSERVATIONS = ("discrete", "binary")
REWARDS = ("step", "end")
DEFAULT_SEED = 0  # a first reset without a seed: swarm sim's default run seed
RGB_SIZE = (6.4, 3.2)  # inches at RGB_DPI: every frame of an episode has one size
RGB_DPI = 100
BITS = np.arange(8, dtype=np.int64)


@njit(cache=True)
def _timestep(grid, ox, pos, actions, order, moved, phys, obs, before):
    """One timestep in one compiled call: arbitrate, then observe the new configuration.
    Returns each module's displacement in the step (``local_rewards`` from ``before``)."""
    before[:] = pos
    arbitrate(grid, ox, pos, actions, order, moved, phys)
    observe_all(grid, ox, pos, phys, obs)
    return local_rewards(pos, before)


@njit(cache=True)
def _restart(grid, ox, pos, start, phys, obs):
    """Back to the start configuration, and its observations."""
    reset(grid, ox, pos, start)
    observe_all(grid, ox, pos, phys, obs)


def _action(agent: str, value) -> int:
    """One action as an int 0..8, or a ValueError naming the agent and the value."""
    try:
        k = operator.index(value)
    except TypeError:
        raise ValueError(f"action of {agent} must be an integer 0..{N_ACT - 1}, got "
                         f"{value!r}") from None
    if not 0 <= k < N_ACT:
        raise ValueError(f"action {value!r} of {agent} is out of range: Discrete({N_ACT}) "
                         f"takes 0..{N_ACT - 1}")
    return k


class LatticeParallelEnv(ParallelEnv):
    """The lattice robot of MODEL.md: N modules, each an agent, moving for T steps."""

    metadata = {"name": "agreeswarm_lattice_v0", "render_modes": ["ansi", "rgb_array"],
                "render_fps": 6, "is_parallelizable": True}

    def __init__(self, modules: int = 15, shape: tuple[int, int] | str | None = None,
                 steps: int | None = None, arbitration: str = "sequential",
                 wall_support: bool = False, corners: str = "confirmed",
                 connectivity: str = "4", observation: str = "discrete",
                 reward: str = "step", common_reward: bool = False,
                 render_mode: str | None = None):
        """Settings as ``swarm sim``'s (checked by ``RunConfig.resolved``), plus the
        observation and reward options. ``dgaps`` stands in for the condition, so every
        connectivity, ``tether`` too, is allowed: the env does no agreement."""
        cfg = RunConfig(modules=modules, shape=parse_shape(shape) if isinstance(shape, str)
                        else shape, steps=steps, condition="dgaps", arbitration=arbitration,
                        wall_support=wall_support, corners=corners,
                        connectivity=str(connectivity))
        self.cfg = cfg.resolved()
        for name, value, allowed in (("observation", observation, OBSERVATIONS),
                                     ("reward", reward, REWARDS),
                                     ("render_mode", render_mode,
                                      (None, *self.metadata["render_modes"]))):
            if value not in allowed:
                raise ConfigError(f"{name} must be one of {', '.join(map(str, allowed))}, "
                                  f"got {value!r}")
        if not isinstance(common_reward, (bool, np.bool_)):
            raise ConfigError(f"common_reward must be True or False, got {common_reward!r}")
        self.observation_mode, self.reward_mode = observation, reward
        self.common_reward, self.render_mode = bool(common_reward), render_mode
        self.n, self.T = self.cfg.modules, self.cfg.steps
        self.phys = self.cfg.physics()
        self.start = start_positions(*self.cfg.shape)
        self.grid, self.ox = grid_for(self.start, self.T)
        self.pos = self.start.copy()
        self.possible_agents = [f"module_{i}" for i in range(self.n)]
        self.agents: list[str] = []
        self._agent_set = frozenset(self.possible_agents)
        # a space per agent, so that seeding one agent's space leaves the others' alone
        self.observation_spaces = {a: spaces.Discrete(N_OBS) if observation == "discrete"
                                   else spaces.MultiBinary(8) for a in self.possible_agents}
        self.action_spaces = {a: spaces.Discrete(N_ACT) for a in self.possible_agents}
        self.t = 0
        self.world_rng: np.random.Generator | None = None
        # the episode so far, for render(); the compiled step writes into its rows
        self._positions = np.empty((self.T + 1, self.n, 2), dtype=np.int64)
        self._actions = np.zeros((self.T, self.n), dtype=np.int64)
        self._moved = np.zeros((self.T, self.n), dtype=np.bool_)
        self._orders = np.zeros((self.T, self.n), dtype=np.int64)
        self._obs = np.empty(self.n, dtype=np.int64)
        self._before = np.empty_like(self.start)
        self._fig = None

    # -------------------------------------------------------------- spaces

    def observation_space(self, agent: str) -> spaces.Space:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Space:
        return self.action_spaces[agent]

    @property
    def order(self) -> np.ndarray | None:
        """The arbitration order of the last step (None before one)."""
        return self._orders[self.t - 1].copy() if self.t > 0 else None

    # -------------------------------------------------------------- episodes

    def reset(self, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[dict, dict]:
        """Back to the start configuration. ``seed`` restarts the world stream [S, 1];
        without one the stream goes on (S = 0 if none was ever given). ``options`` is
        accepted, as PettingZoo asks, and unused."""
        if seed is not None:
            if (isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer))
                    or seed < 0):
                raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
            self.world_rng = streams.world(int(seed))
        elif self.world_rng is None:
            self.world_rng = streams.world(DEFAULT_SEED)
        _restart(self.grid, self.ox, self.pos, self.start, self.phys, self._obs)
        self.t = 0
        self._positions[0] = self.pos
        self.agents = self.possible_agents[:]
        return self._observations(), self._infos(np.zeros(self.n, dtype=np.bool_))

    def step(self, actions: Mapping[str, int]) -> tuple[dict, dict, dict, dict, dict]:
        """One timestep: every module's action, arbitrated in a fresh order."""
        act = self._checked(actions)
        t = self.t
        self._actions[t] = act
        self._orders[t] = self.world_rng.permutation(self.n)  # = streams.orders(rng, n, 1)
        dx = _timestep(self.grid, self.ox, self.pos, self._actions[t], self._orders[t],
                       self._moved[t], self.phys, self._obs, self._before)
        self.t = t = t + 1
        self._positions[t] = self.pos
        end = t == self.T
        if self.reward_mode == "end":
            r = local_rewards(self.pos, self.start) if end else np.zeros(self.n)
        else:
            r = dx
        if self.common_reward:
            r = np.full(self.n, mean_of(r))
        agents = self.agents
        out = (self._observations(), dict(zip(agents, r.tolist())),
               dict.fromkeys(agents, False), dict.fromkeys(agents, end),
               self._infos(self._moved[t - 1]))
        if end:
            self.agents = []
        return out

    def _checked(self, actions: Mapping[str, int]) -> np.ndarray:
        """The actions as an (N,) array in module order, or an error naming the problem;
        nothing of the env's state is touched here."""
        if self.world_rng is None:
            raise ResetNeeded("step() before reset(): call reset(seed=...) first")
        if not self.agents:
            raise ResetNeeded(f"the episode has ended (truncated at T = {self.T}); call "
                              f"reset() before the next step")
        if not isinstance(actions, Mapping):
            raise TypeError(f"actions must be a dict from agent to action, got "
                            f"{type(actions).__name__}")
        if len(actions) != self.n or actions.keys() != self._agent_set:
            unknown = sorted(map(str, set(actions) - self._agent_set))
            missing = [a for a in self.possible_agents if a not in actions]
            raise ValueError("; ".join(
                ([f"unknown agent(s) {', '.join(unknown)}"] if unknown else [])
                + ([f"missing action(s) for {', '.join(missing)}"] if missing else [])))
        values = [actions[a] for a in self.possible_agents]
        act = np.asarray(values)
        if act.shape != (self.n,) or act.dtype.kind not in "iu":  # the slow, exact path
            act = np.array([_action(a, v) for a, v in zip(self.possible_agents, values)],
                           dtype=np.int64)
        elif min(values) < 0 or max(values) >= N_ACT:  # Python's min: faster on 15 ints
            bad = int(np.nonzero((act < 0) | (act >= N_ACT))[0][0])
            _action(self.possible_agents[bad], values[bad])
        return act

    def _observations(self) -> dict:
        if self.observation_mode == "discrete":
            return dict(zip(self.possible_agents, self._obs.copy()))  # np.int64, the space's dtype
        bits = ((self._obs[:, None] >> BITS) & 1).astype(np.int8)
        return dict(zip(self.possible_agents, bits))

    def _infos(self, moved: np.ndarray) -> dict:
        positions = self.pos.copy()
        positions.flags.writeable = False
        cells, t = positions.tolist(), self.t
        return {a: {"cell": tuple(c), "moved": m, "t": t, "positions": positions}
                for a, c, m in zip(self.possible_agents, cells, moved.tolist())}

    # -------------------------------------------------------------- pictures

    def render(self) -> str | np.ndarray | None:
        """The configuration now, with the moves of the last step marked."""
        if self.render_mode is None:
            return None
        if self.world_rng is None:
            raise ResetNeeded("render() before reset()")
        from .render import Episode, text_frame
        t = self.t
        ep = Episode(self._positions[:t + 1].copy(), self._actions[:t].copy(),
                     self._moved[:t].copy(), f"agreeswarm_lattice_v0, {self.n} modules")
        if self.render_mode == "ansi":
            moved = ep.moved[t - 1] if t else None
            acts = ep.actions[t - 1] if t else None
            return (f"t = {t}  CoM {ep.com(t):+.2f}  moved {int(moved.sum()) if t else 0}\n"
                    + text_frame(ep.positions[t], moved, acts))
        return self._rgb(ep, t)

    def _rgb(self, ep, t: int) -> np.ndarray:
        from .render import draw_frame
        if self._fig is None:
            from matplotlib.backends.backend_agg import FigureCanvasAgg
            from matplotlib.figure import Figure
            fig = Figure(figsize=RGB_SIZE, dpi=RGB_DPI)
            FigureCanvasAgg(fig)
            self._fig = (fig, fig.add_subplot())
        fig, ax = self._fig
        draw_frame(ax, ep, t)
        fig.canvas.draw()
        return np.asarray(fig.canvas.buffer_rgba())[:, :, :3].copy()

    def close(self) -> None:
        self._fig = None


def parallel_env(**settings) -> LatticeParallelEnv:
    """PettingZoo's constructor convention: ``parallel_env(**settings)``."""
    return LatticeParallelEnv(**settings)


def env(**settings):
    """The same world as a PettingZoo AEC env (PettingZoo's parallel_to_aec wrapper)."""
    return parallel_to_aec(LatticeParallelEnv(**settings))


raw_env = LatticeParallelEnv
