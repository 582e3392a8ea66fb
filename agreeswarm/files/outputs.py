"""The files a run writes: config.json, summary.json, curve.csv/png, policies.npz, trace.jsonl.

Shared by ``swarm sim`` and the swarm's world server, so both write the same
formats. The trace format is fixed (other tools read it).
"""
from __future__ import annotations

import csv
import json
import os
import platform
import shutil
import subprocess
from pathlib import Path

import numpy as np

from ..version import __version__

CURVE_COLUMNS = ("episode", "com_displacement", "reward_used", "alpha", "beta",
                 "agreement_rounds")


class OutputError(RuntimeError):
    pass


# what a run writes, and what other commands derive from it: stale after a new run
RUN_FILES = ("config.json", "summary.json", "curve.csv", "curve.png", "policies.npz",
             "trace.jsonl", "eval.json", "checkpoint.npz", "swarm.log", "run.rrd")
DERIVED_DIRS = ("render", "modules", "credentials")  # derived, or the swarm's own state


def prepare_out(out: str | Path, force: bool) -> Path:
    """Refuse an existing non-empty folder unless ``force``; nothing is overwritten silently.

    With ``force``, the files of an earlier run there (and what was derived from it)
    are removed first, so no stale trace or evaluation is left beside the new run.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise OutputError(f"--out {out} exists and is not a folder")
    if out.is_dir() and any(out.iterdir()):
        if not force:
            raise OutputError(f"--out {out} exists and is not empty; give --force to overwrite it")
        try:
            for name in RUN_FILES:
                (out / name).unlink(missing_ok=True)
            for name in DERIVED_DIRS:
                if (out / name).is_dir():
                    shutil.rmtree(out / name)
        except OSError as e:
            raise OutputError(f"--out {out}: cannot remove the earlier run's files: "
                              f"{e.strerror}") from None
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".write-test"
        probe.touch()
        probe.unlink()
    except OSError as e:
        raise OutputError(f"--out {out} cannot be written: {e.strerror}") from None
    return out


def provenance() -> dict:
    """Where a run came from: versions, git commit, platform."""
    import numba
    info = {
        "package": "agreeswarm",
        "version": __version__,
        "git_commit": _git_commit(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "numba": numba.__version__,
        "platform": platform.platform(),
    }
    try:
        import zenoh
        info["zenoh"] = getattr(zenoh, "__version__", None) or _dist_version("eclipse-zenoh")
    except ImportError:
        info["zenoh"] = None
    return info


def _dist_version(name: str):
    from importlib.metadata import PackageNotFoundError, version
    try:
        return version(name)
    except PackageNotFoundError:
        return None


def _git_commit():
    here = Path(__file__).resolve().parent
    try:
        r = subprocess.run(["git", "-C", str(here), "rev-parse", "HEAD"], capture_output=True,
                           text=True, timeout=5)
    except (OSError, subprocess.SubprocessError):
        return None
    return r.stdout.strip() if r.returncode == 0 else None


def write_json(path: Path, data: dict) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(data, indent=2) + "\n")
    os.replace(tmp, path)


def write_config(out: Path, config: dict, **extra) -> None:
    write_json(out / "config.json", {**config, **extra, "provenance": provenance()})


class CurveWriter:
    """curve.csv, one row per episode, flushed as it goes so an interrupted run is readable.
    ``append`` goes on with a file cut back to a checkpoint."""

    def __init__(self, path: Path, append: bool = False):
        self.f = open(path, "a" if append else "w", newline="")
        self.w = csv.writer(self.f)
        if not append:
            self.w.writerow(CURVE_COLUMNS)

    def rows(self, first, com, reward_used, alpha, beta, rounds):
        """Episodes first, first + 1, ...: each column a sequence of plain numbers."""
        self.w.writerows([e, repr(c), repr(r), repr(a), repr(b), k] for e, c, r, a, b, k in
                         zip(range(first, first + len(com)), com, reward_used, alpha, beta,
                             rounds))
        self.f.flush()

    def close(self):
        self.f.close()


class TraceWriter:
    """trace.jsonl: a line per timestep, then an ``end`` line per episode. An episode's
    lines are written together when it ends, so the file always ends with a whole one."""

    def __init__(self, path: Path, append: bool = False):
        self.f = open(path, "a" if append else "w")
        self.lines: list[str] = []

    def step(self, episode, t, positions, observations, actions, order, moved):
        self.lines.append(json.dumps({
            "episode": int(episode), "t": int(t),
            "positions": np.asarray(positions).tolist(),
            "observations": np.asarray(observations).tolist(),
            "actions": np.asarray(actions).tolist(),
            "order": np.asarray(order).tolist(),
            "moved": [bool(m) for m in moved],
        }))

    def end(self, episode, positions, local_rewards, rewards):
        self.lines.append(json.dumps({
            "episode": int(episode), "end": True,
            "positions": np.asarray(positions).tolist(),
            "local_rewards": [float(v) for v in local_rewards],
            "rewards": [float(v) for v in rewards],
        }))
        self.f.write("\n".join(self.lines) + "\n")
        self.f.flush()
        self.lines.clear()

    def drop(self) -> None:
        """Forget the episode under way (it will be run again)."""
        self.lines.clear()

    def close(self):
        self.f.close()


def read_trace(path: str | Path) -> list[dict]:
    with open(path) as f:
        return [json.loads(line) for line in f if line.strip()]


def read_curve(path: str | Path) -> dict[str, np.ndarray]:
    """curve.csv as columns of numbers."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    return {k: np.array([float(r[k]) for r in rows]) for k in (rows[0] if rows else CURVE_COLUMNS)}


