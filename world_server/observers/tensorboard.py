"""TensorBoard's event files (``--tensorboard``): each episode's row as scalars, and the end
configuration as an image every K episodes."""
from __future__ import annotations

import numpy as np


class TensorBoard:
    def __init__(self, rec):
        self.rec = rec

    def step(self, s) -> None:
        pass

    def episode(self, d) -> None:
        self.rec.write_tensorboard(d.e, d.e + 1, np.asarray(d.final)[None], [d.step_ms])

    def close(self) -> None:
        pass  # the recorder closes its files


def of(world):
    return TensorBoard(world.rec) if world.rec.tb else None
