"""Run a learning run in one process and write its outputs; resume one; read a run back.

The Python API behind ``swarm sim``::

    from agreeswarm import RunConfig, simulate, load_run
    run = simulate(RunConfig(condition="agree-all", episodes=2000, seed=1), out="runs/a")
    run.curve["com_displacement"][-100:].mean(), run.theta.shape

With an output folder, a checkpoint (``checkpoint.npz``) is written every
``checkpoint_every`` episodes and when the run stops, early or not; ``resume=True``
goes on from it, and the run that results is the same run, file for file, as one
made without stopping.
"""
from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..files import checkpoint as ck
from ..rules.config import RunConfig
from .engine import Engine
from ..files.resume import resumable, saved_config
from ..files.outputs import RunRecorder, prepare_out, read_curve, write_config
from ..files.tblog import TAGS
from .traffic import Traffic

CHECKPOINT_EVERY = ck.SIM_EVERY


@dataclass
class RunResult:
    config: RunConfig
    curve: dict[str, np.ndarray]  # columns of curve.csv
    theta: np.ndarray  # (N, 256, 9)
    summary: dict
    out: Path | None = None


def simulate(cfg: RunConfig, out: str | Path | None = None, *, trace: bool = False,
             force: bool = False, progress: bool = False, resume: bool = False,
             checkpoint_every: int = CHECKPOINT_EVERY, should_stop=None, rerun: int | None = None,
             plot: bool = True, tensorboard: int | None = None) -> RunResult:
    """Run ``cfg`` in process. With ``out``, write config/summary/curve/policies (and trace)
    and checkpoints; ``resume`` goes on from ``out``'s checkpoint. ``should_stop()`` is
    asked after every block of episodes (a call of the compiled code: at most
    engine.BLOCK episodes), for a clean stop on a signal. ``plot``:
    draw curve.png (a sweep's runs leave their curves to its report). ``tensorboard``:
    TensorBoard event files too, an image every that many episodes (0: none). ``rerun``:
    a Rerun recording too (run.rrd), the lattice step by step every that many episodes."""
    cfg = cfg.resolved()
    engine = Engine(cfg)
    saved, out_dir = _open(cfg, engine, out, resume, force)
    trace = saved.meta.get("trace", trace) if saved else trace
    rec = RunRecorder(out_dir, cfg.episodes, trace=trace, label=f"{cfg.condition} ",
                      title=f"{cfg.condition}, {cfg.modules} modules, T={cfg.steps}",
                      resume=(saved.episode, saved.meta["outputs"]) if saved else None,
                      tensorboard=None if tensorboard is None else TAGS,
                      images=tensorboard or 0, shape=cfg.shape, rerun=rerun, steps=cfg.steps)
    if out_dir is not None:
        write_config(out_dir, cfg.to_dict(), engine="sim")
    wall0 = saved.meta["wall_time"] if saved else 0.0
    traffic = Traffic(cfg, counted=saved.meta.get("traffic") if saved else None)
    t0 = time.perf_counter()

    def save_checkpoint():
        if out_dir is not None:
            state, arrays = engine.snapshot()
            ck.Checkpoint(engine.next, cfg.to_dict(), {
                "engine": state, "outputs": rec.offsets(), "trace": trace,
                "traffic": traffic.summary(), "wall_time": wall0 + time.perf_counter() - t0},
                arrays).save(out_dir / ck.NAME)

    rec.start(progress)
    status = "complete"
    try:
        # a block of episodes per call of the compiled code; none crosses a checkpoint
        for blk in engine.blocks(checkpoint_every):
            r = blk.results
            rec.episodes_from(blk.first, r.local, r.used, blk.alpha, blk.beta, r.rounds, r.final)
            traffic.add(blk)
            write_steps(rec, blk)
            if checkpoint_every and engine.next % checkpoint_every == 0:
                save_checkpoint()
            if should_stop is not None and should_stop() and engine.next < cfg.episodes:
                status = "interrupted"
                break
        save_checkpoint()
    finally:
        rec.close()
    theta = engine.policies()
    summary = rec.finish(wall0 + time.perf_counter() - t0, theta, plot=plot,
                         condition=cfg.condition, engine="sim", status=status,
                         traffic=traffic.summary())
    return RunResult(cfg, rec.cols, theta, summary, out_dir)


def write_steps(rec: RunRecorder, blk) -> None:
    """A block's steps, into trace.jsonl and the Rerun recording (those that are on)."""
    if rec.trace:
        write_trace(rec.trace, blk)
    if rec.rerun:
        rec.rerun.block(blk)


def _open(cfg: RunConfig, engine: Engine, out, resume: bool, force: bool):
    """(the checkpoint resumed, or None; the output folder, or None), the engine restored
    from the checkpoint when resuming."""
    if resume:
        saved = resumable(cfg, Path(out))
        engine.restore(saved.meta["engine"], saved.arrays)
        return saved, Path(out)
    return None, (prepare_out(out, force) if out is not None else None)


def write_trace(trace, blk) -> None:
    """A block's episodes into trace.jsonl, step by step."""
    for b in range(len(blk)):
        ep = blk.record(b)
        for t in range(len(ep.actions)):
            trace.step(ep.episode, t, ep.positions[t], ep.observations[t], ep.actions[t],
                       ep.orders[t], ep.moved[t])
        trace.end(ep.episode, ep.final_positions, ep.local_rewards, ep.rewards)


def load_run(run_dir: str | Path) -> RunResult:
    """Read a finished run folder (from ``swarm sim`` or ``swarm run``)."""
    d = Path(run_dir)
    cfg = RunConfig.from_dict(saved_config(d), str(d))
    summary = json.loads((d / "summary.json").read_text()) if (d / "summary.json").exists() \
        else {}
    theta = np.load(d / "policies.npz")["theta"] if (d / "policies.npz").exists() else None
    return RunResult(cfg, read_curve(d / "curve.csv"), theta, summary, d)
