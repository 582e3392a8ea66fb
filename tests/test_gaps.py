"""The Boltzmann policy, action choice, the GAPS update and the schedules."""
import numpy as np
import pytest

from agreeswarm.rules.gaps import (choose_action, gaps_update, init_theta, log_likelihood,
                                   policy_row, schedule)


def probs(theta_row, beta):
    p = np.empty(9)
    policy_row(theta_row, beta, p)
    return p


def test_policy_is_boltzmann():
    rng = np.random.default_rng(1)
    row = rng.normal(size=9) * 3
    beta = 2.5
    expect = np.exp(beta * row) / np.exp(beta * row).sum()
    assert np.allclose(probs(row, beta), expect, rtol=1e-12, atol=0)


def test_policy_survives_large_theta():
    p = probs(np.array([1000.0, 0, 0, 0, 0, 0, 0, 0, 999.0]), 3.0)
    assert np.isfinite(p).all() and abs(p.sum() - 1) < 1e-12 and p[0] > p[8] > 0


def test_choose_action_is_first_index_below_cumsum():
    row = np.log(np.array([0.1, 0.2, 0.05, 0.05, 0.1, 0.1, 0.2, 0.1, 0.1]))
    c = np.cumsum(probs(row, 1.0))
    for u in np.linspace(0, 0.999999, 997):
        assert choose_action(row, 1.0, u) == int(np.argmax(u < c))
    assert choose_action(row, 1.0, 0.0) == 0
    assert choose_action(row, 1.0, 0.1 + 1e-9) == 1


def test_update_matches_log_likelihood_gradient():
    """C(o,a) - pi(o,a) N(o) is (1/beta) d/dtheta(o,a) of the episode's log-likelihood."""
    rng = np.random.default_rng(7)
    theta = rng.normal(size=(256, 9))
    beta = 1.7
    observations = rng.choice([3, 17, 17, 200, 255], size=40)
    actions = rng.integers(0, 9, size=40)
    C = np.zeros((256, 9))
    np.add.at(C, (observations, actions), 1.0)
    N_o = C.sum(axis=1)
    # the update with alpha R = 1 is exactly C - pi N
    updated = theta.copy()
    gaps_update(updated, C, N_o, 1.0, 1.0, beta)
    delta = updated - theta
    h = 1e-6
    for o in (3, 17, 200, 255):
        for a in range(9):
            tp, tm = theta.copy(), theta.copy()
            tp[o, a] += h
            tm[o, a] -= h
            fd = (log_likelihood(tp, beta, observations, actions)
                  - log_likelihood(tm, beta, observations, actions)) / (2 * h)
            assert delta[o, a] == pytest.approx(fd / beta, abs=1e-6)
    # rows never observed do not change
    unseen = np.setdiff1d(np.arange(256), observations)
    assert (delta[unseen] == 0).all()


def test_update_scales_with_alpha_and_reward():
    rng = np.random.default_rng(3)
    theta = rng.random((256, 9))
    C = np.zeros((256, 9))
    C[5, 2] = 3
    C[5, 0] = 1
    N_o = C.sum(axis=1)
    a, b = theta.copy(), theta.copy()
    gaps_update(a, C, N_o, 1.0, 1.0, 2.0)
    gaps_update(b, C, N_o, 4.0, 0.5, 2.0)
    assert np.allclose(b - theta, 2.0 * (a - theta), atol=1e-15)
    assert (a[5] - theta[5]).sum() == pytest.approx(0.0, abs=1e-12)  # sum_a (C - pi N) = 0


def test_schedule_is_linear_then_flat():
    assert schedule(0.01, 0.001, 7000, 0) == 0.01
    assert schedule(0.01, 0.001, 7000, 3500) == pytest.approx(0.0055)
    assert schedule(0.01, 0.001, 7000, 7000) == pytest.approx(0.001)
    assert schedule(0.01, 0.001, 7000, 90000) == pytest.approx(0.001)
    assert schedule(1, 3, 0, 0) == 3


def test_init_theta_is_small_uniform():
    t = init_theta(np.random.default_rng(0))
    assert t.shape == (256, 9) and t.min() >= 0 and t.max() < 0.01


def test_a_modules_cached_policy_chooses_as_choose_action_does():
    """A module works out pi(. | o)'s running sums once an episode (theta and beta change
    only between episodes) and bisects them: the same action as choose_action for every
    draw, near-1 draws included, and again after theta changes."""
    from bisect import bisect_right

    from agreeswarm.module_node.learner import Learner, running_sums
    from agreeswarm.rules.config import RunConfig
    rng = np.random.default_rng(7)
    for t in range(3000):
        row = rng.normal(size=9) * rng.choice([0.01, 1.0, 10.0, 100.0])
        beta, u = rng.uniform(0.5, 3.0), (np.nextafter(1.0, 0.0) if t % 5 == 0 else rng.random())
        assert min(bisect_right(running_sums(row, beta), u), 8) == choose_action(row, beta, u)
    cfg = RunConfig(modules=2, shape=(2, 1), steps=4, episodes=1).resolved()
    lr, twin = Learner(cfg, 0), Learner(cfg, 0)
    for beta in (1.0, 1.0, 2.5):
        for o in (3, 3, 7):
            u = twin.rng.random()
            assert lr.choose(o, beta) == choose_action(twin.theta[o], beta, u)
        lr.update(1.0, 0.5, beta)
        twin.update(1.0, 0.5, beta, lr.C, lr.N_o)
        lr.clear()
        assert np.array_equal(lr.theta, twin.theta)


def test_a_modules_episode_draws_made_at_once_are_its_step_draws():
    """A module draws its episode's T numbers in one call at its start: the same actions,
    counts and stream state as T draws one a step, with a missed action taken out of the
    counts, and a restore in the middle of an episode going back exactly."""
    from agreeswarm.module_node.learner import Learner
    from agreeswarm.rules.config import RunConfig
    cfg = RunConfig(modules=2, shape=(2, 1), steps=6, episodes=1).resolved()
    lr, twin = Learner(cfg, 1), Learner(cfg, 1)
    start = lr.rng.bit_generator.state
    for episode in range(3):
        lr.clear()
        twin.clear()
        lr.draw(6)
        for t in range(6):
            o = (7 * t + episode) % 256
            assert lr.choose(o, 1.5) == twin.choose(o, 1.5)
            if t % 4 == 1:  # missed the deadline
                lr.uncount_last()
                twin.uncount_last()
        assert lr.rng.bit_generator.state == twin.rng.bit_generator.state
        assert np.array_equal(lr.C, twin.C) and np.array_equal(lr.N_o, twin.N_o)
        assert lr.N_o.sum() == 4
        lr.update(1.0, 0.5, 1.5)
        twin.update(1.0, 0.5, 1.5)
        assert np.array_equal(lr.theta, twin.theta)
    # half an episode, then back to a saved start: the draws of the start, not the next
    theta = lr.theta.copy()
    lr.draw(6)
    first = [lr.choose(3, 1.5) for _ in range(3)]
    lr.restore(theta, start)
    twin.restore(theta, start)
    lr.draw(6)
    again = [lr.choose(3, 1.5) for _ in range(3)]
    assert again == [twin.choose(3, 1.5) for _ in range(3)]
