"""The PettingZoo env (agreeswarm/engine/env.py): PettingZoo's API, the engine's episodes,
bad input."""
import numpy as np
import pytest

pytest.importorskip("pettingzoo")

from gymnasium.error import ResetNeeded  # noqa: E402
from gymnasium.utils.env_checker import data_equivalence  # noqa: E402
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test  # noqa: E402

from agreeswarm import RunConfig  # noqa: E402
from agreeswarm.rules import streams  # noqa: E402
from agreeswarm.rules.config import ConfigError  # noqa: E402
from agreeswarm.engine.engine import Engine  # noqa: E402
from agreeswarm.engine.env import LatticeParallelEnv, env as aec_env, parallel_env  # noqa: E402
from agreeswarm.files.outputs import read_trace  # noqa: E402
from agreeswarm.engine.sim import simulate  # noqa: E402

SMALL = dict(modules=6, shape=(3, 2), steps=8)
VARIANTS = [{}, dict(arbitration="simultaneous", wall_support=True),
            dict(arbitration="simultaneous-greedy", corners="true", connectivity="8")]


def random_actions(env, rng):
    return {a: int(rng.integers(0, 9)) for a in env.agents}


def play(env, seed, episodes, action_seed=0):
    """Every output of ``episodes`` whole episodes: reset(seed) first, then reset()."""
    rng = np.random.default_rng(action_seed)
    out = []
    for e in range(episodes):
        out.append(env.reset(seed=seed) if e == 0 else env.reset())
        while env.agents:
            out.append(env.step(random_actions(env, rng)) + (env.order,))
    return out


# ------------------------------------------------------------------ PettingZoo's own tests

def test_defaults_follow_model_md():
    env = LatticeParallelEnv()
    assert env.possible_agents == [f"module_{i}" for i in range(15)]
    assert (env.cfg.shape, env.T) == ((5, 3), 50)
    assert env.metadata["name"] == "agreeswarm_lattice_v0"
    assert env.observation_space("module_0").n == 256 and env.action_space("module_3").n == 9
    assert env.agents == []  # until reset


def test_pettingzoo_parallel_api_test():
    parallel_api_test(parallel_env(), num_cycles=200)
    parallel_api_test(parallel_env(**SMALL, observation="binary", reward="end",
                                   common_reward=True), num_cycles=30)


def test_pettingzoo_aec_api_test_of_the_wrapped_env():
    api_test(aec_env(**SMALL), num_cycles=30)


def test_pettingzoo_parallel_seed_test():
    # What the installed release's parallel_seed_test checks (read in its source,
    # pettingzoo/test/seed_test.py). Up to 1.27.0 its loop ended with
    # `any(terminations1) or any(truncations1)`: the dicts' keys, non-empty agent names,
    # so it compared one step only. 1.28.0 (installed here) reads `.values()` and so
    # compares every step of one whole episode, up to its truncation at T. It never
    # plays a second episode nor a reset() without a seed, and never tries another
    # seed: test_same_seed_same_episodes_different_seed_different_ones below does.
    parallel_seed_test(lambda: parallel_env(), num_cycles=500)


def test_same_seed_same_episodes_different_seed_different_ones():
    a = play(parallel_env(**SMALL), seed=3, episodes=4)
    b = play(parallel_env(**SMALL), seed=3, episodes=4)
    c = play(parallel_env(**SMALL), seed=4, episodes=4)
    assert len(a) == len(b) == 4 * (1 + SMALL["steps"])
    assert data_equivalence(a, b, exact=True)
    assert not data_equivalence(a, c, exact=True)
    orders_a = np.array([r[-1] for r in a if len(r) == 6])
    orders_c = np.array([r[-1] for r in c if len(r) == 6])
    assert not np.array_equal(orders_a, orders_c)


def test_a_first_reset_without_seed_uses_seed_0():
    assert data_equivalence(play(parallel_env(**SMALL), None, 2),
                            play(parallel_env(**SMALL), 0, 2), exact=True)


# ------------------------------------------------------------------ the engine's episodes

def test_orders_are_the_engines_block_draws():
    """Per step permutation(N) from [S, 1] gives the engine's streams.orders(rng, N, b*T)
    blocks, across the engine's 64-episode block boundary too."""
    cfg = RunConfig(modules=6, shape=(3, 2), steps=2, episodes=70, condition="dgaps", seed=9)
    engine_orders = np.concatenate([r.orders for r in Engine(cfg).episodes()])
    env = parallel_env(modules=6, shape="3x2", steps=2)
    mine = []
    for e in range(70):
        env.reset(seed=9) if e == 0 else env.reset()
        while env.agents:
            env.step({a: 0 for a in env.agents})
            mine.append(env.order)
    assert np.array_equal(np.array(mine), engine_orders)
    assert np.array_equal(engine_orders, streams.orders(streams.world(9), 6, 140))


