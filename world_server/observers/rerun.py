"""The Rerun recording (``--rerun``): the lattice step by step in the episodes it draws, each
module's books, and each episode's row."""
from __future__ import annotations


class Rerun:
    def __init__(self, rec):
        self.rec = rec

    def step(self, s) -> None:
        self.rec.rerun.step(s.e, s.t, s.before, s.after, s.acts, s.moved)

    def episode(self, d) -> None:
        rec = self.rec  # each module's books before the row: it may send what it holds
        rec.rerun.modules(d.e, rounds=d.module_rounds, restarts=d.restarts)
        rec.write_rerun(d.e, d.e + 1, [d.step_ms])

    def close(self) -> None:
        pass  # the recorder closes its files


def of(world):
    return Rerun(world.rec) if world.rec.rerun else None
