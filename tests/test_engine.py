"""The in-process engine: the paper's Eq. 6, seeding, and MODEL.md's random streams."""
import numpy as np
import pytest

from agreeswarm import RunConfig
from agreeswarm import CONDITIONS
from agreeswarm.engine.engine import Engine
from agreeswarm.rules.lattice import Lattice

SMALL = dict(modules=6, shape=(3, 2), steps=12, alpha_start=0.2, alpha_end=0.05,
             alpha_episodes=40, beta_start=1.0, beta_end=3.0, beta_episodes=40)


def episodes(cfg):
    """Every EpisodeRecord of a run, with the arrays copied."""
    out = []
    for r in Engine(cfg).episodes():
        out.append({k: (np.array(v) if isinstance(v, np.ndarray) else v)
                    for k, v in vars(r).items()})
    return out


def test_eq6_agree_all_with_exact_agreement_is_the_central_learner():
    """agree-all, pairwise to 1e-12, alpha scale 1, shared start == centralized (mean form)."""
    base = dict(modules=15, episodes=150, alpha_start=0.1, alpha_end=0.01, alpha_episodes=150,
                beta_start=1.0, beta_end=3.0, beta_episodes=150, seed=5)
    agree = Engine(RunConfig(**base, condition="agree-all", agreement="pairwise",
                             agree_tol=1e-13, agree_max_rounds=1_000_000, alpha_scale=1.0,
                             shared_init=True))
    central = Engine(RunConfig(**base, condition="centralized", central_form="mean"))
    assert np.array_equal(agree.theta[0], central.theta[0])  # the shared start
    rounds = []
    for a, c in zip(agree.episodes(), central.episodes()):
        assert np.array_equal(a.actions, c.actions) and np.array_equal(a.positions, c.positions)
        assert np.abs(a.rewards - c.local_rewards.mean()).max() < 1e-9
        assert np.abs(agree.theta - central.theta[0]).max() < 1e-9
        rounds.append(a.rounds)
    assert max(rounds) < 1_000_000  # converged every episode, never stopped by the cap
    # the learners did learn something: theta moved away from its start
    assert np.abs(central.theta[0] - Engine(RunConfig(**base, condition="centralized"))
                  .theta[0]).max() > 1e-3


def test_eq6_agree_all_with_flood_mean_is_the_central_learner_to_the_last_bit():
    """flood-mean computes its means with the central learner's own functions: with alpha
    scale 1 and a shared start, agree-all's updates are the central ones, no tolerance."""
    base = dict(modules=15, episodes=150, alpha_start=0.1, alpha_end=0.01, alpha_episodes=150,
                beta_start=1.0, beta_end=3.0, beta_episodes=150, seed=5)
    agree = Engine(RunConfig(**base, condition="agree-all", agreement="flood-mean",
                             alpha_scale=1.0, shared_init=True))
    central = Engine(RunConfig(**base, condition="centralized"))
    for a, c in zip(agree.episodes(), central.episodes()):
        assert np.array_equal(a.actions, c.actions)
        assert np.abs(a.rewards - c.rewards).max() < 1e-12
        assert np.abs(agree.theta - central.theta[0]).max() < 1e-12
        assert 1 <= a.rounds <= 15
    assert np.array_equal(agree.theta[3], central.theta[0])  # in fact bit for bit


def test_agree_reward_with_flood_mean_is_common_reward_to_the_last_bit():
    """The plain-mean alternative to neighbour-average (the Fig. 3a report's): agree-reward
    with flood-mean learns from the true mean reward, as common-reward does, bit for bit."""
    base = dict(SMALL, episodes=30, seed=4)
    agree = Engine(RunConfig(**base, condition="agree-reward", agreement="flood-mean"))
    common = Engine(RunConfig(**base, condition="common-reward"))
    for a, c in zip(agree.episodes(), common.episodes()):
        assert np.array_equal(a.rewards, c.rewards) and np.array_equal(a.actions, c.actions)
    assert np.array_equal(agree.theta, common.theta)
    assert np.abs(agree.theta - Engine(RunConfig(**base, condition="common-reward"))
                  .theta).max() > 0  # learned: theta moved from its start


@pytest.mark.parametrize("condition", ["agree-reward", "agree-all"])
def test_flood_ends_where_neighbour_average_converges(condition):
    """flood's value is the (n_i + 1)-weighted mean, neighbour-average's limit, in a
    diameter of rounds instead of hundreds."""
    from agreeswarm.rules.agreement import LINK_NEIGHBOURS, agree_rewards, exchange_table
    cfg = RunConfig(**SMALL, episodes=15, condition=condition, agreement="flood", seed=8)
    for rec in Engine(cfg).episodes():
        lat = Lattice(rec.final_positions, steps=0)
        table, counts = exchange_table(lat.grid, lat.ox, lat.pos, LINK_NEIGHBOURS, False)
        limit, rounds = agree_rewards(rec.local_rewards, table, counts, LINK_NEIGHBOURS, 1e-14,
                                      10 ** 6)
        assert np.abs(rec.rewards - limit).max() < 1e-10
        assert len(set(rec.rewards.tolist())) == 1  # every module holds the same value
        assert rec.rounds <= 6  # diameter + 1 on 6 modules
        assert rounds > 3 * rec.rounds


