"""Agreement (the paper's Sect. 3 and Alg. 2): the arithmetic of every scheme, no I/O.

Two families, each a few compiled functions:

- **Rounds of averaging** (``neighbour-average``, ``pairwise``). A module's share of
  one round is ``neighbour_average`` (one exchange) or, for pairwise, ``pair_average``
  in each of four phases. A module node calls these on its own values and the ones
  its neighbours sent; ``round_into`` calls them for every module of a robot at once.
  So the swarm and the engine do the same arithmetic, value by value, and find the
  same last round. The engine needs no round-by-round work on the counts: a round is
  a linear map ``W`` of the robot, found by running one round on the identity, and r
  rounds are ``W**r`` (tests check it against explicit rounds to 1e-9).
- **Flooding** (``flood``, ``flood-mean``). Every module ends up holding every
  module's record and takes the weighted mean directly: ``weighted_mean`` and
  ``weighted_counts``, summed in ascending id. The central learner's exact means use
  the same two functions with unit weights, so flood-mean's values are the central
  ones to the last bit. ``flood_rounds`` is how many rounds the relay takes.
- **Averaging theta** (the condition ``average-theta``, not a scheme): one consensus
  round on theta after the GAPS updates, ``consensus_into`` over a module's closed
  neighbourhood in ascending id; ``average_thetas`` runs it for a whole robot.

Which scheme uses which is the table in ``schemes.py``.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from .codes import FLOOD, LINK_NEIGHBOURS, LINK_PAIRS, ROUNDS  # noqa: F401 (and imported from here)
from .lattice import OFFSETS, neighbours, occupant, pair_partner
from .state import leaf

MAX_LINKS = 8  # neighbours with 8-connectivity; pairwise phases likewise


def pair_phases(diag: bool) -> int:
    """Phases of a pairwise round: one per class of lattice edge (4, or 8 with corners)."""
    return 8 if diag else 4


@njit(cache=True, inline='always')
def neighbour_mean(values, i, d, table, n):
    """(x_i + sum_j x_j) / (n_i + 1) of column d over the rows ``table[i, :n]``."""
    s = values[i, d]
    for a in range(n):
        s += values[table[i, a], d]
    return s / (n + 1)


@njit(cache=True, inline='always')
def neighbour_average(values, i, table, n, out):
    """out[i] = (x_i + sum_j x_j) / (n_i + 1) over the rows ``table[i, :n]`` of ``values``.

    ``table[i]`` lists the neighbours in ascending id order. A module node passes its
    own row and its neighbours' rows stacked; the engine passes the whole robot. (Rows
    by index, not views: a round runs this for every module, hundreds of times.)
    """
    for d in range(values.shape[1]):
        out[i, d] = neighbour_mean(values, i, d, table, n)


@njit(cache=True, inline='always')
def pair_average(values, i, j, out):
    """out[i] is the mean of rows i and j: both ends of a pair take it (the paper's
    Eq. 5); symmetric bit for bit."""
    for d in range(values.shape[1]):
        out[i, d] = (values[i, d] + values[j, d]) / 2.0


@njit(cache=True)
def exchange_table(grid, ox, pos, links, diag):
    """Who talks to whom: (table (N, 8), counts (N,)).

    LINK_NEIGHBOURS: the neighbours (through faces, and corners when ``diag``) in
    ascending id order, ``counts[i]`` of them. LINK_PAIRS: the partner in each phase,
    or -1; ``counts[i]`` is the number of phases.
    """
    n = pos.shape[0]
    table = np.empty((n, MAX_LINKS), dtype=np.int64)
    counts = np.empty(n, dtype=np.int64)
    exchange_table_into(grid, ox, pos, links, diag, table, counts)
    return table, counts


@leaf
def exchange_table_into(grid, ox, pos, links, diag, table, counts):
    """``exchange_table`` into the caller's arrays (the engine's step exchanges)."""
    for i in range(table.shape[0]):
        for a in range(table.shape[1]):
            table[i, a] = -1
    phases = 8 if diag else 4
    for i in range(pos.shape[0]):
        if links == LINK_NEIGHBOURS:
            counts[i] = neighbours(grid, ox, pos, i, table[i], diag)
        else:
            for phase in range(phases):
                table[i, phase] = pair_partner(grid, ox, pos, i, phase)
            counts[i] = phases


@leaf
def round_into(values, table, counts, links, out, spare):
    """One synchronous round for every module (rows); the result goes to ``out``.

    ``spare`` is scratch of the same shape (pairwise needs it between phases).
    """
    n = values.shape[0]
    if links == LINK_NEIGHBOURS:
        for i in range(n):
            neighbour_average(values, i, table, counts[i], out)
        return
    # an even number of phases; after each the values sit in out, spare, out, ...
    src = values
    for phase in range(counts[0] if n else 0):
        dst = out if phase % 2 == 0 else spare
        for i in range(n):
            j = table[i, phase]
            if j >= 0:
                pair_average(src, i, j, dst)
            else:
                for d in range(src.shape[1]):
                    dst[i, d] = src[i, d]
        src = dst
    for i in range(n):
        for d in range(out.shape[1]):
            out[i, d] = spare[i, d]


@njit(cache=True)
def agreement_round(values, table, counts, links):
    """One synchronous round for every module; returns new values (rows are modules)."""
    out = np.empty_like(values)
    round_into(values, table, counts, links, out, np.empty_like(values))
    return out


@njit(cache=True, inline='always')
def _change(d, prev, new, i):
    """max(d, |R_i(r) - R_i(r-1)|): the stopping rule's measure, one module at a time."""
    v = abs(new[i, 0] - prev[i, 0])
    return v if v > d else d