def write_policies(out: Path, theta: np.ndarray) -> None:
    np.savez_compressed(out / "policies.npz", theta=theta)


def smooth(values: np.ndarray, window: int = 100) -> np.ndarray:
    """Trailing moving average (shorter at the start), as the paper's 100-point window."""
    v = np.asarray(values, dtype=float)
    c = np.concatenate([[0.0], np.cumsum(v)])
    idx = np.arange(1, len(v) + 1)
    lo = np.maximum(idx - window, 0)
    return (c[idx] - c[lo]) / (idx - lo)


def plot_curve(out: Path, curve: dict[str, np.ndarray], title: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7, 4))
    ep = curve["episode"]
    ax.plot(ep, curve["com_displacement"], color="0.8", lw=0.5, label="per episode")
    ax.plot(ep, smooth(curve["com_displacement"]), color="C0", label="100-episode mean")
    ax.set_xlabel("episode")
    ax.set_ylabel("centre-of-mass displacement (cells)")
    ax.set_title(title)
    ax.legend(loc="upper left")
    fig.tight_layout()
    fig.savefig(out / "curve.png", dpi=100)
    plt.close(fig)


def final_window(n: int) -> int:
    """Episodes that count as "final": the last 1,000, or the last 10% of a shorter run."""
    return 1000 if n >= 10000 else max(1, n // 10)


def summarize(curve: dict[str, np.ndarray], wall_time: float, **extra) -> dict:
    com = curve["com_displacement"]
    n = len(com)
    tail = final_window(n)
    rounds = curve["agreement_rounds"]
    return {
        "episodes": int(n),
        "final_com_displacement": float(np.mean(com[-tail:])) if n else None,
        "final_window": int(tail),
        "best_smoothed_com_displacement": float(np.max(smooth(com))) if n else None,
        "agreement_rounds_mean": float(np.mean(rounds)) if n else 0.0,
        "agreement_rounds_max": int(np.max(rounds)) if n else 0,
        "wall_time_s": round(wall_time, 3),
        "episodes_per_second": round(n / wall_time, 1) if wall_time > 0 else None,
        **extra,
    }


class RunRecorder:
    """A run's files as it goes, for ``swarm sim`` and the world server alike.

    ``episode()`` adds a row to curve.csv (flushed, so an interrupted run stays
    readable) and moves the progress bar; ``trace`` is the TraceWriter or None.
    ``offsets()`` are the files' sizes, for a checkpoint; given a checkpoint's
    ``resume`` (episode, offsets) the files are cut back to it and appended to.
    ``finish()`` writes summary.json, curve.png (unless ``plot`` is false) and, given
    theta, policies.npz. ``tensorboard`` (the tags, ``tblog.TAGS`` or ``SWARM_TAGS``)
    writes an event file too, with the end configuration as an image every
    ``images`` episodes (``shape``: the start rectangle's).
    """

    def __init__(self, out: Path | None, episodes: int, *, trace: bool, title: str,
                 label: str = "", resume: tuple[int, dict] | None = None,
                 tensorboard: tuple[str, ...] | None = None, images: int = 0,
                 shape: tuple[int, int] = (5, 3), rerun: int | None = None, steps: int = 50,
                 swarm: bool = False):
        self.out, self.title, self.label = out, title, label
        self.cols = {c: np.empty(episodes) for c in CURVE_COLUMNS}
        self.episodes = episodes
        self.done = 0
        self.curve = self.trace = self.bar = self.tb = self.rerun = None
        if out is None:
            return
        if resume is not None:
            self.done, sizes = resume
            from .checkpoint import truncate
            truncate(out / "curve.csv", sizes["curve.csv"])
            if trace:
                truncate(out / "trace.jsonl", sizes.get("trace.jsonl", 0))
            old = read_curve(out / "curve.csv")
            if len(old["episode"]) != self.done:
                raise OutputError(f"{out / 'curve.csv'} holds {len(old['episode'])} episodes at "
                                  f"the checkpoint, which says {self.done}")
            for c in CURVE_COLUMNS:
                self.cols[c][:self.done] = old[c]
        self.curve = CurveWriter(out / "curve.csv", append=resume is not None)
        if trace:
            self.trace = TraceWriter(out / "trace.jsonl", append=resume is not None)
        if tensorboard:
            from .tblog import EventWriter
            self.tb = EventWriter(out, tensorboard, shape, images, first=self.done)
        if rerun is not None:
            from .rerunlog import RunRecording
            self.rerun = RunRecording(out, shape, steps, every=rerun, swarm=swarm,
                                      first=self.done)

    def start(self, progress: bool) -> None:
        from .progress import Progress
        self.bar = Progress(self.episodes, label=self.label, enabled=progress, done=self.done)

    def episode(self, e, local_rewards, rewards, alpha, beta, rounds, final=None,
                step_ms=None) -> None:
        self.episodes_from(e, np.asarray(local_rewards)[None], np.asarray(rewards)[None],
                           [alpha], [beta], [rounds],
                           None if final is None else np.asarray(final)[None],
                           None if step_ms is None else [step_ms])

    def episodes_from(self, first, local_rewards, rewards, alpha, beta, rounds, final=None,
                      step_ms=None) -> None:
        """Episodes first, first + 1, ...: ``local_rewards`` and ``rewards`` (B, N), the
        others (B,); for TensorBoard, ``final`` (B, N, 2) the end configurations and, in
        the swarm, ``step_ms`` (B,). Into the columns, then every file that is written."""
        end = self.add(first, local_rewards, rewards, alpha, beta, rounds)
        if self.curve:
            self.curve.rows(first, *self.rows(first, end))
        if self.tb:
            self.write_tensorboard(first, end, final, step_ms)
        if self.rerun:
            self.write_rerun(first, end, step_ms)
        self.advance(first, end)

    def add(self, first, local_rewards, rewards, alpha, beta, rounds) -> int:
        """Episodes first, first + 1, ... into the columns (a row's mean along axis 1 is
        np.mean of that row, bit for bit); the episode after the last."""
        com = np.mean(local_rewards, axis=1)
        end = first + len(com)
        self.cols["episode"][first:end] = np.arange(first, end)
        for c, v in zip(CURVE_COLUMNS[1:], (com, np.mean(rewards, axis=1), alpha, beta, rounds)):
            self.cols[c][first:end] = v
        return end

    def rows(self, first: int, end: int) -> tuple[list, ...]:
        """Columns 1.. of episodes first..end - 1, as plain numbers (curve.csv's)."""
        return tuple([int(v) for v in self.cols[c][first:end]] if c == "agreement_rounds"
                     else self.cols[c][first:end].tolist() for c in CURVE_COLUMNS[1:])

    def write_tensorboard(self, first: int, end: int, final=None, step_ms=None) -> None:
        self.tb.episodes(first, [*self.rows(first, end),
                                 *([step_ms] if step_ms is not None else [])], final)

    def write_rerun(self, first: int, end: int, step_ms=None) -> None:
        """curve.csv's rows first..end - 1 into the Rerun recording, with the 100-episode
        mean (a window's worth of the episodes before gives it) and the step time."""
        lo = max(0, first - 99)
        more = {"com_mean100": smooth(self.cols["com_displacement"][lo:end])[first - lo:]}
        if step_ms is not None:
            more["step_ms"] = step_ms
        self.rerun.episodes(first, {**dict(zip(CURVE_COLUMNS[1:], self.rows(first, end))),
                                    **more})

    def advance(self, first: int, end: int) -> None:
        """Episodes first..end - 1 are recorded: the progress bar moves."""
        self.done = end
        if self.bar:
            self.bar.update(end - first, self.cols["com_displacement"][first:end].tolist())

    def offsets(self) -> dict:
        """The output files' sizes now (every finished episode is in them)."""
        out = {}
        for name, w in (("curve.csv", self.curve), ("trace.jsonl", self.trace)):
            if w:
                w.f.flush()
                out[name] = w.f.tell()
        if self.tb:
            self.tb.flush()
        if self.rerun:
            self.rerun.flush(wait=True)
        return out

    def curve_so_far(self) -> dict[str, np.ndarray]:
        return {c: v[:self.done] for c, v in self.cols.items()}

    def close(self) -> None:
        if self.bar:
            self.bar.close()
            self.bar = None
        for w in (self.curve, self.trace, self.tb, self.rerun):
            if w:
                w.close()

    def finish(self, wall_time: float, theta: np.ndarray | None = None, plot: bool = True,
               **extra) -> dict:
        part = self.curve_so_far()
        summary = summarize(part, wall_time, **extra)
        if self.out is not None:
            if theta is not None:
                write_policies(self.out, theta)
            write_json(self.out / "summary.json", summary)
            if self.done and plot:
                plot_curve(self.out, part, self.title)
        return summary


def result_line(condition: str, s: dict, out) -> str:
    """The one line a finished run prints."""
    line = (f"{condition}: {s['episodes']} episodes in {s['wall_time_s']:.1f} s "
            f"({s['episodes_per_second']} ep/s); final CoM displacement "
            f"{s['final_com_displacement']:.2f} (mean of the last {s['final_window']}); "
            f"outputs in {out}")
    bad = s.get("bad_messages", {}).get("total", 0)
    if bad or s.get("missed_actions"):
        line += f"; {bad} bad messages dropped, {s.get('missed_actions', 0)} missed actions"
    return line
