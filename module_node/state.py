"""A module's own state folder: its theta and action stream at the start of episodes.

A module saves what it needs to run episode e again, bit for bit, when it starts
episode e (after its update for e - 1): ``ep-<e>.npz``, written atomically with the
run's id. So a restarted module, or a module whose world asks it to go back, runs the
episode again exactly as before. It keeps the episodes from the last two multiples
of the world's checkpoint interval on, which the world's own checkpoints never
predate. A module on another machine shares no disk with the world: its folder is
its own (``swarm module --state DIR``).
"""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from agreeswarm.files.checkpoint import Checkpoint, CheckpointError

FILE = re.compile(r"^ep-(\d+)\.npz$")


class StateError(RuntimeError):
    """A state folder that cannot be used: of another run, or without the episode asked."""


class ModuleStates:
    def __init__(self, folder: str | Path, i: int):
        self.dir, self.i = Path(folder), i

    def episodes(self) -> list[int]:
        if not self.dir.is_dir():
            return []
        return sorted(int(m.group(1)) for p in self.dir.iterdir() if (m := FILE.match(p.name)))

    def check(self, run_id: str, config: dict) -> None:
        """Refuse a folder that holds another run's states (or another module's)."""
        eps = self.episodes()
        if not eps:
            return
        c = self._load(eps[-1])
        if c.meta.get("run") != run_id or c.meta.get("module") != self.i:
            raise StateError(f"module {self.i}: the state in {self.dir} is from another run "
                             f"(run {c.meta.get('run')}, module {c.meta.get('module')}; this is "
                             f"run {run_id}, module {self.i})")
        diff = c.differences(config)
        if diff:
            raise StateError(f"module {self.i}: the state in {self.dir} has other settings: "
                             f"{'; '.join(diff)}")

    def save(self, e: int, run_id: str, config: dict, theta: np.ndarray, rng_state: dict,
             every: int) -> None:
        self.dir.mkdir(parents=True, exist_ok=True)
        # every episode: atomic against a crash of this process, not of the machine
        Checkpoint(e, config, {"run": run_id, "module": self.i, "actions": rng_state},
                   {"theta": theta}).save(self.dir / f"ep-{e}.npz", durable=False)
        # the world may go back to the episode under way (e - 1, if I have finished it),
        # or to one of its last two checkpoints
        keep = (e // every - 1) * every if every else e - 1
        for old in self.episodes():
            if old < keep:
                (self.dir / f"ep-{old}.npz").unlink(missing_ok=True)

    def load(self, e: int) -> tuple[np.ndarray, dict]:
        """(theta, action stream state) at the start of episode e."""
        if e not in self.episodes():
            have = self.episodes()
            raise StateError(f"module {self.i}: {self.dir} holds no state for episode {e} "
                             f"(it has {', '.join(map(str, have)) or 'none'})")
        c = self._load(e)
        return c.arrays["theta"], c.meta["actions"]

    def _load(self, e: int) -> Checkpoint:
        try:
            return Checkpoint.load(self.dir / f"ep-{e}.npz")
        except CheckpointError as err:
            raise StateError(f"module {self.i}: {err}") from None
