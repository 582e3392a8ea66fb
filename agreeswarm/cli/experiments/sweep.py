"""The sweep: one learning run per arm and seed, resumable, on a pool of processes or a
Dask cluster (``cluster.py``).

Each run is one call of ``simulate`` into its own folder,

    DIR/runs/<group>/<arm>/seed<k>/

written first as ``.seed<k>.tmp`` and renamed when complete, so a run counts as
done exactly when its folder (with summary.json) exists. A rerun skips done runs;
unfinished temporary folders are removed first. A lock file keeps two sweeps out
of one folder, and a marker file keeps one folder to one profile.
"""
from __future__ import annotations

import concurrent.futures as cf
import json
import math
import os
import shutil
import time
from dataclasses import dataclass
from pathlib import Path

from ...rules.config import RunConfig
from ...files.outputs import write_json
from ...files.progress import Bar, fmt_time
from .arms import ARMS, Arm, Profile, episode_cost

LOCK = ".reproduce.lock"
MARKER = "reproduce.json"


class SweepError(Exception):
    """A folder that cannot be used for this sweep; the message says why."""


@dataclass
class Task:
    arm: Arm
    seed: int
    cfg: RunConfig
    final: Path

    @property
    def tmp(self) -> Path:
        return self.final.parent / f".{self.final.name}.tmp"

    @property
    def plateau(self) -> dict | None:
        """The arm's rule for running on to a plateau (plateau.py), None: its episodes."""
        return getattr(self.arm, "plateau", None)

    @property
    def cost(self) -> float:
        return self.cfg.episodes * episode_cost(self.cfg)

    def done(self) -> bool:
        return (self.final / "summary.json").exists()


def plan(out: Path, profile: Profile, seeds: int | None = None,
         arms: dict[str, Arm] | None = None) -> list[Task]:
    """A task per arm and seed (every arm of the paper's experiments by default)."""
    n = profile.seeds if seeds is None else seeds
    return [Task(arm, s, arm.config(profile, s), out / "runs" / arm.group / arm.label / f"seed{s}")
            for arm in (ARMS if arms is None else arms).values() for s in range(n)]


def _run_task(cfg_dict: dict, final: str, tmp: str, tensorboard: int | None = None,
              rerun: int | None = None, plateau: dict | None = None) -> dict:
    """Worker: one learning run into ``tmp``, renamed to ``final`` when complete;
    ``plateau``: run on, chunk by chunk, until that rule says the run is at a plateau
    (its config's episodes are the cap)."""
    from ...engine.sim import simulate
    from .plateau import run_to_plateau
    final_p, tmp_p = Path(final), Path(tmp)
    if tmp_p.exists():
        shutil.rmtree(tmp_p)
    # no curve.png: 150 runs would spend most of a tiny profile drawing them, and the
    # report draws every curve
    cfg = RunConfig.from_dict(cfg_dict)
    if plateau:
        res = run_to_plateau(cfg, tmp_p, plateau)
    else:
        res = simulate(cfg, out=tmp_p, force=True, plot=False, tensorboard=tensorboard,
                       rerun=rerun)
    if final_p.exists():  # never a finished run: those are skipped
        shutil.rmtree(final_p)
    os.rename(tmp_p, final_p)
    return res.summary


class _CurveCounter:
    """Episodes written so far to an unfinished run's curve.csv (read incrementally)."""

    def __init__(self):
        self.state: dict[Path, tuple[int, int]] = {}

    def episodes(self, path: Path) -> int:
        off, lines = self.state.get(path, (0, 0))
        try:
            with open(path, "rb") as f:
                f.seek(off)
                chunk = f.read()
        except OSError:
            return 0
        lines += chunk.count(b"\n")
        self.state[path] = (off + len(chunk), lines)
        return max(0, lines - 1)  # the header


class SweepProgress:
    """Overall progress on stderr, weighted by each run's estimated cost, with an ETA: a
    live bar on a terminal, else a plain line every ``PLAIN_EVERY`` seconds and at the
    end. ``console``: a ``rich`` Console (default one on stderr)."""
    PLAIN_EVERY = 10.0

    def __init__(self, tasks: list[Task], n_done_before: int, enabled: bool = True,
                 status=None, console=None):
        self.tasks = tasks
        self.status = status or (lambda: "")  # more to say: a cluster's workers
        self.total = sum(t.cost for t in tasks)
        self.finished: set[int] = set()
        self.n_before = n_done_before
        self.n_all = n_done_before + len(tasks)
        self.counter = _CurveCounter()
        self.bar = Bar("reproduce", 24, enabled, every=0.5, plain_every=self.PLAIN_EVERY,
                       console=console)
        self.t0 = time.perf_counter()
        self.bar.last = 0.0  # the first look draws at once
        self.tty = self.bar.tty

    def fraction_done(self) -> float:
        done = 0.0
        for i, t in enumerate(self.tasks):
            if i in self.finished:
                done += t.cost
            else:
                ep = self.counter.episodes(t.tmp / "curve.csv")
                done += min(ep, t.cfg.episodes) * episode_cost(t.cfg)
        return done / self.total if self.total else 1.0

    def state(self) -> tuple[float, str]:
        """(fraction done, by cost; the text: runs done, percent, elapsed, left, status)."""
        frac = self.fraction_done()
        el = time.perf_counter() - self.t0
        left = el * (1 - frac) / frac if frac > 0.005 else math.nan
        return frac, (f"{self.n_before + len(self.finished)}/{self.n_all} runs  "
                      f"{100 * frac:5.1f}%  elapsed {fmt_time(el)}  left ~{fmt_time(left)}"
                      f"{self.status()}")

    def update(self, force: bool = False) -> None:
        if self.bar.due(force):
            self.bar.show(*self.state())

    def close(self) -> None:
        if self.bar.due(force=True):
            self.bar.close(*self.state())


