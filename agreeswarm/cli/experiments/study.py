"""``swarm reproduce --profile study``: the scaling study redone so that it answers its
question, and the experiments a reviewer asks for next (issue 40, items 2, 4 and 5).

At N = 15, 20, 40 and 100 modules (``SIZES``):

- **T follows the robot's size** (``steps_for``): in one step at most the top row (W modules,
  sliding forward along the row below) and the front column (H modules, tumbling forward)
  gain a cell in x, so a W x H robot's CoM moves at most (W + H) / N cells a step and
  T (W + H) / N cells in an episode. T = round(80/3 * N / (W + H)) keeps that bound at Fig.
  4a's (5x3, T = 50: 26.7 cells) at every size: T = 50, 59, 82, 133.
- **alpha is chosen per size on centralized** (``choose_alpha``): a small sweep of
  ``alphas`` (Fig. 4's schedule, to a tenth over 1,500 episodes), a few seeds, a fixed
  number of episodes; the alpha with the highest mean final is used for **every** scheme at
  that size. One alpha per size, not per scheme: the question is whether agreement
  reproduces the central learner at the central learner's own settings; a per-scheme alpha
  would compare each scheme's best instead, and cost a sweep per scheme.
- **every run is trained to a plateau** (plateau.py's rule), checked every ``chunk``
  episodes from ``first`` on, up to a cap per size; a run at the cap is reported as not at
  a plateau (censored).
- **arms** (``SCHEMES``): centralized, dgaps, agree-all with flood, flood-mean and
  neighbour-average, and average-theta (decentralized SGD's consensus step); at
  ``budget_sizes``, neighbour-average stopped after k rounds (``--agree-max-rounds k``).

Every arm is checked against ``swarm run`` on a few episodes (study_report.swarm_checks).
``--dry-run`` measures the engine's speed at each size with short runs and prints the
plan with its estimated CPU time (``plan_text``). The report: study_report.py.
"""
from __future__ import annotations

import dataclasses
import math
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ...files.outputs import read_curve
from ...rules.config import RunConfig
from .arms import Arm, Profile, fig4_schedule
from .plateau import checkpoints, rule
from .sweep import Task, plan

SIZES = {15: (5, 3), 20: (5, 4), 40: (8, 5), 100: (10, 10)}
T_PER_BOUND = 80 / 3  # T / (N / (W + H)): Fig. 4a's 50 steps at 5x3


def steps_for(w: int, h: int) -> int:
    """T for a W x H robot: the same bound on the cells it can travel as Fig. 4a's."""
    return round(T_PER_BOUND * w * h / (w + h))


SCHEMES = {"centralized": dict(condition="centralized"),
           "dgaps": dict(condition="dgaps"),
           "agree-all-flood": dict(condition="agree-all", agreement="flood"),
           "agree-all-flood-mean": dict(condition="agree-all", agreement="flood-mean"),
           "agree-all-na": dict(condition="agree-all", agreement="neighbour-average"),
           "average-theta": dict(condition="average-theta")}
COMPARED = ("agree-all-flood", "agree-all-flood-mean", "agree-all-na", "average-theta")
HEADLINE = "agree-all-flood"  # the goal's verdict: agree-all (flood) against centralized
UNCAPPED = 20_000  # "to convergence" beside the default cap: ten times it


def budget_label(k: int) -> str:
    return f"na-k{k}"


@dataclass(frozen=True)
class Setup:
    """What a study profile fixes besides its seeds."""
    sizes: tuple[int, ...]
    alphas: tuple[float, ...]  # centralized's sweep
    sweep_seeds: int
    sweep_episodes: int
    plateau: dict  # plateau.rule
    caps: dict  # N -> the most episodes a run may take
    budget_sizes: tuple[int, ...]
    budget_rounds: tuple[int, ...]  # k of neighbour-average stopped after k rounds
    swarm_check: dict  # N -> episodes of the checking swarm runs (seed 0)
    block: int = 100  # episodes of a point of the committed curves
    final_blocks: int = 10  # the final: the mean of the last this many blocks
    swarm_arms: tuple[str, ...] | None = None  # the arms checked (None: every arm)


SETUPS = {
    "study": Setup((15, 20, 40, 100), (0.05, 0.1, 0.2, 0.4), 3, 4000,
                   rule(3500, 1000, 2000), {15: 20_000, 20: 20_000, 40: 12_000, 100: 8_000},
                   (15, 40), (1, 2, 5, 10, 50, 200, UNCAPPED),
                   {15: 5, 20: 3, 40: 2, 100: 2}),
    "study-tiny": Setup((15, 20), (0.1, 0.2), 2, 30, rule(40, 20, 40, floor=1.0),
                        {15: 80, 20: 60}, (15,), (2, 50), {15: 1}, block=10,
                        final_blocks=2, swarm_arms=("agree-all-flood", "average-theta")),
}