@leaf
def converged(prev, new, tol):
    """MODEL.md's stopping rule on the rewards: max_i |R_i(r) - R_i(r-1)| <= tol. The
    rewards are a column (N, 1), as the rounds carry them."""
    d = 0.0
    for i in range(prev.shape[0]):
        d = _change(d, prev, new, i)
    return d <= tol


@leaf
def is_last_round(prev, new, r, tol, max_rounds):
    """Round r is the last: the rewards changed by at most tol, or r reached the cap."""
    return converged(prev, new, tol) or r >= max_rounds


@njit(cache=True, inline='always')
def _neighbour_round(values, table, counts, out, r, tol, max_rounds):
    """A round of neighbour-average on the rewards, each module's change measured as its
    value is made (a pass of its own over the robot made the round longer:
    docs/benchmarks.md, "a neighbour-average round"); is round r the last (as
    is_last_round)?"""
    d = 0.0
    for i in range(values.shape[0]):
        out[i, 0] = neighbour_mean(values, i, 0, table, counts[i])
        d = _change(d, values, out, i)
    return d <= tol or r >= max_rounds


@njit(cache=True, inline='always')
def _last_round(values, table, counts, links, out, spare, r, tol, max_rounds):
    """Round r from ``values`` into ``out``; is it the last? (Inlined, as is
    _neighbour_round: called, handing over their arrays one field at a time, they made
    a round longer: docs/benchmarks.md, "a neighbour-average round".)"""
    if links == LINK_NEIGHBOURS and values.shape[1] == 1:
        return _neighbour_round(values, table, counts, out, r, tol, max_rounds)
    round_into(values, table, counts, links, out, spare)
    return is_last_round(values, out, r, tol, max_rounds)


@leaf
def _rounds(a, b, spare, table, counts, links, tol, max_rounds):
    """Rounds from ``a`` until the last, two a turn (a to b and back: no arrays change
    places); returns their number. The result is in b when it is odd, else in a."""
    r = 0
    while True:
        r += 1
        if _last_round(a, table, counts, links, b, spare, r, tol, max_rounds):
            return r
        r += 1
        if _last_round(b, table, counts, links, a, spare, r, tol, max_rounds):
            return r


@njit(cache=True)
def agree_rewards(R, table, counts, links, tol, max_rounds):
    """Run rounds on the rewards until they converge or hit the cap; return (R, rounds)."""
    a = R.reshape(-1, 1).copy()
    b = np.empty_like(a)
    rounds = _rounds(a, b, np.empty_like(a), table, counts, links, tol, max_rounds)
    return (b if rounds % 2 else a)[:, 0].copy(), rounds


