"""Agreement: neighbour-average's weighted limit, pairwise's exact mean, the round map."""
import numpy as np
import pytest

from agreeswarm.rules.agreement import (LINK_NEIGHBOURS, LINK_PAIRS, agree_rewards, agreement_round,
                                        converged, exchange_table, limit_weights, matrix_power,
                                        neighbour_average, round_matrix)

NEIGHBOUR_AVERAGE, PAIRWISE = LINK_NEIGHBOURS, LINK_PAIRS  # the links of the two schemes
from agreeswarm.rules.lattice import Lattice, start_positions

# an arm: the rectangle's modules plus a thin arm, as in the paper's Fig. 3a
ARM = [(x, y) for y in range(2) for x in range(4)] + [(4, 1), (5, 1), (6, 1), (6, 2), (6, 3)]


def table(cells, scheme):
    lat = Lattice(cells, steps=2)
    return lat, *exchange_table(lat.grid, lat.ox, lat.pos, scheme, False)


def test_neighbour_average_round_is_the_plain_mean_with_neighbours():
    vals = np.array([[1.0, 10.0], [2.0, 20.0], [6.0, 60.0]])
    out = np.zeros((3, 2))
    neighbour_average(vals, 0, np.array([[1, 2], [0, -1], [0, -1]]), 2, out)
    assert out.tolist() == [[3.0, 30.0], [0.0, 0.0], [0.0, 0.0]]  # row i only


@pytest.mark.parametrize("cells", [start_positions(5, 3).tolist(), ARM])
def test_neighbour_average_converges_to_weighted_mean(cells):
    lat, links, counts = table(cells, NEIGHBOUR_AVERAGE)
    R = np.random.default_rng(0).normal(size=len(cells)) * 5
    final, rounds = agree_rewards(R, links, counts, NEIGHBOUR_AVERAGE, 1e-13, 100000)
    n_i = np.array([len(lat.neighbours(i)) for i in range(len(cells))])
    target = (limit_weights(n_i) * R).sum()
    assert np.allclose(final, target, atol=1e-10)
    assert abs(target - R.mean()) > 1e-3  # ... which is not the plain mean
    assert 1 < rounds < 100000


@pytest.mark.parametrize("cells", [start_positions(5, 3).tolist(), ARM,
                                   [(-3, 0), (-2, 0), (-1, 0), (-1, 1), (-1, 2), (0, 2)]])
def test_pairwise_keeps_the_sum_and_reaches_the_exact_mean(cells):
    lat, links, counts = table(cells, PAIRWISE)
    R = np.random.default_rng(1).normal(size=len(cells)) * 5
    cur = R.reshape(-1, 1)
    for _ in range(30):
        cur = agreement_round(cur, links, counts, PAIRWISE)
        assert cur.sum() == pytest.approx(R.sum(), abs=1e-12)
    final, rounds = agree_rewards(R, links, counts, PAIRWISE, 1e-13, 100000)
    assert np.allclose(final, R.mean(), atol=1e-10)


def test_pairwise_phases_pair_each_module_at_most_once_with_floor_parity():
    # x = -1 is odd: in phase 0 (edges from even x) the module at -1 pairs leftwards with -2
    lat, links, counts = table([(-2, 0), (-1, 0), (0, 0), (1, 0)], PAIRWISE)
    # ids: 0 at -2, 1 at -1, 2 at 0, 3 at 1
    assert links[:, 0].tolist() == [1, 0, 3, 2]  # edges (-2,-1) and (0,1)
    assert links[:, 1].tolist() == [-1, 2, 1, -1]  # edge (-1,0)
    for phase in range(4):  # partners are symmetric
        for i, j in enumerate(links[:, phase]):
            if j >= 0:
                assert links[j, phase] == i


@pytest.mark.parametrize("scheme", [NEIGHBOUR_AVERAGE, PAIRWISE])
def test_round_map_power_matches_round_by_round_counts(scheme):
    """The engine's shortcut (W**r on the counts) equals r explicit rounds within 1e-9."""
    lat, links, counts = table(ARM, scheme)
    rng = np.random.default_rng(2)
    X = rng.integers(0, 6, size=(len(ARM), 500)).astype(float)  # counts of each module
    R = rng.normal(size=len(ARM))
    values = np.concatenate([R[:, None], X], axis=1)  # what a module node sends
    final_R, rounds = agree_rewards(R, links, counts, scheme, 1e-6, 2000)
    cur = values
    for _ in range(rounds):
        cur = agreement_round(cur, links, counts, scheme)
    assert (cur[:, 0] == final_R).all()  # rewards: bit for bit, so the round count agrees
    P = matrix_power(round_matrix(links, counts, scheme), rounds)
    assert np.abs(P @ X - cur[:, 1:]).max() < 1e-9