@dataclass(frozen=True)
class StudyArm(Arm):
    """An arm with its own episodes (a cap when it runs to a plateau)."""
    episodes: int = 0
    plateau: dict | None = field(default=None, hash=False, compare=False)

    def config(self, profile: Profile, seed: int) -> RunConfig:
        return RunConfig(**self.settings, episodes=self.episodes, seed=seed).resolved()


def robot(n: int) -> dict:
    w, h = SIZES[n]
    return dict(modules=n, shape=(w, h), steps=steps_for(w, h))


def sweep_arms(S: Setup) -> dict[str, StudyArm]:
    """Centralized at each alpha of the sweep, each size."""
    arms = [StudyArm(f"alpha-n{n}", f"a{a:g}", f"alpha {a:g}", dict(
        **robot(n), condition="centralized", **fig4_schedule(a)), "fig4", S.sweep_episodes)
        for n in S.sizes for a in S.alphas]
    return {a.key: a for a in arms}


def schemes_at(S: Setup, n: int) -> dict[str, dict]:
    """The arms' settings at size n: every scheme, and the budget arms where they run."""
    out = dict(SCHEMES)
    if n in S.budget_sizes:
        out.update({budget_label(k): dict(condition="agree-all", agreement="neighbour-average",
                                          agree_max_rounds=k) for k in S.budget_rounds})
    return out


def main_arms(S: Setup, alphas: dict[int, float]) -> dict[str, StudyArm]:
    """Every scheme (and budget arm) at each size, at that size's alpha, to a plateau."""
    arms = [StudyArm(f"n{n}", label, label, dict(**robot(n), **over,
                                                 **fig4_schedule(alphas[n])),
                     "fig4", S.caps[n], S.plateau)
            for n in S.sizes for label, over in schemes_at(S, n).items()]
    return {a.key: a for a in arms}


# --- the alpha sweep ---------------------------------------------------------------------

def final_of(com, S: Setup) -> float:
    """A run's final: the mean of its last ``final_blocks`` blocks of ``block`` episodes."""
    n = S.block * S.final_blocks
    return float(np.mean(np.asarray(com)[-n:]))


def sweep_rows(tasks: list[Task], S: Setup) -> list[dict]:
    """A row per sweep run: size, alpha, seed, final."""
    return [{"modules": t.cfg.modules, "alpha": t.cfg.alpha_start, "seed": t.seed,
             "final": final_of(read_curve(t.final / "curve.csv")["com_displacement"], S)}
            for t in tasks]


def choose_alpha(rows: list[dict]) -> dict[int, float]:
    """Per size, the alpha whose runs' mean final is highest (the smaller on a tie)."""
    best: dict[int, tuple[float, float]] = {}
    for n in dict.fromkeys(r["modules"] for r in rows):
        means = {a: np.mean([r["final"] for r in rows if r["modules"] == n and r["alpha"] == a])
                 for a in sorted({r["alpha"] for r in rows if r["modules"] == n})}
        best[n] = max(means.items(), key=lambda kv: (kv[1], -kv[0]))
    return {n: a for n, (a, _) in best.items()}


# --- the cost: measured, then extrapolated -------------------------------------------------

SAFETY = 2.0  # learned gaits move more modules a step, and agreement's rounds grow as the
# robot stretches, than in the first episodes the speed is measured on
PROBE = (20, 220)  # episodes of the two probe runs (the second resumes the first)


def probe(cfg: RunConfig) -> tuple[float, float]:
    """(CPU seconds a run costs besides its episodes, CPU seconds an episode): a 20-episode
    run, then 200 episodes more resumed from it, after a 2-episode run that loads the
    compiled code."""
    from ...engine.sim import simulate
    with tempfile.TemporaryDirectory() as d:
        simulate(dataclasses.replace(cfg, episodes=2), out=f"{d}/warm", plot=False)
        cpu = []
        for i, e in enumerate(PROBE):
            t = time.process_time()
            simulate(dataclasses.replace(cfg, episodes=e), out=f"{d}/run", force=i == 0,
                     resume=i > 0, plot=False)
            cpu.append(time.process_time() - t)
    per = max(cpu[1], 1e-9) / (PROBE[1] - PROBE[0])
    return max(cpu[0] - PROBE[0] * per, 0.0), per


