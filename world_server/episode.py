"""One episode's physics as the world server runs it, a step at a time (no I/O): the
lattice, the world's orders, and what each module hears of its moves.

It calls the one implementation of each rule (``lattice.py``, ``agreement.py``), as
the engine does for a whole episode at once."""
from __future__ import annotations

import numpy as np

from agreeswarm.rules.agreement import LINK_NEIGHBOURS, exchange_table, mean_of
from agreeswarm.rules.lattice import Lattice, local_rewards, start_positions


class Episode:
    """Episode ``e``: ``observe`` a step, ``step`` it with the actions, then ``end`` it.

    ``dx``, ``missed`` and ``links`` are each module's outcome of the step before: what
    the next obs or end carries to it."""

    def __init__(self, cfg, cond, scheme, orders: np.ndarray, alpha: float, beta: float):
        n = cfg.modules
        self.cond, self.scheme, self.orders = cond, scheme, orders
        self.alpha, self.beta = alpha, beta
        self.start = start_positions(*cfg.shape)
        self.lat = Lattice(self.start, cfg.steps, cfg.physics())
        self.dx, self.missed = np.zeros(n, dtype=np.int64), np.zeros(n, dtype=bool)
        self.links: list = [[]] * n
        self.before = self.obs = self.local = None

    def observe(self) -> np.ndarray:
        """Every module's observation at the start of the step."""
        self.obs, self.before = self.lat.observations(), self.lat.pos.copy()
        return self.obs

    def step(self, t: int, acts: np.ndarray) -> np.ndarray:
        """Step t with ``acts`` (-1: a missed action, the module stays) in the world's
        order; which modules moved."""
        moved = self.lat.step(acts, self.orders[t])
        self.dx, self.missed = self.lat.pos[:, 0] - self.before[:, 0], acts < 0
        if self.cond.step_exchanges:
            self.links = self.exchange_links()
        return moved

    def end(self) -> tuple[np.ndarray, float | None, list]:
        """(each module's local reward, the true mean when the condition is given it, each
        module's links for the agreement at the end, or for the consensus step)."""
        cond = self.cond
        self.local = local_rewards(self.lat.pos, self.start)
        mean = float(mean_of(self.local)) if cond.needs_mean else None
        if cond.agrees_at_end or cond.step_exchanges:
            links = self.exchange_links()
        elif cond.average_theta:  # the consensus step: the lattice neighbours, any scheme
            links = self.exchange_links(LINK_NEIGHBOURS)
        else:
            links = [[]] * len(self.local)
        return self.local, mean, links

    def exchange_links(self, kind: int | None = None) -> list[list[int]]:
        """Each module's links for its scheme (or of ``kind``): neighbours, or pairwise
        partners."""
        lat = self.lat
        table, counts = exchange_table(lat.grid, lat.ox, lat.pos,
                                       self.scheme.links if kind is None else kind,
                                       lat.phys.connectivity == 8)
        return [table[i, :counts[i]].tolist() for i in range(len(counts))]


def warm_up() -> None:
    """Load the compiled rules now, not in the first episode's critical path."""
    lat = Lattice(start_positions(2, 1), 1)
    lat.step(np.zeros(2, dtype=np.int64), np.arange(2))
    lat.observations(), local_rewards(lat.pos, lat.pos), mean_of(np.zeros(2))
    for links in (0, 1):
        exchange_table(lat.grid, lat.ox, lat.pos, links, False)