def run_tasks(tasks: list[Task], runner, progress: bool = True,
              n_done_before: int = 0, tensorboard: int | None = None,
              rerun: int | None = None) -> list[tuple[Task, str]]:
    """Run the tasks on ``runner`` (``cluster.runner``: the local pool or a Dask cluster),
    longest first; return the failures. A remote run's files come back to be written
    here. ``tensorboard``, ``rerun``: each run writes event files, or a Rerun recording,
    too (``simulate``'s)."""
    from .cluster import run_remote, write_files
    todo = sorted(tasks, key=lambda t: -t.cost)
    bar = SweepProgress(todo, n_done_before, enabled=progress, status=runner.status)
    failures: list[tuple[Task, str]] = []
    if not todo:
        return failures
    ex = runner.executor
    if runner.remote and any(t.plateau for t in todo):
        raise SweepError("runs to a plateau go on the local pool (--jobs), not --scheduler")
    if runner.remote:
        futures = {ex.submit(run_remote, t.cfg.to_dict(), tensorboard, rerun): i
                   for i, t in enumerate(todo)}
    else:
        futures = {ex.submit(_run_task, t.cfg.to_dict(), str(t.final), str(t.tmp),
                             tensorboard, rerun, t.plateau): i for i, t in enumerate(todo)}
    pending = set(futures)
    try:
        while pending:
            finished, pending = cf.wait(pending, timeout=0.5, return_when=cf.FIRST_COMPLETED)
            for fut in finished:
                i = futures[fut]
                bar.finished.add(i)
                try:
                    result = fut.result()
                    if runner.remote:
                        write_files(result, todo[i].tmp, todo[i].final)
                except Exception as e:  # a failed run is reported, the rest go on
                    failures.append((todo[i], f"{type(e).__name__}: {e}"))
            bar.update(force=bool(finished) and bar.tty)
    except BaseException:
        for fut in pending:
            fut.cancel()
        raise
    finally:
        bar.close()
    return failures


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def take_lock(out: Path) -> Path:
    lock = out / LOCK
    if lock.exists():
        try:
            pid = int(lock.read_text().strip() or 0)
        except ValueError:
            pid = 0
        if pid and pid != os.getpid() and _pid_alive(pid):
            raise SweepError(f"another swarm reproduce (pid {pid}) is writing to {out}")
    lock.write_text(str(os.getpid()))
    return lock


def check_marker(out: Path, profile: Profile, seeds: int) -> None:
    m = out / MARKER
    want = {"profile": profile.name, "seeds": seeds, "fig2_episodes": profile.fig2_episodes,
            "fig4_episodes": profile.fig4_episodes}
    if m.exists():
        have = json.loads(m.read_text())
        have = {k: have.get(k) for k in want}
        if have != want:
            raise SweepError(f"--out {out} holds a reproduction with profile "
                             f"{have['profile']} and {have['seeds']} seeds; give another --out")
    else:
        write_json(m, {**want, "started": time.strftime("%Y-%m-%d %H:%M:%S")})


def record_invocation(out: Path, record: dict) -> None:
    """Add to the marker the timing of one invocation that made runs: a reproduction
    resumed over several invocations keeps each one's (``invocations``)."""
    m = out / MARKER
    d = json.loads(m.read_text())
    write_json(m, {**d, "invocations": [*d.get("invocations", []), record]})


def invocations(out: Path) -> list[dict]:
    """The invocations ``record_invocation`` kept, oldest first."""
    m = out / MARKER
    return json.loads(m.read_text()).get("invocations", []) if m.exists() else []


def clean_partial(out: Path) -> int:
    n = 0
    runs = out / "runs"
    if runs.is_dir():
        for tmp in runs.glob("*/*/.seed*.tmp"):
            shutil.rmtree(tmp, ignore_errors=True)
            n += 1
    return n