@njit(cache=True)
def round_matrix(table, counts, links):
    """W with one round = W @ values, built by running the round on the identity."""
    return agreement_round(np.eye(table.shape[0]), table, counts, links)


@njit(cache=True)
def _matmul(A, B):
    """A @ B for matrices >= 0, each entry summed over k in order from zero (a loop keeps
    SciPy's BLAS out of the dependencies). Four rows at a time read a row of B once for
    the four; a k at which all four A[i, k] are zero is left out, and a zero one among
    them adds zero, which changes nothing."""
    n, m = A.shape[0], B.shape[1]
    out = np.zeros((n, m))
    for i in range(0, n - n % 4, 4):
        for k in range(A.shape[1]):
            a0, a1, a2, a3 = A[i, k], A[i + 1, k], A[i + 2, k], A[i + 3, k]
            if a0 != 0.0 or a1 != 0.0 or a2 != 0.0 or a3 != 0.0:
                for j in range(m):
                    b = B[k, j]
                    out[i, j] += a0 * b
                    out[i + 1, j] += a1 * b
                    out[i + 2, j] += a2 * b
                    out[i + 3, j] += a3 * b
    for i in range(n - n % 4, n):
        for k in range(A.shape[1]):
            a = A[i, k]
            if a != 0.0:
                for j in range(m):
                    out[i, j] += a * B[k, j]
    return out


@njit(cache=True)
def matrix_power(W, r):
    """W**r by repeated squaring. The first factor is taken as it is (the identity times
    it is it, to the bit), and the square after the last is not made."""
    result = np.eye(W.shape[0])
    base = W.copy()
    first = True
    while r > 0:
        if r & 1:
            result = base.copy() if first else _matmul(result, base)
            first = False
        r >>= 1
        if r > 0:
            base = _matmul(base, base)
    return result


@njit(cache=True)
def mix_counts(P, C, N_o, rows, out_C, out_N):
    """out[i] = sum_j P[i, j] counts[j] on ``rows``: the result of the agreement rounds P
    stands for. Each sum runs over ascending j from zero; the terms of a zero count are
    left out and those of a zero P[i, j] kept: adding a zero changes nothing, as P and
    the counts are >= 0. Other rows of ``out`` are left as they are."""
    n, n_act = C.shape[0], C.shape[2]
    PT = np.ascontiguousarray(P.T)  # PT[j]: column j of P, what module j's counts get
    acc = np.empty((n_act + 1, n))  # acc[a, i]: out_C[i, o, a]; acc[n_act, i]: out_N[i, o]
    for o in rows:
        acc[:] = 0.0
        for j in range(n):
            if N_o[j, o] != 0.0:  # else module j's row is zero
                for a in range(n_act + 1):
                    c = C[j, o, a] if a < n_act else N_o[j, o]
                    if c != 0.0:
                        for i in range(n):
                            acc[a, i] += PT[j, i] * c
        for i in range(n):
            for a in range(n_act):
                out_C[i, o, a] = acc[a, i]
            out_N[i, o] = acc[n_act, i]


def limit_weights(neighbour_counts) -> np.ndarray:
    """Where neighbour-average converges: weights (n_i + 1) / sum (n_j + 1)."""
    w = np.asarray(neighbour_counts, dtype=float) + 1.0
    return w / w.sum()


# --- exact means: the central learner and flooding -----------------------------------

@njit(cache=True)
def weighted_mean(values, w):
    """sum_j w_j x_j / sum_j w_j, summed in id order. Unit weights give the plain mean."""
    s = 0.0
    W = 0.0
    for j in range(values.shape[0]):
        s += w[j] * values[j]
        W += w[j]
    return s / W