@pytest.mark.parametrize("world", VARIANTS, ids=["default", "simultaneous+wall",
                                                 "greedy+true-corners+8"])
def test_replaying_a_sim_trace_gives_the_engines_episodes(tmp_path, world):
    """swarm sim's recorded actions, replayed through the env, give the recorded
    positions, observations, moves, orders and local rewards exactly."""
    cfg = RunConfig(**SMALL, **world, episodes=20, condition="dgaps", seed=7,
                    alpha_start=0.3, alpha_end=0.3, alpha_episodes=0)
    simulate(cfg, out=tmp_path / "run", trace=True)
    records = read_trace(tmp_path / "run" / "trace.jsonl")
    env = parallel_env(**SMALL, **world)
    assert env.phys == cfg.resolved().physics()
    agents = env.possible_agents
    moves = 0
    for e in range(cfg.episodes):
        steps = [r for r in records if r["episode"] == e and not r.get("end")]
        end = next(r for r in records if r["episode"] == e and r.get("end"))
        obs, infos = env.reset(seed=cfg.seed) if e == 0 else env.reset()
        total = np.zeros(cfg.modules)
        for t, rec in enumerate(steps):
            assert rec["t"] == t
            assert infos[agents[0]]["positions"].tolist() == rec["positions"]
            assert [infos[a]["cell"] for a in agents] == [tuple(p) for p in rec["positions"]]
            assert [int(obs[a]) for a in agents] == rec["observations"]
            obs, rewards, _, _, infos = env.step(dict(zip(agents, rec["actions"])))
            assert [infos[a]["moved"] for a in agents] == rec["moved"]
            moves += sum(rec["moved"])
            assert env.order.tolist() == rec["order"]
            total += [rewards[a] for a in agents]
        assert env.agents == []
        assert infos[agents[0]]["positions"].tolist() == end["positions"]
        assert total.tolist() == end["local_rewards"]
    assert moves > 50  # the replay met many moves, not a robot standing still


def test_the_worlds_choices_reach_the_rules():
    """Module 0 at (0, 0) slides west along the wall: only with wall support, and then
    only with 8-connectivity, where it still touches module 3 at (0, 1) by a corner."""
    for world, made in (({}, False), (dict(wall_support=True), False),
                        (dict(wall_support=True, connectivity=8), True)):
        env = parallel_env(**SMALL, **world)
        env.reset(seed=0)
        _, rewards, _, _, infos = env.step({a: 7 if a == "module_0" else 0
                                            for a in env.agents})
        assert infos["module_0"]["moved"] is made
        assert infos["module_0"]["cell"] == ((-1, 0) if made else (0, 0))
        assert rewards["module_0"] == (-1.0 if made else 0.0)


# ------------------------------------------------------------------ bad input

def snapshot(env):
    rng = env.world_rng.bit_generator.state if env.world_rng is not None else None
    return env.pos.copy(), env.grid.copy(), env.t, list(env.agents), rng


def assert_unchanged(env, before):
    after = snapshot(env)
    assert np.array_equal(after[0], before[0]) and np.array_equal(after[1], before[1])
    assert after[2:] == before[2:]


def test_step_before_reset_raises_and_changes_nothing():
    env = parallel_env(**SMALL)
    before = snapshot(env)
    with pytest.raises(ResetNeeded, match="before reset"):
        env.step({a: 0 for a in env.possible_agents})
    assert_unchanged(env, before)


@pytest.mark.parametrize("change, message", [
    (lambda acts: acts.update(module_2=9), "action 9 of module_2 is out of range"),
    (lambda acts: acts.update(module_0=-1), "action -1 of module_0 is out of range"),
    (lambda acts: acts.update(module_5=np.int64(12)), "of module_5 is out of range"),
    (lambda acts: acts.update(module_1=2.0), "action of module_1 must be an integer"),
    (lambda acts: acts.update(module_1="E"), "action of module_1 must be an integer"),
    (lambda acts: acts.pop("module_4"), "missing action.* for module_4"),
    (lambda acts: acts.update(module_6=0), "unknown agent.* module_6"),
    (lambda acts: (acts.pop("module_3"), acts.update(robot=1)),
     "unknown agent.* robot; missing action.* module_3"),
])
def test_bad_actions_raise_and_change_nothing(change, message):
    env = parallel_env(**SMALL)
    env.reset(seed=1)
    env.step({a: 3 for a in env.agents})
    acts = {a: 0 for a in env.agents}
    change(acts)
    before = snapshot(env)
    with pytest.raises(ValueError, match=message):
        env.step(acts)
    assert_unchanged(env, before)
    env.step({a: 0 for a in env.agents})  # the env goes on as if nothing happened
    assert env.t == 2