def test_convergence_rule_and_round_cap():
    lat, links, counts = table(ARM, NEIGHBOUR_AVERAGE)
    R = np.arange(len(ARM), dtype=float)
    final, rounds = agree_rewards(R, links, counts, NEIGHBOUR_AVERAGE, 1e-6, 7)
    assert rounds == 7  # the cap
    _, r_loose = agree_rewards(R, links, counts, NEIGHBOUR_AVERAGE, 1e-2, 100000)
    _, r_tight = agree_rewards(R, links, counts, NEIGHBOUR_AVERAGE, 1e-8, 100000)
    assert 7 < r_loose < r_tight
    # the last round is the first whose change is within tol
    cur = R.reshape(-1, 1)
    for r in range(1, r_loose + 1):
        nxt = agreement_round(cur, links, counts, NEIGHBOUR_AVERAGE)
        assert converged(cur, nxt, 1e-2) == (r == r_loose)
        cur = nxt


# --- average-theta's consensus step ----------------------------------------------------

def _numpy_consensus(cells, thetas, metropolis, diag=False):
    """The consensus step written plainly: the adjacency of the cells (faces, and corners
    with ``diag``), the weight matrix, and W @ theta."""
    pos = np.array(cells)
    n = len(pos)
    d = np.abs(pos[:, None, :] - pos[None, :, :])
    adj = (d.max(axis=2) == 1) if diag else (d.sum(axis=2) == 1)
    deg = adj.sum(axis=1)
    if metropolis:
        W = np.where(adj, 1.0 / (1.0 + np.maximum(deg[:, None], deg[None, :])), 0.0)
        W[np.arange(n), np.arange(n)] = 1.0 - W.sum(axis=1)
    else:
        W = (adj | np.eye(n, dtype=bool)) / (deg[:, None] + 1.0)
    return np.einsum("ij,jkl->ikl", W, thetas), W


@pytest.mark.parametrize("metropolis", [True, False])
@pytest.mark.parametrize("cells,diag", [(ARM, False), (start_positions(3, 2).tolist(), True),
                                        ([(0, 0)], False)])
def test_average_thetas_is_the_weight_matrix_times_theta(cells, diag, metropolis):
    """The engine's consensus step on a small lattice is W @ theta, W the Metropolis-Hastings
    matrix (symmetric, doubly stochastic: the mean of theta over the robot is kept) or
    the plain mean over each closed neighbourhood (which does not keep it)."""
    from agreeswarm.rules.agreement import average_thetas
    from agreeswarm.rules.state import Physics, Robot
    lat = Lattice(cells, steps=2, phys=Physics(connectivity=8 if diag else 4))
    n = lat.n
    thetas = np.random.default_rng(3).normal(size=(n, 256, 9))
    want, W = _numpy_consensus(cells, thetas, metropolis, diag)
    got = thetas.copy()
    average_thetas(Robot(lat.grid, lat.ox, lat.pos, lat.pos.copy(), lat.phys), got, metropolis)
    assert np.abs(got - want).max() < 1e-12
    assert np.allclose(W.sum(axis=1), 1.0)
    if metropolis:
        assert np.array_equal(W, W.T)
        assert np.abs(got.mean(axis=0) - thetas.mean(axis=0)).max() < 1e-12
    elif len(cells) > 1:
        assert np.abs(got.mean(axis=0) - thetas.mean(axis=0)).max() > 1e-3


@pytest.mark.parametrize("metropolis", [True, False])
def test_a_modules_consensus_step_is_the_engines_to_the_last_bit(metropolis):
    """A module stacks its own theta and its neighbours' in ascending id (consensus_of), as
    a module node does: the engine's value for it, bit for bit, for every module."""
    from agreeswarm.rules.agreement import average_thetas, consensus_of
    from agreeswarm.rules.state import Robot
    lat, links, counts = table(ARM, NEIGHBOUR_AVERAGE)
    thetas = np.random.default_rng(4).normal(size=(lat.n, 256, 9))
    engine = thetas.copy()
    average_thetas(Robot(lat.grid, lat.ox, lat.pos, lat.pos.copy()), engine, metropolis)
    for i in range(lat.n):
        ids = sorted([i, *links[i, :counts[i]].tolist()])
        got = consensus_of(thetas[ids], counts[ids], ids.index(i), metropolis)
        assert np.array_equal(got, engine[i]), i
