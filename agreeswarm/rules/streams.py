"""The random streams of MODEL.md, all numpy PCG64 seeded from one run seed S.

| stream              | seed           | draws                                      |
|---------------------|----------------|--------------------------------------------|
| module i, init      | [S, 0, i, 0]   | theta_i = random((256, 9)) * 0.01           |
| module i, actions   | [S, 0, i, 1]   | one random() per timestep                   |
| world               | [S, 1]         | one permutation(N) per timestep             |
| shared              | [S, 2]         | the one shared theta                        |
| test episode k      | [S, 3, k]      | per step: permutation(N), then random(N)    |

Drawing a whole episode at once (``random(T)``, or ``permuted`` over T rows) gives
exactly the numbers of T single draws; tests check it, so the swarm, which draws
step by step, and the engine, which draws in blocks, see the same numbers.
"""
from __future__ import annotations

import numpy as np


def module_init(seed: int, i: int) -> np.random.Generator:
    return np.random.default_rng([seed, 0, i, 0])


def module_actions(seed: int, i: int) -> np.random.Generator:
    return np.random.default_rng([seed, 0, i, 1])


def world(seed: int) -> np.random.Generator:
    return np.random.default_rng([seed, 1])


def shared(seed: int) -> np.random.Generator:
    return np.random.default_rng([seed, 2])


def test_episode(seed: int, k: int) -> np.random.Generator:
    return np.random.default_rng([seed, 3, k])


def orders(rng: np.random.Generator, n: int, steps: int) -> np.ndarray:
    """``steps`` arbitration orders: the same numbers as ``steps`` calls of permutation(n)."""
    return rng.permuted(np.tile(np.arange(n, dtype=np.int64), (steps, 1)), axis=1)