@njit(cache=True)
def weighted_counts(C, N_o, w, rows, scale, out_C, out_N):
    """out = scale * sum over modules j (in id order) of w_j counts_j, on ``rows`` only.

    Each entry's sum runs over ascending j from zero, as ever; the modules are the outer
    loop, so that module j's counts are read in the order they lie in memory (a loop over
    j innermost read one value from each module's table in turn)."""
    n_act = C.shape[2]
    acc = np.zeros((rows.shape[0], n_act + 1))  # acc[q, a]: row rows[q]; acc[q, n_act]: N_o
    for j in range(C.shape[0]):
        wj = w[j]
        for q in range(rows.shape[0]):
            o = rows[q]
            for a in range(n_act):
                acc[q, a] += wj * C[j, o, a]
            acc[q, n_act] += wj * N_o[j, o]
    for q in range(rows.shape[0]):
        o = rows[q]
        for a in range(n_act):
            out_C[o, a] = acc[q, a] * scale
        out_N[o] = acc[q, n_act] * scale


@njit(cache=True)
def mean_of(values):
    """The true mean of the rewards: what `common-reward` and `centralized` are given."""
    return weighted_mean(values, np.ones(values.shape[0]))


@njit(cache=True)
def central_counts(C, N_o, rows, summed, out_C, out_N):
    """The central learner's counts: the mean over modules, or (``summed``) the sum."""
    n = C.shape[0]
    weighted_counts(C, N_o, np.ones(n), rows, 1.0 if summed else 1.0 / n, out_C, out_N)


@njit(cache=True)
def flood_weights(counts, unit):
    """Each module's weight in a flood: n_j + 1 (the limit of neighbour-average), or 1."""
    w = np.ones(counts.shape[0])
    if not unit:
        for j in range(counts.shape[0]):
            w[j] = counts[j] + 1.0
    return w


@njit(cache=True)
def flood_rounds(grid, ox, pos, diag):
    """Rounds a flood takes on this configuration: the diameter of the face-neighbour
    graph plus one (0 for a lone module).

    Module i holds every record after ecc(i) rounds (its eccentricity) and tells its
    neighbours so in round ecc(i) + 1; a link closes once both ends have said so, and
    a module ends when all its links are closed: at max(ecc(i), ecc(k) of its
    neighbours) + 1. The last to end does so at diameter + 1.
    """
    n = pos.shape[0]
    if n <= 1:
        return 0
    dist = np.empty(n, dtype=np.int64)
    queue = np.empty(n, dtype=np.int64)
    diameter = 0
    for s in range(n):
        dist[:] = -1
        dist[s] = 0
        queue[0] = s
        head, tail = 0, 1
        while head < tail:
            j = queue[head]
            head += 1
            for k in range(1, 9, 1 if diag else 2):
                m = occupant(grid, ox, pos[j, 0] + OFFSETS[k, 0], pos[j, 1] + OFFSETS[k, 1])
                if m >= 0 and dist[m] < 0:
                    dist[m] = dist[j] + 1
                    if dist[m] > diameter:
                        diameter = dist[m]
                    queue[tail] = m
                    tail += 1
    return diameter + 1


# --- the engine's kernel: a whole robot's agreement at the end of an episode --------------


@njit(cache=True)
def flood_scale(w):
    """1 / sum_j w_j: the factor on a flood's summed counts (1 / N for unit weights)."""
    W = 0.0
    for j in range(w.shape[0]):
        W += w[j]
    return 1.0 / W


@njit(cache=True)
def agree_end(robot, rules, counts, local, rows, with_counts, out_R):
    """Every module's end-of-episode agreement on its final configuration.

    Writes the agreed rewards into ``out_R`` and, ``with_counts``, the agreed counts
    into ``counts.C_agreed`` / ``N_agreed`` on ``rows`` (those anyone saw; other rows
    are left as they are). A flood gives every module the same counts: they are written
    once, into row 0. Returns the rounds: where MODEL.md's rule stopped (rounds family),
    or when the last module ended its relay (flood family).
    """
    diag = robot.phys.connectivity == 8
    if rules.family == ROUNDS:
        table, n_links = exchange_table(robot.grid, robot.ox, robot.pos, rules.links, diag)
        R, rounds = agree_rewards(local, table, n_links, rules.links, rules.tol,
                                  rules.max_rounds)
        out_R[:] = R
        if with_counts:
            P = matrix_power(round_matrix(table, n_links, rules.links), rounds)
            mix_counts(P, counts.C, counts.N_o, rows, counts.C_agreed, counts.N_agreed)
        return rounds
    table, n_links = exchange_table(robot.grid, robot.ox, robot.pos, LINK_NEIGHBOURS, diag)
    w = flood_weights(n_links, rules.unit_weights)
    out_R[:] = weighted_mean(local, w)
    if with_counts:
        weighted_counts(counts.C, counts.N_o, w, rows, flood_scale(w), counts.C_agreed[0],
                        counts.N_agreed[0])
    return flood_rounds(robot.grid, robot.ox, robot.pos, diag)