@pytest.mark.parametrize("condition", CONDITIONS)
def test_same_seed_same_run_different_seed_different_run(condition):
    cfg = RunConfig(**SMALL, episodes=30, condition=condition, seed=11)
    a, b = episodes(cfg), episodes(cfg)
    for x, y in zip(a, b):
        for k in ("actions", "orders", "positions", "moved", "local_rewards", "rewards"):
            assert np.array_equal(x[k], y[k]), k
    c = episodes(RunConfig(**SMALL, episodes=30, condition=condition, seed=12))
    assert any(not np.array_equal(x["actions"], z["actions"]) for x, z in zip(a, c))


def test_random_streams_are_those_of_model_md():
    S, n, T = 21, 6, 12
    cfg = RunConfig(**SMALL, episodes=3, condition="dgaps", seed=S)
    eng = Engine(cfg)
    theta0 = eng.theta.copy()
    for i in range(n):  # init: [S, 0, i, 0], uniform on [0, 0.01)
        expect = np.random.default_rng([S, 0, i, 0]).random((256, 9)) * 0.01
        assert np.array_equal(theta0[i], expect)
    recs = [{k: (np.array(v) if isinstance(v, np.ndarray) else v) for k, v in vars(r).items()}
            for r in eng.episodes()]
    world = np.random.default_rng([S, 1])
    acts = [np.random.default_rng([S, 0, i, 1]) for i in range(n)]
    lat = Lattice(recs[0]["positions"][0], steps=T)
    for t in range(T):  # episode 0, drawn step by step as a module node does
        assert np.array_equal(recs[0]["orders"][t], world.permutation(n))
        assert np.array_equal(recs[0]["observations"][t], lat.observations())
        for i in range(n):
            o = recs[0]["observations"][t][i]
            z = np.exp(1.0 * (theta0[i, o] - theta0[i, o].max()))
            c = np.cumsum(z / z.sum())
            assert recs[0]["actions"][t][i] == int(np.argmax(acts[i].random() < c))
        moved = lat.step(recs[0]["actions"][t], recs[0]["orders"][t])
        assert np.array_equal(moved, recs[0]["moved"][t])
    assert np.array_equal(lat.pos, recs[0]["final_positions"])
    # the next episode continues the same streams
    assert np.array_equal(recs[1]["orders"][0], world.permutation(n))
    shared = Engine(RunConfig(**SMALL, episodes=1, condition="centralized", seed=S)).theta[0]
    assert np.array_equal(shared, np.random.default_rng([S, 2]).random((256, 9)) * 0.01)


@pytest.mark.parametrize("condition", CONDITIONS)
def test_rewards_used_follow_the_condition(condition):
    recs = episodes(RunConfig(**SMALL, episodes=20, condition=condition, seed=3))
    for r in recs:
        local, used = r["local_rewards"], r["rewards"]
        assert np.array_equal(local, r["final_positions"][:, 0] - r["positions"][0][:, 0])
        if condition == "dgaps":
            assert np.array_equal(used, local) and r["rounds"] == 0
        elif condition in ("common-reward", "centralized"):
            assert np.allclose(used, local.mean(), atol=1e-12) and r["rounds"] == 0
        elif condition == "agree-reward-step":
            assert r["rounds"] == 2 * 12
        elif condition == "average-theta":  # own R^i; its consensus step is one round
            assert np.array_equal(used, local) and r["rounds"] == 1
        else:  # agreement to convergence: all modules end within tolerance of each other
            assert r["rounds"] >= 1 and np.ptp(used) < 1e-4


def test_centralized_shares_one_table():
    eng = Engine(RunConfig(**SMALL, episodes=20, condition="centralized", seed=1))
    for _ in eng.episodes():
        pass
    pol = eng.policies()
    assert pol.shape == (6, 256, 9) and all(np.array_equal(pol[0], p) for p in pol)


def test_sum_form_is_mean_form_with_alpha_times_n():
    kw = dict(SMALL, episodes=25, condition="centralized", seed=4)
    a = Engine(RunConfig(**kw, central_form="sum"))
    b = Engine(RunConfig(**{**kw, "alpha_start": kw["alpha_start"] * 6,
                            "alpha_end": kw["alpha_end"] * 6}, central_form="mean"))
    for _ in zip(a.episodes(), b.episodes()):
        pass
    assert np.abs(a.theta - b.theta).max() < 1e-9


