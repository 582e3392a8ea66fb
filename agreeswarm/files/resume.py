"""A run folder to go on with, or to start: its saved settings, and its checkpoint checked
against the settings asked for (files alone: swarm run and the world read them without
the engine or Numba)."""
from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING

from ..rules.config import ConfigError, RunConfig
from .checkpoint import NAME, Checkpoint
from .outputs import OutputError, prepare_out

if TYPE_CHECKING:
    from .run_files import Files


def saved_config(run_dir: str | Path) -> dict:
    """The resolved settings a run folder was made with (config.json)."""
    d = Path(run_dir)
    try:
        conf = json.loads((d / "config.json").read_text())
    except (OSError, ValueError) as e:
        raise OutputError(f"{d} holds no readable config.json ({e})") from None
    fields = set(RunConfig.__dataclass_fields__)
    return {k: v for k, v in conf.items() if k in fields}


def resumable(cfg: RunConfig, out: Path) -> Checkpoint:
    """The checkpoint of ``out``, checked against the settings asked for; nothing is
    touched when it does not fit."""
    saved = Checkpoint.load(out / NAME)
    diff = saved.differences(cfg.to_dict())
    if diff:
        raise ConfigError(f"cannot resume {out}: settings differ from the run's: "
                          f"{'; '.join(diff)} (only --episodes may change)")
    if saved.episode > cfg.episodes:
        raise ConfigError(f"cannot resume {out} with --episodes {cfg.episodes}: its checkpoint "
                          f"is at episode {saved.episode}")
    return saved


def ready(cfg: RunConfig, files: Files) -> Checkpoint | None:
    """The checkpoint a swarm's run goes on from (``files.resume``), or None: its folder
    made ready (but one that swarm run has made ready, ``files.prepared``)."""
    if files.resume:
        return resumable(cfg, files.out)
    if not files.prepared:
        prepare_out(files.out, files.force)
    return None