# --- averaging theta: average-theta's consensus step (decentralized SGD) ------------------

@njit(cache=True, inline='always')
def closed_neighbourhood(i, links, n, out):
    """Module i and its n neighbours ``links[:n]`` (ascending ids) into ``out``, in
    ascending id; returns i's place among them."""
    q, k = 0, -1
    for a in range(n):
        if k < 0 and links[a] > i:
            k, out[q] = q, i
            q += 1
        out[q] = links[a]
        q += 1
    if k < 0:
        k, out[q] = q, i
    return k


@njit(cache=True, inline='always')
def consensus_weights(degrees, k, m, metropolis, w):
    """The weights of a closed neighbourhood of m modules (ascending id, the module itself
    at k; ``degrees``: each one's neighbour count n_j). Metropolis-Hastings: 1 / (1 +
    max(n_i, n_j)) for each neighbour j, and 1 minus their sum (ascending) for itself, so
    that the robot's matrix is symmetric and doubly stochastic; or the plain mean, 1 / m."""
    if not metropolis:
        for q in range(m):
            w[q] = 1.0 / m
        return
    s = 0.0
    for q in range(m):
        if q != k:
            w[q] = 1.0 / (1.0 + max(degrees[k], degrees[q]))
            s += w[q]
    w[k] = 1.0 - s


@leaf
def consensus_into(thetas, members, degrees, k, m, metropolis, w, out):
    """out = sum over the closed neighbourhood (the rows ``members[:m]`` of ``thetas``, in
    ascending id) of w_j theta_j, each entry summed in that order from zero. The engine
    passes the whole robot's thetas, a module node its own and its neighbours' stacked:
    the same arithmetic, bit for bit. ``w``: room for the m weights."""
    consensus_weights(degrees, k, m, metropolis, w)
    for o in range(out.shape[0]):
        for a in range(out.shape[1]):
            s = 0.0
            for q in range(m):
                s += w[q] * thetas[members[q], o, a]
            out[o, a] = s


@njit(cache=True)
def consensus_of(thetas, degrees, k, metropolis):
    """A module's theta after the consensus step: ``thetas`` (m, 256, 9) are its closed
    neighbourhood's in ascending id, itself at k, with their neighbour counts ``degrees``."""
    m = thetas.shape[0]
    out = np.empty(thetas.shape[1:])
    consensus_into(thetas, np.arange(m), degrees, k, m, metropolis, np.empty(m), out)
    return out


@njit(cache=True)
def average_thetas(robot, theta, metropolis):
    """Every module's consensus step on the final configuration (neighbours through faces,
    and corners with 8-connectivity), all at once from the thetas after every update."""
    table, n_links = exchange_table(robot.grid, robot.ox, robot.pos, LINK_NEIGHBOURS,
                                    robot.phys.connectivity == 8)
    out = np.empty_like(theta)
    members = np.empty(MAX_LINKS + 1, np.int64)
    degrees = np.empty(MAX_LINKS + 1, np.int64)
    w = np.empty(MAX_LINKS + 1)
    for i in range(theta.shape[0]):
        k = closed_neighbourhood(i, table[i], n_links[i], members)
        m = n_links[i] + 1
        for q in range(m):
            degrees[q] = n_links[members[q]]
        consensus_into(theta, members, degrees, k, m, metropolis, w, out[i])
    theta[:] = out
