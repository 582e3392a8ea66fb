"""Agreement (the paper's Sect. 3 and Alg. 2), both schemes of MODEL.md.

A module's share of one round is ``neighbour_average`` (one exchange) or, for
``pairwise``, ``pair_average`` in each of four phases. A module node calls these
on its own values and the ones its neighbours sent; ``agreement_round`` calls them
for every module of a robot at once. So the swarm and the engine do the same
arithmetic, value by value, and decide convergence on identical rewards.

The counts need no round-by-round work in the engine: a round is a linear map
``W`` of the robot (rows: modules), found by running one round on the identity,
and r rounds are ``W**r``. Applying that to the counts matches r explicit rounds
to rounding error (tests check 1e-9).
"""
from __future__ import annotations

import numpy as np
from numba import njit

from .lattice import face_neighbours, pair_partner

SCHEMES = ("neighbour-average", "pairwise")
NEIGHBOUR_AVERAGE, PAIRWISE = 0, 1
PHASES = {NEIGHBOUR_AVERAGE: 1, PAIRWISE: 4}


@njit(cache=True)
def neighbour_average(values, i, nbrs, n, out):
    """out = (x_i + sum_j x_j) / (n_i + 1) over rows ``nbrs[:n]`` of ``values``.

    ``nbrs`` lists the neighbours in ascending id order. A module node passes its
    own row and its neighbours' rows stacked; the engine passes the whole robot.
    """
    for d in range(values.shape[1]):
        s = values[i, d]
        for a in range(n):
            s += values[nbrs[a], d]
        out[d] = s / (n + 1)


@njit(cache=True)
def pair_average(values, i, j, out):
    """Both ends of a pair take their mean (the paper's Eq. 5); symmetric bit for bit."""
    for d in range(values.shape[1]):
        out[d] = (values[i, d] + values[j, d]) / 2.0


@njit(cache=True)
def exchange_table(grid, ox, pos, scheme):
    """Who talks to whom in a round: (table (N, 4), counts (N,)).

    neighbour-average: face neighbours in ascending id order. pairwise: the partner
    in each of the four phases, or -1.
    """
    n = pos.shape[0]
    table = np.full((n, 4), -1, dtype=np.int64)
    counts = np.zeros(n, dtype=np.int64)
    for i in range(n):
        if scheme == NEIGHBOUR_AVERAGE:
            counts[i] = face_neighbours(grid, ox, pos, i, table[i])
        else:
            for phase in range(4):
                table[i, phase] = pair_partner(grid, ox, pos, i, phase)
            counts[i] = 4
    return table, counts


@njit(cache=True)
def round_into(values, table, counts, scheme, out, spare):
    """One synchronous round for every module (rows); the result goes to ``out``.

    ``spare`` is scratch of the same shape (pairwise needs it between phases).
    """
    n = values.shape[0]
    if scheme == NEIGHBOUR_AVERAGE:
        for i in range(n):
            neighbour_average(values, i, table[i], counts[i], out[i])
        return
    # four phases; after phases 0, 1, 2, 3 the values sit in out, spare, out, spare
    src = values
    for phase in range(4):
        dst = out if phase % 2 == 0 else spare
        for i in range(n):
            j = table[i, phase]
            if j >= 0:
                pair_average(src, i, j, dst[i])
            else:
                dst[i] = src[i]
        src = dst
    out[:] = spare


@njit(cache=True)
def agreement_round(values, table, counts, scheme):
    """One synchronous round for every module; returns new values (rows are modules)."""
    out = np.empty_like(values)
    round_into(values, table, counts, scheme, out, np.empty_like(values))
    return out


@njit(cache=True)
def converged(prev, new, tol):
    """MODEL.md's stopping rule on the rewards: max_i |R_i(r) - R_i(r-1)| <= tol."""
    d = 0.0
    for i in range(prev.shape[0]):
        v = abs(new[i] - prev[i])
        if v > d:
            d = v
    return d <= tol


@njit(cache=True)
def is_last_round(prev, new, r, tol, max_rounds):
    """Round r is the last: the rewards changed by at most tol, or r reached the cap."""
    return converged(prev, new, tol) or r >= max_rounds


@njit(cache=True)
def agree_rewards(R, table, counts, scheme, tol, max_rounds):
    """Run rounds on the rewards until they converge or hit the cap; return (R, rounds)."""
    cur = R.reshape(-1, 1).copy()
    nxt = np.empty_like(cur)
    spare = np.empty_like(cur)
    rounds = 0
    while True:
        round_into(cur, table, counts, scheme, nxt, spare)
        rounds += 1
        done = is_last_round(cur[:, 0], nxt[:, 0], rounds, tol, max_rounds)
        cur, nxt = nxt, cur
        if done:
            break
    return cur[:, 0].copy(), rounds


@njit(cache=True)
def round_matrix(table, counts, scheme):
    """W with one round = W @ values, built by running the round on the identity."""
    return agreement_round(np.eye(table.shape[0]), table, counts, scheme)


@njit(cache=True)
def _matmul(A, B):
    # small matrices; a loop keeps SciPy's BLAS out of the dependencies
    out = np.zeros((A.shape[0], B.shape[1]))
    for i in range(A.shape[0]):
        for k in range(A.shape[1]):
            a = A[i, k]
            if a != 0.0:
                for j in range(B.shape[1]):
                    out[i, j] += a * B[k, j]
    return out


@njit(cache=True)
def matrix_power(W, r):
    """W**r by repeated squaring."""
    result = np.eye(W.shape[0])
    base = W.copy()
    while r > 0:
        if r & 1:
            result = _matmul(result, base)
        base = _matmul(base, base)
        r >>= 1
    return result


def limit_weights(neighbour_counts) -> np.ndarray:
    """Where neighbour-average converges: weights (n_i + 1) / sum (n_j + 1)."""
    w = np.asarray(neighbour_counts, dtype=float) + 1.0
    return w / w.sum()
