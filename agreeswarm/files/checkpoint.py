"""Checkpoints: everything a run needs to go on bit for bit, written atomically.

A checkpoint is one ``.npz`` file: its arrays (theta, ...) and one JSON text,
``meta``, with the episode to run next, the run's resolved settings, the random
streams' states (numpy's own state dicts, as JSON), the sizes of the output files at
that episode, and whatever else the writer needs. It is written to a temporary file
and renamed over the old one, so a crash while writing leaves the last good one.

The streams' states are stored, not just the episode number: the engine draws its
numbers in blocks of episodes, so its checkpoint holds the states at the start of
the block and the episode within it (``Engine.snapshot``).
"""
from __future__ import annotations

import hashlib
import json
import os
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..exits import signals_held

FORMAT = 1
NAME = "checkpoint.npz"
# swarm sim's episodes between two: a checkpoint costs little beside the learning between
# two (docs/benchmarks.md, "a checkpoint")
SIM_EVERY = 2000


class CheckpointError(ValueError):
    """A checkpoint that cannot be used: damaged, of another run, or of other settings."""


@dataclass
class Checkpoint:
    episode: int  # the episode to run next
    config: dict  # the run's resolved settings (RunConfig.to_dict)
    meta: dict = field(default_factory=dict)  # JSON-able: stream states, offsets, counters
    arrays: dict = field(default_factory=dict)  # name -> array

    def save(self, path: str | Path, durable: bool = True) -> None:
        """Write atomically; ``durable`` also waits for the disk (a crash of the machine,
        not only of the process, leaves it whole)."""
        path = Path(path)
        body = {"format": FORMAT, "episode": self.episode, "config": self.config,
                "meta": self.meta}
        text = json.dumps(body, sort_keys=True)
        arrays = {k: np.ascontiguousarray(v) for k, v in self.arrays.items()}
        digest = _digest(text, arrays)
        tmp = path.with_name(path.name + ".tmp")
        with signals_held():  # an interrupt comes after the write, not inside it
            with open(tmp, "wb") as f:
                np.savez(f, __meta__=np.array(text), __digest__=np.array(digest), **arrays)
                f.flush()
                if durable:
                    os.fsync(f.fileno())
            os.replace(tmp, path)

    @classmethod
    def load(cls, path: str | Path) -> "Checkpoint":
        path = Path(path)
        if not path.exists():
            raise CheckpointError(f"{path} does not exist: nothing to resume from")
        try:
            with np.load(path, allow_pickle=False) as z:
                text = str(z["__meta__"])
                digest = str(z["__digest__"])
                arrays = {k: z[k] for k in z.files if not k.startswith("__")}
            body = json.loads(text)
        except (OSError, ValueError, KeyError, zipfile.BadZipFile, EOFError) as e:
            raise CheckpointError(f"{path} is damaged ({type(e).__name__}: {e})") from None
        if digest != _digest(text, arrays):
            raise CheckpointError(f"{path} is damaged (its contents do not match its digest)")
        if body.get("format") != FORMAT:
            raise CheckpointError(f"{path} has format {body.get('format')!r}, expected {FORMAT}")
        return cls(int(body["episode"]), body["config"], body["meta"], arrays)

    def differences(self, config: dict, ignore=("episodes",)) -> list[str]:
        """The settings (but ``ignore``'s) in which ``config`` differs from this run's."""
        keys = sorted((set(config) | set(self.config)) - set(ignore))
        return [f"{k} ({_show(self.config.get(k))} in the run, {_show(config.get(k))} given)"
                for k in keys if _norm(config.get(k)) != _norm(self.config.get(k))]


def _digest(text: str, arrays: dict) -> str:
    h = hashlib.sha256(text.encode())
    for k in sorted(arrays):
        a = np.ascontiguousarray(arrays[k])
        h.update(k.encode())
        h.update(str(a.dtype).encode() + str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def _norm(v):
    return list(v) if isinstance(v, tuple) else v


def _show(v) -> str:
    return json.dumps(_norm(v))


def rng_state(rng: np.random.Generator) -> dict:
    return rng.bit_generator.state


def set_rng_state(rng: np.random.Generator, state: dict) -> None:
    rng.bit_generator.state = state


def truncate(path: Path, size: int) -> None:
    """Cut a file back to ``size`` bytes (what it held at a checkpoint)."""
    if path.exists():
        if path.stat().st_size < size:
            raise CheckpointError(f"{path} is shorter ({path.stat().st_size} bytes) than at the "
                                  f"checkpoint ({size} bytes)")
        with open(path, "r+b") as f:
            f.truncate(size)
    elif size:
        raise CheckpointError(f"{path} is missing; the checkpoint expects {size} bytes of it")
