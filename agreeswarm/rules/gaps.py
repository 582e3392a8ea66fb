"""GAPS: the Boltzmann table policy, action choice and the update (the paper's Alg. 1).

One implementation, used by the engine's compiled loop and by each module node.
``theta`` is a (256, 9) table; counts are ``C`` (256, 9) and ``N_o`` (256,).
"""
from __future__ import annotations

import ctypes

import llvmlite.binding as llvm
import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.core import cgutils
from numba.extending import intrinsic

from . import streams
from .conditions import condition
from .lattice import N_ACT, N_OBS
from .state import leaf

# np.exp in Numba calls the C library's exp, on glibc a wrapper (errno on overflow and
# underflow) around the exp itself, __exp_finite: the wrapper is a share of an agree-all
# run worth saving (docs/benchmarks.md, "glibc's exp wrapper"). policy_row calls exp
# itself, by a name of its own: the same function, bit for bit (its arguments are <= 0
# and finite, where the wrapper only returns its result). Without glibc's name, the C
# library's exp.


def _exp_address() -> int:
    libc = ctypes.CDLL(None)
    try:
        find = libc.dlvsym
    except AttributeError:  # not glibc
        find = None
    if find is not None:
        find.restype, find.argtypes = ctypes.c_void_p, [ctypes.c_void_p] + [ctypes.c_char_p] * 2
        addr = find(None, b"__exp_finite", b"GLIBC_2.15")
        if addr:
            return addr
    return ctypes.cast(libc.exp, ctypes.c_void_p).value


llvm.add_symbol("agreeswarm_exp", _exp_address())


@intrinsic
def c_exp(typingctx, x):
    """exp(x) of the C library (the process's current ``exp``)."""
    def codegen(context, builder, sig, args):
        fnty = ir.FunctionType(ir.DoubleType(), [ir.DoubleType()])
        fn = cgutils.get_or_insert_function(builder.module, fnty, "agreeswarm_exp")
        fn.attributes.add("nounwind")
        return builder.call(fn, args)
    return types.float64(types.float64), codegen


@leaf
def policy_row(theta_row, beta, out):
    """pi(. | o) = exp(beta (theta - max theta)) normalised, summed over a = 0..8 in order."""
    m = theta_row[0]
    for a in range(1, theta_row.shape[0]):
        if theta_row[a] > m:
            m = theta_row[a]
    s = 0.0
    for a in range(theta_row.shape[0]):
        out[a] = c_exp(beta * (theta_row[a] - m))
        s += out[a]
    for a in range(theta_row.shape[0]):
        out[a] /= s


@njit(cache=True, inline='always')
def sample(p, u):
    """The first a with u < cumsum(p)[a]; u is one draw of the module's stream."""
    c = 0.0
    for a in range(p.shape[0]):
        c += p[a]
        if u < c:
            return a
    return p.shape[0] - 1  # u within rounding of 1: the last action


@njit(cache=True)
def choose_action(theta_row, beta, u):
    """An action drawn from pi(. | o) with the draw ``u``."""
    p = np.empty(theta_row.shape[0])
    policy_row(theta_row, beta, p)
    return sample(p, u)


@leaf
def cached_action(theta, pi, known, beta, k, o, u):
    """An action of table k in o, drawn with ``u`` from pi(. | o), which stays fixed for
    an episode: worked out on the first visit to o, kept in ``pi[k, o]`` (``known[k, o]``
    set) and read from there after. The arrays are a Learners' (one by one: a copy of
    the tuple would cost a reference count per array). The caller clears ``known``
    whenever theta or beta changes."""
    if not known[k, o]:
        policy_row(theta[k, o], beta, pi[k, o])
        known[k, o] = True
    return sample(pi[k, o], u)


@njit(cache=True)
def gaps_update(theta, C, N_o, R, alpha, beta, pi=None, known=None, rows=None):
    """theta(o, a) += alpha R (C(o, a) - pi(o, a) N(o)), in place.

    Rows with N(o) = 0 change by exactly zero, so they are skipped; ``rows`` (ascending)
    names the only rows that may have N(o) > 0, and the others are not read. ``pi`` is
    that of the theta and beta which generated the episode (each row is read before it
    is written): taken from the episode's cache (``cached_action``) where ``known``,
    worked out again otherwise.
    """
    _update_rows(theta, C, N_o, R, alpha, beta, pi, known, rows, np.empty(theta.shape[1]))


@leaf
def _update_rows(theta, C, N_o, R, alpha, beta, pi, known, rows, p):
    """gaps_update's loop over the rows (``p``: room for a row of pi)."""
    for r in range(theta.shape[0] if rows is None else rows.shape[0]):
        o = r if rows is None else rows[r]
        n = N_o[o]
        if n == 0.0:
            continue
        if known is not None and known[o]:
            row = pi[o]
        else:
            policy_row(theta[o], beta, p)
            row = p
        for a in range(theta.shape[1]):
            theta[o, a] += alpha * R * (C[o, a] - row[a] * n)


def schedule(start: float, end: float, episodes: int, e: int) -> float:
    """Linear schedule v(e) = start + (end - start) min(e / K, 1); K <= 0 means 'at end'."""
    frac = 1.0 if episodes <= 0 else min(e / episodes, 1.0)
    return start + (end - start) * frac


def rates(cfg, e: int, scaled: bool | None = None) -> tuple[float, float]:
    """(alpha used in the update, beta) of episode e of the run ``cfg`` (a RunConfig);
    conditions with ``scaled_alpha`` (agree-all) multiply alpha by ``alpha_scale``
    (``scaled``: the condition's scaled_alpha, when the caller has looked it up)."""
    alpha = schedule(cfg.alpha_start, cfg.alpha_end, cfg.alpha_episodes, e)
    if condition(cfg.condition).scaled_alpha if scaled is None else scaled:
        alpha *= cfg.alpha_scale
    return alpha, schedule(cfg.beta_start, cfg.beta_end, cfg.beta_episodes, e)


def init_theta(rng: np.random.Generator, scale: float = 0.01) -> np.ndarray:
    """Small random numbers: uniform on [0, scale) (MODEL.md choice: 0.01)."""
    return rng.random((N_OBS, N_ACT)) * scale


def initial_theta(cfg, i: int) -> np.ndarray:
    """Module i's starting theta: its own stream, or the shared one (a condition with
    one shared theta, or ``cfg.shared_init``)."""
    if condition(cfg.condition).shared_theta or cfg.shared_init:
        return init_theta(streams.shared(cfg.seed), cfg.init_scale)
    return init_theta(streams.module_init(cfg.seed, i), cfg.init_scale)


def initial_thetas(cfg) -> np.ndarray:
    """(tables, 256, 9): one table when the condition shares theta, else one per module."""
    if condition(cfg.condition).shared_theta:
        return initial_theta(cfg, 0)[None].copy()
    return np.stack([initial_theta(cfg, i) for i in range(cfg.modules)])


def log_likelihood(theta: np.ndarray, beta: float, observations, actions) -> float:
    """log prod_t pi(a_t | o_t); for tests of the update against its derivative."""
    total = 0.0
    p = np.empty(N_ACT)
    for o, a in zip(observations, actions):
        policy_row(theta[o], beta, p)
        total += float(np.log(p[a]))
    return total
