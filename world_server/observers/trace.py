"""trace.jsonl (``--trace``): a line per step, then the episode's end line."""
from __future__ import annotations


class Trace:
    def __init__(self, writer):
        self.w = writer  # the recorder's TraceWriter, which owns the file

    def step(self, s) -> None:
        if s.t == 0:  # an episode begins: the lines of one dropped (run again) go
            self.w.drop()
        self.w.step(s.e, s.t, s.before, s.obs, s.acts, s.order, s.moved)

    def episode(self, d) -> None:
        self.w.end(d.e, d.final, d.local, d.used)

    def close(self) -> None:
        pass  # the recorder closes its files


def of(world):
    return Trace(world.rec.trace) if world.rec.trace is not None else None