def test_step_after_truncation_raises_and_changes_nothing():
    env = parallel_env(**SMALL)
    env.reset(seed=1)
    for t in range(SMALL["steps"]):
        _, _, terms, truncs, _ = env.step({a: 1 for a in env.agents})
        assert not any(terms.values())
        assert all(truncs.values()) == (t == SMALL["steps"] - 1)
    assert env.agents == []
    before = snapshot(env)
    with pytest.raises(ResetNeeded, match="episode has ended"):
        env.step({a: 1 for a in env.possible_agents})
    assert_unchanged(env, before)


def test_a_bad_seed_or_setting_is_refused():
    env = parallel_env(**SMALL)
    env.reset(seed=2)
    before = snapshot(env)
    with pytest.raises(ValueError, match="seed must be a non-negative integer"):
        env.reset(seed=-1)
    assert_unchanged(env, before)
    with pytest.raises(ConfigError, match="--modules 7 has no default setup"):
        parallel_env(modules=7)
    with pytest.raises(ConfigError, match="--arbitration must be one of"):
        parallel_env(arbitration="random")
    with pytest.raises(ConfigError, match="observation must be one of"):
        parallel_env(observation="image")
    with pytest.raises(ConfigError, match="reward must be one of"):
        parallel_env(reward="mean")
    parallel_env(connectivity="tether")  # no agreement in the env: tether is allowed


# ------------------------------------------------------------------ options

def test_binary_observations_are_the_bits_of_o():
    d, b = parallel_env(**SMALL), parallel_env(**SMALL, observation="binary")
    space = b.observation_space("module_0")
    assert space.n == 8
    for rd, rb in zip(play(d, 5, 2), play(b, 5, 2)):
        for a in d.possible_agents:
            o, bits = int(rd[0][a]), rb[0][a]
            assert space.contains(bits)
            assert bits.tolist() == [(o >> (k - 1)) & 1 for k in range(1, 9)]


def test_reward_options():
    """step: displacements summing to R^i; end: R^i at T; common: the mean of either."""
    runs = {(when, common): play(parallel_env(**SMALL, reward=when, common_reward=common),
                                 seed=6, episodes=3)
            for when in ("step", "end") for common in (False, True)}
    agents = parallel_env(**SMALL).possible_agents
    T = SMALL["steps"]
    for e in range(3):
        steps = {k: v[e * (T + 1) + 1:(e + 1) * (T + 1)] for k, v in runs.items()}
        rew = {k: np.array([[s[1][a] for a in agents] for s in v]) for k, v in steps.items()}
        start = np.array(runs["step", False][e * (T + 1)][1]["module_0"]["positions"])
        final = steps["step", False][-1][4]["module_0"]["positions"]
        R = (final[:, 0] - start[:, 0]).astype(float)
        assert rew["step", False].sum(axis=0).tolist() == R.tolist()
        assert not rew["end", False][:-1].any() and rew["end", False][-1].tolist() == R.tolist()
        assert np.allclose(rew["step", True], rew["step", False].mean(axis=1, keepdims=True))
        assert np.isclose(rew["step", True].sum(axis=0), R.mean()).all()
        assert not rew["end", True][:-1].any() and (rew["end", True][-1] == R.mean()).all()


def test_render_modes():
    ansi = parallel_env(**SMALL, render_mode="ansi")
    ansi.reset(seed=0)
    assert ansi.render().startswith("t = 0") and ansi.render().endswith("#" * 9)
    rgb = parallel_env(**SMALL, render_mode="rgb_array")
    rgb.reset(seed=0)
    first = rgb.render()
    for _ in range(3):
        rgb.step({a: 3 for a in rgb.agents})
    last = rgb.render()
    assert first.dtype == np.uint8 and first.ndim == 3 and first.shape[2] == 3
    assert first.shape == last.shape and not np.array_equal(first, last)
    assert parallel_env(**SMALL).render() is None
