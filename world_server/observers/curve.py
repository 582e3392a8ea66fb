"""curve.csv, the run's columns (summary.json and the other observers read them), and the
progress bar: a row per episode."""
from __future__ import annotations

import numpy as np


class Curve:
    def __init__(self, rec):
        self.rec = rec

    def step(self, s) -> None:
        pass

    def episode(self, d) -> None:
        rec = self.rec
        end = rec.add(d.e, np.asarray(d.local)[None], np.asarray(d.used)[None], [d.alpha],
                      [d.beta], [d.rounds])
        if rec.curve:
            rec.curve.rows(d.e, *rec.rows(d.e, end))
        rec.advance(d.e, end)

    def close(self) -> None:
        pass  # the recorder closes its files


def of(world):
    return Curve(world.rec)