def speeds(tasks: list[Task], progress: bool = True) -> dict[str, tuple[float, float]]:
    """``probe`` of each arm that the tasks hold (seed 0), by arm key; arms that differ in
    alpha alone share one probe (the first episodes' cost does not depend on it)."""
    probed: dict[tuple, tuple[float, float]] = {}
    out = {}
    for t in tasks:
        c = t.cfg
        kind = (c.modules, c.condition, c.agreement, c.agree_max_rounds)
        if kind not in probed:
            if progress:
                print(f"reproduce: measuring {t.arm.key}", file=sys.stderr)
            probed[kind] = probe(dataclasses.replace(c, seed=0))
        out[t.arm.key] = probed[kind]
    return out


def task_cpu(t: Task, speed: tuple[float, float]) -> float:
    """Estimated CPU seconds of a task at its cap: each chunk's fixed cost, every
    episode's, times SAFETY."""
    fixed, per = speed
    chunks = len(checkpoints(t.cfg.episodes, t.plateau)) if t.plateau else 1
    return SAFETY * (chunks * fixed + t.cfg.episodes * per)


# a checking swarm, roughly (docs/benchmarks.md's swarm rows): start and stop, then each
# step and each episode's end; the swarm's processes share the machine's cores
SWARM_START_S, SWARM_MODULE_STEP_S, SWARM_END_S = 10.0, 2.5e-4, 2.0


def swarm_seconds(n: int, steps: int, episodes: int) -> float:
    return SWARM_START_S + episodes * (steps * n * SWARM_MODULE_STEP_S + SWARM_END_S)


def planned(out: Path, prof: Profile, seeds: int, S: Setup,
            alphas: dict[int, float] | None = None) -> tuple[list[Task], list[Task]]:
    """The sweep's tasks and the main ones (at ``alphas``; the grid's first before the
    sweep has chosen: the cost does not depend on alpha)."""
    first = alphas or {n: S.alphas[0] for n in S.sizes}
    return (plan(out, prof, S.sweep_seeds, sweep_arms(S)),
            plan(out, prof, seeds, main_arms(S, first)))


def plan_rows(sweep: list[Task], main: list[Task], speed: dict, S: Setup) -> list[list]:
    """A row per arm: its runs, episodes (cap), measured ms an episode, estimated CPU s."""
    rows = []
    for tasks in (sweep, main):
        by_arm: dict[str, list[Task]] = {}
        for t in tasks:
            by_arm.setdefault(t.arm.key, []).append(t)
        for key, ts in by_arm.items():
            rows.append([key, len(ts), ts[0].cfg.steps, ts[0].cfg.episodes,
                         1000 * speed[key][1], sum(task_cpu(t, speed[key]) for t in ts)])
    for n, e in S.swarm_check.items():
        arms = [k for k in schemes_at(S, n) if S.swarm_arms is None or k in S.swarm_arms]
        rows.append([f"swarm checks at {n}", len(arms), steps_for(*SIZES[n]), e, math.nan,
                     2 * len(arms) * swarm_seconds(n, steps_for(*SIZES[n]), e)])
    return rows


def plan_text(rows: list[list], jobs: int) -> str:
    """The plan as a table, with the total CPU time and the wall time on ``jobs`` cores."""
    from ...files.progress import fmt_time
    total = sum(r[5] for r in rows)
    lines = [f"{'arm':32s} {'runs':>5s} {'T':>4s} {'episodes':>9s} {'ms/ep':>7s} "
             f"{'CPU (est.)':>11s}"]
    lines += [f"{r[0]:32s} {r[1]:5d} {r[2]:4d} {r[3]:9,d} "
              + ("      -" if not math.isfinite(r[4]) else f"{r[4]:7.2f}")
              + f" {fmt_time(r[5]):>11s}" for r in rows]
    lines.append(f"total: {fmt_time(total)} of CPU ({total / 3600:.2f} h), about "
                 f"{fmt_time(total / jobs)} on {jobs} cores, every run at its cap and "
                 f"x{SAFETY:g} on the measured speed (swarm checks: CPU as 2 x their wall)")
    return "\n".join(lines)


def dry_run(out: Path, prof: Profile, seeds: int, jobs: int, progress: bool) -> dict:
    """No runs: the engine's speed at each arm measured (``probe``), the plan printed."""
    S = SETUPS[prof.name]
    sweep, main = planned(out, prof, seeds, S)
    speed = speeds(sweep + main, progress)
    rows = plan_rows(sweep, main, speed, S)
    print(plan_text(rows, jobs))
    return {"runs": len(sweep) + len(main), "skipped": 0, "ran": 0, "failed": [],
            "run_seconds": 0.0, "jobs": jobs, "out": str(out), "scheduler": None,
            "estimate_cpu_seconds": round(sum(r[5] for r in rows), 1), "dry_run": True}
