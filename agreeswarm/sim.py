"""Run a learning run in one process and write its outputs; read a run back.

The Python API behind ``swarm sim``::

    from agreeswarm import RunConfig, simulate, load_run
    run = simulate(RunConfig(condition="agree-all", episodes=2000, seed=1), out="runs/a")
    run.curve["com_displacement"][-100:].mean(), run.theta.shape
"""
from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .config import RunConfig
from .engine import Engine
from .outputs import RunRecorder, prepare_out, read_curve, write_config


@dataclass
class RunResult:
    config: RunConfig
    curve: dict[str, np.ndarray]  # columns of curve.csv
    theta: np.ndarray  # (N, 256, 9)
    summary: dict
    out: Path | None = None


def simulate(cfg: RunConfig, out: str | Path | None = None, *, trace: bool = False,
             force: bool = False, progress: bool = False) -> RunResult:
    """Run ``cfg`` in process. With ``out``, write config/summary/curve/policies (and trace)."""
    cfg = cfg.resolved()
    out_dir = prepare_out(out, force) if out is not None else None
    if out_dir is not None:
        write_config(out_dir, cfg.to_dict(), engine="sim")
    engine = Engine(cfg)
    rec = RunRecorder(out_dir, cfg.episodes, trace=trace, label=f"{cfg.condition} ",
                      title=f"{cfg.condition}, {cfg.modules} modules, T={cfg.steps}")
    rec.start(progress)
    t0 = time.perf_counter()
    try:
        for ep in engine.episodes():
            rec.episode(ep.episode, ep.local_rewards, ep.rewards, ep.alpha, ep.beta, ep.rounds)
            if rec.trace:
                for t in range(cfg.steps):
                    rec.trace.step(ep.episode, t, ep.positions[t], ep.observations[t],
                                   ep.actions[t], ep.orders[t], ep.moved[t])
                rec.trace.end(ep.episode, ep.final_positions, ep.local_rewards, ep.rewards)
    finally:
        rec.close()
    theta = engine.policies()
    summary = rec.finish(time.perf_counter() - t0, theta, condition=cfg.condition, engine="sim")
    return RunResult(cfg, rec.cols, theta, summary, out_dir)


def load_run(run_dir: str | Path) -> RunResult:
    """Read a finished run folder (from ``swarm sim`` or ``swarm run``)."""
    d = Path(run_dir)
    conf = json.loads((d / "config.json").read_text())
    fields = set(RunConfig.__dataclass_fields__)
    cfg = RunConfig.from_dict({k: v for k, v in conf.items() if k in fields}, str(d))
    summary = json.loads((d / "summary.json").read_text()) if (d / "summary.json").exists() \
        else {}
    theta = np.load(d / "policies.npz")["theta"] if (d / "policies.npz").exists() else None
    return RunResult(cfg, read_curve(d / "curve.csv"), theta, summary, d)
