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
from .outputs import (CurveWriter, TraceWriter, plot_curve, prepare_out, read_curve,
                      summarize, write_config, write_json, write_policies)
from .progress import Progress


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
    cols = {k: np.empty(cfg.episodes) for k in
            ("episode", "com_displacement", "reward_used", "alpha", "beta", "agreement_rounds")}
    curve_w = CurveWriter(out_dir / "curve.csv") if out_dir is not None else None
    trace_w = TraceWriter(out_dir / "trace.jsonl") if (out_dir is not None and trace) else None
    bar = Progress(cfg.episodes, label=f"{cfg.condition} ", enabled=progress)
    t0 = time.perf_counter()
    try:
        for rec in engine.episodes():
            e = rec.episode
            com = float(rec.local_rewards.mean())
            for k, v in (("episode", e), ("com_displacement", com),
                         ("reward_used", float(rec.rewards.mean())), ("alpha", rec.alpha),
                         ("beta", rec.beta), ("agreement_rounds", rec.rounds)):
                cols[k][e] = v
            if curve_w:
                curve_w.row(e, rec.local_rewards, rec.rewards, rec.alpha, rec.beta, rec.rounds)
            if trace_w:
                for t in range(cfg.steps):
                    trace_w.step(e, t, rec.positions[t], rec.observations[t], rec.actions[t],
                                 rec.orders[t], rec.moved[t])
                trace_w.end(e, rec.final_positions, rec.local_rewards, rec.rewards)
            bar.update(1, com)
    finally:
        bar.close()
        for w in (curve_w, trace_w):
            if w:
                w.close()
    wall = time.perf_counter() - t0
    theta = engine.policies()
    summary = summarize(cols, wall, condition=cfg.condition, engine="sim")
    if out_dir is not None:
        write_policies(out_dir, theta)
        write_json(out_dir / "summary.json", summary)
        plot_curve(out_dir, cols, f"{cfg.condition}, {cfg.modules} modules, T={cfg.steps}")
    return RunResult(cfg, cols, theta, summary, out_dir)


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