def _replay_reference(cfg):
    """Rebuild each episode's rewards and updates from its trace with the shared rules
    (Lattice, agreement_round, gaps_update): an independent walk through MODEL.md's
    condition table, to compare with the compiled episode."""
    from agreeswarm.rules.agreement import agree_rewards, agreement_round, exchange_table
    from agreeswarm.rules.gaps import gaps_update, initial_thetas, rates
    from agreeswarm.rules.schemes import scheme as scheme_of
    cfg = cfg.resolved()
    scheme = scheme_of(cfg.agreement).links
    theta = initial_thetas(cfg)
    out = []
    for rec in Engine(cfg).episodes():
        alpha, beta = rates(cfg, rec.episode)
        n = cfg.modules
        lat = Lattice(rec.positions[0], steps=cfg.steps)
        r = np.zeros((n, 1))
        C = np.zeros((n, 256, 9))
        for t in range(cfg.steps):
            np.add.at(C, (np.arange(n), rec.observations[t], rec.actions[t]), 1.0)
            before = lat.pos[:, 0].copy()
            lat.step(rec.actions[t], rec.orders[t])
            r[:, 0] += lat.pos[:, 0] - before
            if cfg.condition == "agree-reward-step":
                links, counts = exchange_table(lat.grid, lat.ox, lat.pos, scheme, False)
                for _ in range(2):
                    r = agreement_round(r, links, counts, scheme)
        local = (lat.pos[:, 0] - rec.positions[0][:, 0]).astype(float)
        links, counts = exchange_table(lat.grid, lat.ox, lat.pos, scheme, False)
        if cfg.condition == "agree-reward-step":
            used = r[:, 0]
        else:
            used, rounds = agree_rewards(local, links, counts, scheme, cfg.agree_tol,
                                         cfg.agree_max_rounds)
            assert rounds == rec.rounds
        N_o = C.sum(axis=2)
        if cfg.condition == "agree-all":  # explicit rounds on the counts
            vals = np.concatenate([C.reshape(n, -1), N_o], axis=1)
            for _ in range(rec.rounds):
                vals = agreement_round(vals, links, counts, scheme)
            C, N_o = vals[:, :256 * 9].reshape(n, 256, 9), vals[:, 256 * 9:]
        for i in range(n):
            gaps_update(theta[i], np.ascontiguousarray(C[i]), np.ascontiguousarray(N_o[i]),
                        used[i], alpha, beta)
        out.append((rec.rewards, used, theta.copy()))
    return out


@pytest.mark.parametrize("condition, agreement", [
    ("agree-reward-step", "neighbour-average"), ("agree-reward-step", "pairwise"),
    ("agree-reward", "neighbour-average"), ("agree-all", "neighbour-average"),
    ("agree-all", "pairwise")])
def test_engine_matches_a_replay_of_its_trace(condition, agreement):
    """The rewards used, and the thetas after every update, are what the rules give when
    replayed step by step: the running estimate of agree-reward-step, the agreed
    rewards, and (agree-all) the counts after the same rounds of explicit agreement."""
    cfg = RunConfig(**SMALL, episodes=12, condition=condition, agreement=agreement, seed=2,
                    alpha_scale=3.0)
    eng = Engine(cfg)
    thetas = []
    for _ in eng.episodes():
        thetas.append(eng.theta.copy())
    ref = _replay_reference(cfg)
    for (rewards, used, theta_ref), theta in zip(ref, thetas):
        assert np.abs(rewards - used).max() < 1e-12
        assert np.abs(theta - theta_ref).max() < 1e-9
    if condition == "agree-reward-step":  # the running estimate is not the local reward
        assert any(np.abs(r[0] - np.round(r[0])).max() > 1e-6 for r in ref)


@pytest.mark.parametrize("weights", ["metropolis", "mean"])
def test_average_theta_is_dgaps_then_the_weight_matrix_on_the_final_configuration(weights):
    """average-theta's thetas after every episode: each module's own GAPS update (own R^i,
    own counts), then W @ theta, W written out with numpy from the final configuration's
    face neighbours (Metropolis-Hastings, or the plain mean over the closed
    neighbourhood)."""
    from agreeswarm.rules.gaps import gaps_update, initial_thetas, rates
    cfg = RunConfig(**SMALL, episodes=10, condition="average-theta", theta_weights=weights,
                    seed=6).resolved()
    theta = initial_thetas(cfg)
    eng = Engine(cfg)
    n = cfg.modules
    for rec in eng.episodes():
        alpha, beta = rates(cfg, rec.episode)
        C = np.zeros((n, 256, 9))
        np.add.at(C, (np.arange(n)[None, :], rec.observations, rec.actions), 1.0)
        for i in range(n):
            gaps_update(theta[i], C[i], C[i].sum(axis=1), rec.local_rewards[i], alpha, beta)
        pos = rec.final_positions
        adj = np.abs(pos[:, None, :] - pos[None, :, :]).sum(axis=2) == 1
        deg = adj.sum(axis=1)
        if weights == "metropolis":
            W = np.where(adj, 1.0 / (1.0 + np.maximum(deg[:, None], deg[None, :])), 0.0)
            W += np.diag(1.0 - W.sum(axis=1))
        else:
            W = (adj | np.eye(n, dtype=bool)) / (deg[:, None] + 1.0)
        theta = np.einsum("ij,jkl->ikl", W, theta)
        assert np.abs(eng.theta - theta).max() < 1e-12, rec.episode
        assert np.array_equal(rec.rewards, rec.local_rewards) and rec.rounds == 1
    assert np.ptp(eng.theta, axis=0).max() > 0  # the modules' thetas are not one yet
