"""``swarm reproduce``: the paper's experiments, their sweep runner and the report.

Profiles fix the episodes and seeds; every other setting follows the paper or
MODEL.md. Each learning run is one call of ``simulate`` into its own folder,

    DIR/runs/<group>/<arm>/seed<k>/

written first as ``.seed<k>.tmp`` and renamed when complete, so a run counts as
done exactly when its folder (with summary.json) exists. A rerun skips done runs.
Runs shared by two figures (Fig. 2a and 2b share ``dgaps`` and ``common-reward``;
Fig. 4b and the beyond-the-paper row share ``centralized`` and ``agree-all``) run
once. When every run is done, the report is (re)built: ``report.md``, PNG figures,
and the headline numbers as JSON and CSV.
"""
from __future__ import annotations

import argparse
import concurrent.futures as cf
import csv
import json
import math
import multiprocessing
import os
import shutil
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .cli import int_at_least
from .config import RunConfig
from .outputs import final_window, provenance, read_curve, smooth, write_json
from .stats import mean_se, welch

SMOOTH_WINDOW = 100  # the paper's 100-point window
LEARNED_FRACTION = 0.8  # learning time: first episode reaching 80% of the final value
ALPHA = 0.05  # significance level of every test
TESTS_PER_POLICY = 10  # the paper's 10 test runs per learned policy


# ---------------------------------------------------------------- profiles and arms

@dataclass(frozen=True)
class Profile:
    name: str
    fig2_episodes: int  # Fig. 2a, 2b and 3b
    fig4_episodes: int  # Fig. 4a, 4b, Table 1 and the beyond-the-paper row
    seeds: int


PROFILES = {
    "tiny": Profile("tiny", 30, 20, 2),
    "quick": Profile("quick", 10_000, 3_000, 10),
    "paper": Profile("paper", 100_000, 10_000, 10),
}

# The paper's Sect. 4.2 schedule (Fig. 2, 3b): alpha 0.01 -> 0.001, beta 1 -> 3, 7,000 episodes.
SECT42 = dict(alpha_start=0.01, alpha_end=0.001, alpha_episodes=7000,
              beta_start=1.0, beta_end=3.0, beta_episodes=7000)


def fig4_schedule(alpha: float) -> dict:
    """Fig. 4: alpha from ``alpha`` to a tenth over 1,500 episodes, beta 1 -> 3 over 1,500
    (MODEL.md choice), rates used as they are (alpha_scale = 1, MODEL.md choice)."""
    return dict(alpha_start=alpha, alpha_end=alpha / 10, alpha_episodes=1500,
                beta_start=1.0, beta_end=3.0, beta_episodes=1500, alpha_scale=1.0)


@dataclass(frozen=True)
class Arm:
    """One learning setup, run once per seed."""
    group: str  # folder under runs/: fig2, fig4a, fig4b
    label: str  # folder under the group
    legend: str
    settings: dict = field(hash=False, compare=False)
    length: str = "fig2"  # which profile episode count applies: fig2 or fig4

    @property
    def key(self) -> str:
        return f"{self.group}/{self.label}"

    def config(self, profile: Profile, seed: int) -> RunConfig:
        episodes = profile.fig2_episodes if self.length == "fig2" else profile.fig4_episodes
        # the paper's figures use its Alg. 2 unless an arm names another scheme
        settings = {"agreement": "neighbour-average", **self.settings}
        return RunConfig(**settings, episodes=episodes, seed=seed).resolved()


def _arms() -> dict[str, Arm]:
    arms = []
    for cond in ("dgaps", "common-reward", "agree-reward", "agree-reward-step"):
        arms.append(Arm("fig2", cond, cond, dict(modules=15, condition=cond, alpha_scale=1.0,
                                                 **SECT42)))
    for scale in (1, 10):
        arms.append(Arm("fig2", f"agree-all-x{scale}", f"agree-all, alpha x{scale}",
                        dict(modules=15, condition="agree-all", **SECT42,
                             alpha_scale=float(scale))))
    for group, modules, alpha in (("fig4a", 15, 0.1), ("fig4b", 20, 0.2)):
        for cond in ("centralized", "dgaps", "agree-all"):
            arms.append(Arm(group, cond, cond, dict(modules=modules, condition=cond,
                                                    **fig4_schedule(alpha)), "fig4"))
    arms.append(Arm("fig4b", "agree-all-pairwise", "agree-all, pairwise (beyond the paper)",
                    dict(modules=20, condition="agree-all", agreement="pairwise",
                         **fig4_schedule(0.2)), "fig4"))
    return {a.key: a for a in arms}


ARMS = _arms()

# figure -> (title, arms drawn)
FIGURES = {
    "fig2a": ("Fig. 2a: agreement on reward, 15 modules (T=50)",
              ["fig2/dgaps", "fig2/common-reward", "fig2/agree-reward", "fig2/agree-reward-step"]),
    "fig2b": ("Fig. 2b: agreement on reward and experience, 15 modules (T=50)",
              ["fig2/dgaps", "fig2/common-reward", "fig2/agree-all-x1", "fig2/agree-all-x10"]),
    "fig4a": ("Fig. 4a: 15 modules (T=50), alpha 0.1 -> 0.01",
              ["fig4a/centralized", "fig4a/dgaps", "fig4a/agree-all"]),
    "fig4b": ("Fig. 4b: 20 modules (T=100), alpha 0.2 -> 0.02 (dashed: beyond the paper)",
              ["fig4b/centralized", "fig4b/dgaps", "fig4b/agree-all", "fig4b/agree-all-pairwise"]),
}

# Table 1 of the paper: mean non-gait runs out of 10, +- s.e., over 10 policies
PAPER_TABLE1 = {
    "dgaps": ((10.0, 0.0), (10.0, 0.0)),
    "centralized": ((0.1, 0.1), (5.0, 1.7)),
    "agree-all": ((1.1, 1.0), (6.0, 1.6)),
}
TABLE1_NAMES = {"dgaps": "Distributed GAPS (DGAPS)", "centralized": "Centralized GAPS",
                "agree-all": "DGAPS with agreement on R^i and C^i"}

# relative cost of an episode by condition (15 modules, T = 50 is 1); for the ETA only
COST = {"dgaps": 1.0, "common-reward": 1.0, "centralized": 1.0, "agree-reward-step": 1.3,
        "agree-reward": 1.6, "agree-all": 2.3}


def episode_cost(cfg: RunConfig) -> float:
    return COST.get(cfg.condition, 2.0) * cfg.modules * cfg.steps / 750.0


# ---------------------------------------------------------------- the tasks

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
    def cost(self) -> float:
        return self.cfg.episodes * episode_cost(self.cfg)

    def done(self) -> bool:
        return (self.final / "summary.json").exists()


def plan(out: Path, profile: Profile, seeds: int | None = None) -> list[Task]:
    n = profile.seeds if seeds is None else seeds
    return [Task(arm, s, arm.config(profile, s), out / "runs" / arm.group / arm.label / f"seed{s}")
            for arm in ARMS.values() for s in range(n)]


def _run_task(cfg_dict: dict, final: str, tmp: str) -> dict:
    """Worker: one learning run into ``tmp``, renamed to ``final`` when complete."""
    from .sim import simulate
    final_p, tmp_p = Path(final), Path(tmp)
    if tmp_p.exists():
        shutil.rmtree(tmp_p)
    res = simulate(RunConfig.from_dict(cfg_dict), out=tmp_p, force=True)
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


def _fmt_time(s: float) -> str:
    if not math.isfinite(s):
        return "?"
    s = int(round(s))
    h, rest = divmod(s, 3600)
    m, sec = divmod(rest, 60)
    return f"{h}:{m:02d}:{sec:02d}" if h else f"{m}:{sec:02d}"


class SweepProgress:
    """Overall progress on stderr, weighted by each run's estimated cost, with an ETA."""

    def __init__(self, tasks: list[Task], n_done_before: int, enabled: bool = True):
        self.tasks = tasks
        self.total = sum(t.cost for t in tasks)
        self.finished: set[int] = set()
        self.n_before = n_done_before
        self.n_all = n_done_before + len(tasks)
        self.counter = _CurveCounter()
        self.enabled = enabled
        self.tty = sys.stderr.isatty()
        self.t0 = time.perf_counter()
        self.last = 0.0
        self.every = 0.5 if self.tty else 10.0

    def fraction_done(self) -> float:
        done = 0.0
        for i, t in enumerate(self.tasks):
            if i in self.finished:
                done += t.cost
            else:
                ep = self.counter.episodes(t.tmp / "curve.csv")
                done += min(ep, t.cfg.episodes) * episode_cost(t.cfg)
        return done / self.total if self.total else 1.0

    def update(self, force: bool = False) -> None:
        now = time.perf_counter()
        if not self.enabled or (not force and now - self.last < self.every):
            return
        self.last = now
        frac = self.fraction_done()
        el = now - self.t0
        left = el * (1 - frac) / frac if frac > 0.005 else math.nan
        bar = "#" * int(frac * 24)
        line = (f"reproduce [{bar:<24}] {self.n_before + len(self.finished)}/{self.n_all} runs"
                f"  {100 * frac:5.1f}%  elapsed {_fmt_time(el)}  left ~{_fmt_time(left)}")
        sys.stderr.write(("\r" + line + "  ") if self.tty else (line + "\n"))
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            self.update(force=True)
            if self.tty:
                sys.stderr.write("\n")
            sys.stderr.flush()


def _pool(jobs: int) -> cf.ProcessPoolExecutor:
    return cf.ProcessPoolExecutor(max_workers=jobs, mp_context=multiprocessing.get_context("fork"))


def run_tasks(tasks: list[Task], jobs: int, progress: bool = True,
              n_done_before: int = 0) -> list[tuple[Task, str]]:
    """Run the tasks on ``jobs`` processes, longest first; return the failures."""
    todo = sorted(tasks, key=lambda t: -t.cost)
    bar = SweepProgress(todo, n_done_before, enabled=progress)
    failures: list[tuple[Task, str]] = []
    if not todo:
        return failures
    pool = _pool(jobs)
    try:
        futures = {pool.submit(_run_task, t.cfg.to_dict(), str(t.final), str(t.tmp)): i
                   for i, t in enumerate(todo)}
        pending = set(futures)
        while pending:
            finished, pending = cf.wait(pending, timeout=0.5, return_when=cf.FIRST_COMPLETED)
            for fut in finished:
                i = futures[fut]
                bar.finished.add(i)
                try:
                    fut.result()
                except Exception as e:  # a failed run is reported, the rest go on
                    failures.append((todo[i], f"{type(e).__name__}: {e}"))
            bar.update(force=bool(finished) and bar.tty)
    except BaseException:
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    finally:
        bar.close()
    pool.shutdown(wait=True)
    return failures


# ---------------------------------------------------------------- analysis of one run

def learning_time(smoothed: np.ndarray, final: float, fraction: float = LEARNED_FRACTION) -> float:
    """First episode whose smoothed value reaches ``fraction`` of ``final``; NaN when the
    final value is not positive (nothing learned) or it is never reached."""
    if not final > 0:
        return math.nan
    hit = np.nonzero(smoothed >= fraction * final)[0]
    return float(hit[0]) if len(hit) else math.nan


def time_to(smoothed: np.ndarray, level: float) -> float:
    """First episode whose smoothed value reaches ``level``; the run length when never."""
    hit = np.nonzero(smoothed >= level)[0]
    return float(hit[0]) if len(hit) else float(len(smoothed))


def _analyse_run(run_dir: str, tests: int) -> dict:
    """Worker: a finished run's curve and its test episodes (also written to eval.json)."""
    from .evaluate import evaluate_run
    d = Path(run_dir)
    curve = read_curve(d / "curve.csv")
    summary = json.loads((d / "summary.json").read_text())
    ev = evaluate_run(d, tests=tests)
    write_json(d / "eval.json", ev)
    return {"com": curve["com_displacement"], "used": curve["reward_used"],
            "rounds": curve["agreement_rounds"], "summary": summary, "eval": ev}


@dataclass
class ArmData:
    arm: Arm
    seeds: list[int]
    com: np.ndarray  # (seeds, episodes)
    used: np.ndarray
    rounds: np.ndarray
    evals: list[dict]
    wall: float  # summed run wall time (s)

    @property
    def smoothed(self) -> np.ndarray:
        return np.stack([smooth(c, SMOOTH_WINDOW) for c in self.com])

    @property
    def episodes(self) -> int:
        return self.com.shape[1]

    @property
    def finals(self) -> np.ndarray:
        w = final_window(self.episodes)
        return self.com[:, -w:].mean(axis=1)

    @property
    def finals_used(self) -> np.ndarray:
        w = final_window(self.episodes)
        return self.used[:, -w:].mean(axis=1)

    @property
    def learning_times(self) -> np.ndarray:
        return np.array([learning_time(s, f) for s, f in zip(self.smoothed, self.finals)])

    def times_to(self, level: float) -> np.ndarray:
        return np.array([time_to(s, level) for s in self.smoothed])

    @property
    def stuck(self) -> np.ndarray:
        return np.array([e["stuck"] for e in self.evals], dtype=float)

    def tests(self) -> list[dict]:
        return [t for e in self.evals for t in e["per_test"]]

    def compactness(self) -> np.ndarray:
        """Per policy: mean face neighbours per module over the last window of its gait
        tests (NaN for a policy without a gait)."""
        out = []
        for e in self.evals:
            g = [t["neighbours_last_window"] for t in e["per_test"] if not t["stuck"]]
            out.append(float(np.mean(g)) if g else math.nan)
        return np.array(out)

    def widths(self) -> np.ndarray:
        out = []
        for e in self.evals:
            g = [t["width_final"] for t in e["per_test"] if not t["stuck"]]
            out.append(float(np.mean(g)) if g else math.nan)
        return np.array(out)


def random_policy_baseline(modules: int, tests: int = 200) -> tuple[float, float]:
    """(mean, s.e.) CoM displacement after T steps of the uniform random policy."""
    from .evaluate import run_test_episode
    cfg = RunConfig(modules=modules, condition="dgaps", episodes=1, seed=0).resolved()
    theta = np.zeros((modules, 256, 9))
    vals = [run_test_episode(theta, cfg, k, cfg.steps, beta=1.0).com[-1] for k in range(tests)]
    return mean_se(vals)


# ---------------------------------------------------------------- verdicts

REPRODUCED, PARTLY, NOT, NA = "reproduced", "partly reproduced", "not reproduced", "not measurable"
SUPPORTED = {REPRODUCED: "supported", PARTLY: "partly supported", NOT: "not supported",
             NA: NA}


def _p(w) -> str:
    return "n/a" if w.p is None or not math.isfinite(w.p) else (
        f"{w.p:.2g}" if w.p >= 1e-4 else f"{w.p:.1e}")


def _ms(values, digits=2) -> str:
    m, s = mean_se(values)
    if not math.isfinite(m):
        return "n/a"
    return f"{m:.{digits}f} ± {s:.{digits}f}"


def better(a, b, higher=True):
    """Verdict for "a is significantly higher (lower) than b"."""
    w = welch(a, b)
    if not math.isfinite(w.p):
        return NA, w
    right = (w.mean_a > w.mean_b) if higher else (w.mean_a < w.mean_b)
    if right and w.p < ALPHA:
        return REPRODUCED, w
    return (PARTLY if right else NOT), w


def same(a, b, rel=0.10):
    """Verdict for "no significant difference between a and b"."""
    w = welch(a, b)
    if not math.isfinite(w.p):
        return NA, w
    if w.p >= ALPHA:
        return REPRODUCED, w
    scale = max(abs(w.mean_a), abs(w.mean_b))
    return (PARTLY if scale > 0 and abs(w.mean_a - w.mean_b) <= rel * scale else NOT), w


THRESHOLDS = [
    f"Significance: two-sided Welch t-test, p < {ALPHA}. Every test is over the runs "
    f"(seeds) of the two conditions.",
    "'A better than B': reproduced when mean A > mean B with p < 0.05; partly when the "
    "direction is right but p >= 0.05; not reproduced otherwise.",
    "'No difference between A and B': reproduced when p >= 0.05; partly when p < 0.05 but "
    "the means differ by at most 10% of the larger; not reproduced otherwise.",
    f"Final performance: mean CoM displacement of the last 1,000 episodes (the last 10% of "
    f"a shorter run). Learning time: first episode at which the run's {SMOOTH_WINDOW}-episode "
    f"smoothed curve reaches {LEARNED_FRACTION:.0%} of its own final value (undefined when "
    f"the final value is not positive).",
    f"Time to a good policy (Fig. 2b): first episode at which the smoothed curve reaches "
    f"{LEARNED_FRACTION:.0%} of the mean final value of common-reward (the paper's "
    f"reference); a run that never does counts as its full length.",
    "'DGAPS learns nothing beyond a random policy': reproduced when DGAPS's final value is "
    "within 25% of the way from the uniform random policy's CoM displacement to "
    "common-reward's final value; partly within 50%; not reproduced beyond that.",
    "'Agreement learns better than common reward for much of the curve': reproduced when "
    "the mean smoothed agree-reward curve is above common-reward's in at least 50% of the "
    "episodes; partly at least 25%.",
    "Fig. 3a effect: over the configurations that the Fig. 2a policies reach after T test "
    "steps with a positive mean reward R, reproduced when the neighbour-average value "
    "R^ < R in at least 75% of them and mean R^/R < 0.9; partly when R^ < R in more than 50%.",
    "Fig. 3b 'similar numbers of stuck policies': reproduced when none of the three pairwise "
    "tests on stuck counts is significant; partly when one is; not reproduced otherwise.",
    "Table 1: four checks - DGAPS mean >= 9 of 10 at both sizes; centralized <= agreement at "
    "both sizes; both centralized and agreement have more non-gait runs at 20 than at 15 "
    "modules; centralized has fewer than 5 of 10 at 15 modules. Reproduced when all four "
    "hold, partly when at least two do.",
    "Compactness: mean number of face neighbours per module over the last T steps of gait "
    "test episodes; 'agreement gaits are more compact' tested as 'agree-all higher than "
    "centralized' at 20 modules.",
]


def _claims(D: dict[str, ArmData], rnd: dict[int, tuple[float, float]]) -> list[dict]:
    """Every claim of the paper's Sect. 4 (and the beyond-the-paper row), judged on D."""
    C = []

    def add(cid, where, claim, verdict, evidence, why_not="", why_yes=""):
        reason = why_yes if verdict == REPRODUCED else (why_not or why_yes)
        C.append({"id": cid, "where": where, "claim": claim, "verdict": verdict,
                  "evidence": evidence, "reason": reason})

    f = {k: v.finals for k, v in D.items()}
    lt = {k: v.learning_times for k, v in D.items()}
    ep2 = D["fig2/dgaps"].episodes

    # --- Sect. 4.3, Fig. 2a
    v, w = better(f["fig2/agree-reward-step"], f["fig2/dgaps"])
    add("2a-step-vs-dgaps", "Sect. 4.3, Fig. 2a",
        "Not-quite-agreeing on a common reward (agree-reward-step) is significantly better "
        "than each module's own reward (dgaps).", v,
        f"final {_ms(f['fig2/agree-reward-step'])} vs {_ms(f['fig2/dgaps'])}, p = {_p(w)}",
        why_not="Our DGAPS learns more than the paper's (see the DGAPS claim), which narrows "
                "the gap to agree-reward-step.")
    used = {k: v.finals_used for k, v in D.items()}
    v, w = better(f["fig2/agree-reward-step"], used["fig2/agree-reward-step"])
    wp = welch(f["fig2/agree-reward"], f["fig2/agree-reward-step"])
    add("2a-step-lower", "Sect. 4.3, Fig. 2a",
        "Averaging during the episode (agree-reward-step) stops before agreement has "
        "converged, which results in lower rewards: the modules' estimates at the end of an "
        "episode are below the true mean reward.", v,
        f"final episodes of agree-reward-step: true mean reward {_ms(f['fig2/agree-reward-step'])}"
        f", mean estimate used {_ms(used['fig2/agree-reward-step'])} (p = {_p(w)}); learned "
        f"performance agree-reward {_ms(f['fig2/agree-reward'])} vs agree-reward-step "
        f"{_ms(f['fig2/agree-reward-step'])} (p = {_p(wp)})",
        why_not="MODEL.md's agree-reward-step adds each step's own displacement to a running "
                "estimate and makes two full exchange rounds per step (2T rounds an episode); "
                "the paper does not say how its running estimate was kept.")
    v, w = same(f["fig2/common-reward"], f["fig2/agree-reward"])
    add("2a-agree-eq-common", "Sect. 4.3, Fig. 2a",
        "No significant difference between DGAPS with the given common mean reward and "
        "agreement run at the end of each episode.", v,
        f"final common-reward {_ms(f['fig2/common-reward'])} vs agree-reward "
        f"{_ms(f['fig2/agree-reward'])}, p = {_p(w)}",
        why_not="MODEL.md's neighbour-average agreement converges to the (n_i + 1)-weighted "
                "mean, not the plain mean (the Fig. 3a effect), so agree-reward learns from a "
                "different reward than common-reward.")
    v, w = better(lt["fig2/agree-reward-step"], lt["fig2/agree-reward"])
    add("2a-step-later", "Sect. 4.3, Fig. 2a",
        "Agreement during locomotion (two exchanges per step) gives a significantly later "
        "learning convergence than agreement at the end of episodes.", v,
        f"learning time agree-reward-step {_ms(lt['fig2/agree-reward-step'], 0)} vs "
        f"agree-reward {_ms(lt['fig2/agree-reward'], 0)} episodes, p = {_p(w)}",
        why_not="See the claim on lower rewards: with MODEL.md's running estimate and 2 rounds "
                "per step, agree-reward-step's reward is close to the converged one.")
    dg, cr = float(np.mean(f["fig2/dgaps"])), float(np.mean(f["fig2/common-reward"]))
    r15 = rnd[15][0]
    span = cr - r15
    frac = (dg - r15) / span if span > 0 else math.nan
    v = NA if not math.isfinite(frac) else (
        REPRODUCED if frac <= 0.25 else PARTLY if frac <= 0.5 else NOT)
    add("2a-dgaps-random", "Sect. 4.3, Fig. 2a",
        "Basic DGAPS with no agreement fails to learn anything beyond essentially a random "
        "policy.", v,
        f"dgaps final {_ms(f['fig2/dgaps'])}; uniform random policy {rnd[15][0]:.2f} ± "
        f"{rnd[15][1]:.2f}; common-reward {_ms(f['fig2/common-reward'])}; dgaps covers "
        f"{frac:.0%} of the way from random to common-reward" if math.isfinite(frac) else
        f"dgaps final {_ms(f['fig2/dgaps'])}; common-reward does not beat the random policy",
        why_not="In our model a module's own displacement is a more telling reward than the "
                "paper found. The paper's simulator [16] is not specified at MODEL.md's level "
                "of detail; MODEL.md's choices that bear on it: the moves are applied one "
                "module at a time in a fresh random order, each checked at its own turn; the "
                "start is a 5x3 rectangle; theta starts uniform on [0, 0.01); and the update "
                "has no factor beta.")
    sa = D["fig2/agree-reward"].smoothed.mean(axis=0)
    sc = D["fig2/common-reward"].smoothed.mean(axis=0)
    above = float(np.mean(sa > sc))
    v = REPRODUCED if above >= 0.5 else PARTLY if above >= 0.25 else NOT
    add("2a-agree-above-common", "Sect. 4.3, Fig. 2a",
        "Agreement at the end of each episode seems to learn better than the given common "
        "average R for much of the learning curve.", v,
        f"the mean smoothed agree-reward curve is above common-reward's in {above:.0%} of "
        f"{ep2} episodes",
        why_not="The paper itself gives this as an impression ('seems'), without a test.")

    # --- Fig. 3a
    tests = [t for k in ("fig2/common-reward", "fig2/agree-reward", "fig2/agree-reward-step",
                         "fig2/dgaps") for t in D[k].tests()]
    pos = [t for t in tests if t["reward_T"] > 1e-9]
    if pos:
        lower = float(np.mean([t["agreed_T"] < t["reward_T"] - 1e-9 for t in pos]))
        ratio = float(np.mean([t["agreed_T"] / t["reward_T"] for t in pos]))
        stuck_pos = [t for t in pos if t["stuck"]]
        v = REPRODUCED if (lower >= 0.75 and ratio < 0.9) else PARTLY if lower > 0.5 else NOT
        ev = (f"{len(pos)} end configurations (after T test steps) with R > 0: R^ < R in "
              f"{lower:.0%}, mean R^/R = {ratio:.2f}")
        if stuck_pos:
            ev += (f"; in the {len(stuck_pos)} from stuck tests mean R^/R = "
                   f"{np.mean([t['agreed_T'] / t['reward_T'] for t in stuck_pos]):.2f}")
    else:
        v, ev = NA, "no end configuration with a positive mean reward"
    add("3a-modified-reward", "Sect. 4.3, Fig. 3a",
        "In configurations that form an arm, the modules with the greatest rewards have the "
        "fewest neighbours, so neighbour-average agreement converges below the true mean "
        "reward (the paper's example: R = 2.4, R^ = 0.63).", v, ev,
        why_not="In the end configurations our policies reach, rewards are not concentrated "
                "on weakly connected modules; MODEL.md's neighbour-average limit weights each "
                "reward by n_i + 1.")

    # --- Fig. 3b
    s = {k: D[f"fig2/{k}"].stuck for k in ("common-reward", "agree-reward", "agree-reward-step")}
    pairs = [("common-reward", "agree-reward"), ("common-reward", "agree-reward-step"),
             ("agree-reward", "agree-reward-step")]
    ws = [welch(s[a], s[b]) for a, b in pairs]
    sig = sum(1 for w in ws if math.isfinite(w.p) and w.p < ALPHA)
    finite = [w for w in ws if math.isfinite(w.p)]
    v = NA if not finite else REPRODUCED if sig == 0 else PARTLY if sig == 1 else NOT
    add("3b-similar-stuck", "Sect. 4.3, Fig. 3b",
        "Both types of agreement and the baseline with common reward generate similar numbers "
        "of non-gait policies (the hypothesis of fewer stuck runs with agreement is not "
        "supported).", v,
        "; ".join(f"{k} {_ms(s[k], 1)}" for k in s) + " stuck of 10; pairwise p = " +
        ", ".join(_p(w) for w in ws),
        why_not=f"The stuck counts depend on how long the policies learned ({ep2:,} episodes "
                f"here, 100,000 in the paper) and on the eval criterion, which the paper does "
                f"not state (ours: 3T steps at the final beta with MODEL.md's test streams, "
                f"stuck when the CoM advances < 1 cell over the last T).")

    # --- Sect. 4.4, Fig. 2b
    level = LEARNED_FRACTION * float(np.mean(f["fig2/common-reward"]))
    tt = {k: D[k].times_to(level) for k in ("fig2/agree-all-x10", "fig2/agree-all-x1",
                                            "fig2/common-reward", "fig2/dgaps")}
    v1, w1 = better(tt["fig2/agree-all-x10"], tt["fig2/common-reward"], higher=False)
    v2, w2 = better(tt["fig2/agree-all-x10"], tt["fig2/dgaps"], higher=False)
    v = REPRODUCED if (v1 == REPRODUCED and v2 == REPRODUCED) else (
        NOT if NOT in (v1, v2) and REPRODUCED not in (v1, v2) else
        NA if NA in (v1, v2) else PARTLY)
    add("2b-experience-earlier", "Sect. 4.4, Fig. 2b",
        "Including exchanges of experience counts (agree-all, alpha x10) results in dramatic "
        "improvement in how early good policies are found.", v,
        f"episodes to reach {level:.2f} (80% of common-reward's final): agree-all x10 "
        f"{_ms(tt['fig2/agree-all-x10'], 0)}, common-reward {_ms(tt['fig2/common-reward'], 0)} "
        f"(p = {_p(w1)}), dgaps {_ms(tt['fig2/dgaps'], 0)} (p = {_p(w2)}); final agree-all x10 "
        f"{_ms(f['fig2/agree-all-x10'])}",
        why_not="MODEL.md's agree-all averages the counts (the paper's Alg. 2), so with alpha "
                "x10 its steps are about 10/N of a summed-count update; how much faster it "
                "learns than one module's own counts depends on that scale.")
    v, w = better(tt["fig2/agree-all-x10"], tt["fig2/agree-all-x1"], higher=False)
    add("2b-scale-matters", "Sect. 4.4, Fig. 2b",
        "There is a significant difference in learning speed between the original learning "
        "rate and the rate scaled (x10) to account for the averaging of experience.", v,
        f"episodes to reach {level:.2f}: x10 {_ms(tt['fig2/agree-all-x10'], 0)}, "
        f"x1 {_ms(tt['fig2/agree-all-x1'], 0)}, p = {_p(w)}; final x10 "
        f"{_ms(f['fig2/agree-all-x10'])}, x1 {_ms(f['fig2/agree-all-x1'])}",
        why_not="With MODEL.md's averaged counts, alpha x1 makes steps N times smaller than a "
                "summed-count update; if both reach the level late or never, the test cannot "
                "separate them within the profile's episodes.")

    # --- Fig. 4a
    va, wa = same(f["fig4a/agree-all"], f["fig4a/centralized"])
    vb, wb = same(lt["fig4a/agree-all"], lt["fig4a/centralized"])
    v = REPRODUCED if va == vb == REPRODUCED else NOT if va == vb == NOT else (
        NA if NA in (va, vb) else PARTLY)
    add("4a-agree-eq-central", "Sect. 4.4, Fig. 4a",
        "With 15 modules, DGAPS with agreement on reward and experience learns just as fast "
        "and just as well as centralized GAPS (no significant difference).", v,
        f"final agree-all {_ms(f['fig4a/agree-all'])} vs centralized "
        f"{_ms(f['fig4a/centralized'])} (p = {_p(wa)}); learning time "
        f"{_ms(lt['fig4a/agree-all'], 0)} vs {_ms(lt['fig4a/centralized'], 0)} (p = {_p(wb)})",
        why_not="MODEL.md reads Fig. 4's rates as already scaled (alpha_scale = 1) and uses the "
                "mean form of the centralized update, so both take steps of one size; the "
                "remaining differences are neighbour-average's weighted reward and counts.")

    # --- Fig. 4b
    v, w = better(f["fig4b/centralized"], f["fig4b/agree-all"])
    v4b = v
    wd = welch(f["fig4b/centralized"], f["fig4b/dgaps"])
    add("4b-agree-below-central", "Sect. 4.4, Fig. 4b",
        "With 20 modules (T=100), agreement-based distributed learning gets significantly "
        "less reward than centralized GAPS.", v,
        f"final centralized {_ms(f['fig4b/centralized'])} vs agree-all "
        f"{_ms(f['fig4b/agree-all'])} (p = {_p(w)}); dgaps {_ms(f['fig4b/dgaps'])} "
        f"(vs centralized p = {_p(wd)})",
        why_not="With MODEL.md's reading of the Fig. 4 rates (alpha_scale = 1, centralized in "
                "the mean form), neighbour-average agree-all differs from centralized only "
                "by its weighted reward and count averages. "
                + ("In our runs that modification gets agree-all more reward than centralized, "
                   "not less (see the beyond-the-paper row, where exact pairwise averaging "
                   "removes the difference)." if w.mean_b > w.mean_a else
                   "In our runs it costs agree-all less reward than the paper found.")
                + " With the paper's sum form of the central update and alpha scaled by about "
                  "N for agreement (its Sect. 3.2), the step sizes would differ between the "
                  "two, which MODEL.md's reading rules out.")

    # --- Table 1
    t1 = {k: (D[f"fig4a/{k}"].stuck, D[f"fig4b/{k}"].stuck) for k in PAPER_TABLE1}
    m = {k: (float(np.mean(a)), float(np.mean(b))) for k, (a, b) in t1.items()}
    checks = [m["dgaps"][0] >= 9 and m["dgaps"][1] >= 9,
              m["centralized"][0] <= m["agree-all"][0] and m["centralized"][1] <= m["agree-all"][1],
              m["centralized"][1] > m["centralized"][0] and m["agree-all"][1] > m["agree-all"][0],
              m["centralized"][0] < 5]
    k_ok = sum(checks)
    v = REPRODUCED if k_ok == 4 else PARTLY if k_ok >= 2 else NOT
    names = ["DGAPS >= 9/10 at both sizes", "centralized <= agreement at both sizes",
             "more non-gait runs at 20 than 15 modules", "centralized < 5/10 at 15 modules"]
    add("t1-nongait", "Sect. 4.4, Table 1",
        "DGAPS always ends in non-gait local optima (10/10); agreement on reward and experience "
        "is slightly more likely to find non-gait optima than centralized GAPS; both more so "
        "at 20 modules.", v,
        "; ".join(f"{k}: {m[k][0]:.1f} / {m[k][1]:.1f}" for k in m) + " (15 / 20 modules). "
        "Checks: " + ", ".join(f"{n} {'yes' if c else 'no'}" for n, c in zip(names, checks)),
        why_not=f"Our Fig. 4 policies learned {D['fig4a/dgaps'].episodes:,} episodes (the "
                f"paper's Fig. 4 shows 10,000), and our eval criterion (3T steps at the final "
                f"beta, stuck when the CoM advances < 1 cell over the last T) may differ from "
                f"the paper's unstated one. MODEL.md's reading of the Fig. 4 rates "
                f"(alpha_scale = 1) sets how far each learner gets in that time.")

    # --- compactness
    ca, cc = D["fig4b/agree-all"].compactness(), D["fig4b/centralized"].compactness()
    v, w = better(ca, cc)
    add("5-compact-gaits", "Sect. 4.4, Fig. 5",
        "Gaits found by agreement are more compact than those found by centralized GAPS "
        "(20 modules).", v,
        f"mean face neighbours per module in gait tests: agree-all {_ms(ca)} vs centralized "
        f"{_ms(cc)}, p = {_p(w)}; final width {_ms(D['fig4b/agree-all'].widths(), 1)} vs "
        f"{_ms(D['fig4b/centralized'].widths(), 1)} cells",
        why_not="The paper shows one example gait per method (Fig. 5); the difference need "
                "not hold on average.")

    # --- beyond the paper
    fp, fa, fc = f["fig4b/agree-all-pairwise"], f["fig4b/agree-all"], f["fig4b/centralized"]
    vs, ws_ = same(fp, fc)
    wna = welch(fa, fp)  # neighbour-average vs pairwise
    differs = math.isfinite(wna.p) and wna.p < ALPHA
    if not math.isfinite(ws_.p) or not math.isfinite(wna.p):
        vv, note = NA, "too few runs to test"
    elif v4b == REPRODUCED:  # the paper's gap is in our data
        above = differs and wna.mean_b > wna.mean_a
        vv = REPRODUCED if (vs == REPRODUCED and above) else (
            PARTLY if (vs == REPRODUCED or above) else NOT)
        note = ("neighbour-average agree-all is significantly below centralized, as in the "
                "paper; pairwise " + ("matches centralized" if vs == REPRODUCED else
                                      "does not match centralized") +
                (" and is significantly above neighbour-average" if above else ""))
    else:
        direction = "above" if fa.mean() > fc.mean() else "below"
        if vs == REPRODUCED and differs:
            vv = PARTLY
            note = (f"pairwise matches centralized, as Eq. 6 predicts, and neighbour-average "
                    f"differs significantly from pairwise: its modified reward changes what "
                    f"is learned. But neighbour-average agree-all is {direction} centralized "
                    f"here, so there is no Fig. 4b gap for pairwise agreement to close")
        elif vs == REPRODUCED:
            vv = PARTLY
            note = ("pairwise matches centralized, as Eq. 6 predicts, but neighbour-average "
                    "agree-all does not differ significantly from either, so the modified "
                    "reward shows no effect here")
        else:
            vv = NOT
            note = "pairwise agree-all does not match centralized"
    C.append({"id": "beyond-pairwise", "where": "beyond the paper (Sect. 4.4, Sect. 5)",
              "claim": "The Fig. 4b gap comes from neighbour averaging modifying the reward; "
                       "exact pairwise averaging (Eq. 5) would not modify it, so agree-all with "
                       "pairwise agreement should match centralized GAPS.",
              "verdict": SUPPORTED[vv],
              "evidence": f"final pairwise {_ms(fp)} vs centralized {_ms(fc)} (p = {_p(ws_)}) "
                          f"and vs neighbour-average agree-all {_ms(fa)} (p = {_p(wna)}); {note}",
              "reason": "With pairwise agreement to convergence and alpha_scale = 1, agree-all "
                        "makes the centralized mean-form update exactly (MODEL.md, Eq. 6), up to "
                        "the modules' separate initial thetas and the agreement tolerance."})
    return C


# ---------------------------------------------------------------- figures and report

def _plot(path: Path, title: str, arms: list[ArmData]) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    for i, a in enumerate(arms):
        s = a.smoothed
        mean = s.mean(axis=0)
        se = s.std(axis=0, ddof=1) / math.sqrt(len(s)) if len(s) > 1 else np.zeros_like(mean)
        n = len(mean)
        step = max(1, n // 1500)  # downsampled, as the paper's curves
        x = np.arange(n)[::step]
        ls = "--" if "pairwise" in a.arm.label else "-"
        ax.plot(x, mean[::step], ls, color=f"C{i}", lw=1.4, label=f"{a.arm.legend} "
                                                                  f"(n={len(s)})")
        ax.fill_between(x, (mean - se)[::step], (mean + se)[::step], color=f"C{i}", alpha=0.25,
                        lw=0)
    ax.set_xlabel("episode")
    ax.set_ylabel(f"CoM displacement, {SMOOTH_WINDOW}-episode mean (cells)")
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _md_table(header: list[str], rows: list[list]) -> str:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


def _write_csv(path: Path, header: list[str], rows: list[list]) -> None:
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        w.writerows(rows)


def _num(x, digits=3):
    return None if x is None or not math.isfinite(float(x)) else round(float(x), digits)


def _example_fig3a(D: dict[str, ArmData], out: Path) -> tuple[str, dict] | None:
    """The Fig. 2a test end configuration with the largest R - R^, drawn as text."""
    from .evaluate import load_policies, run_test_episode
    from .render import text_frame
    best = None
    for k in ("fig2/common-reward", "fig2/agree-reward", "fig2/agree-reward-step", "fig2/dgaps"):
        for e in D[k].evals:
            for t in e["per_test"]:
                gap = t["reward_T"] - t["agreed_T"]
                if t["reward_T"] > 0 and (best is None or gap > best[0]):
                    best = (gap, e["run"], t)
    if best is None:
        return None
    gap, run, t = best
    cfg, theta = load_policies(run)
    ep = run_test_episode(theta, cfg, t["k"])
    pos = ep.positions[cfg.steps]
    R = pos[:, 0] - ep.positions[0, :, 0]
    text = text_frame(pos, show_ids=True)
    return text, {"run": str(Path(run).relative_to(out)) if Path(run).is_relative_to(out)
                  else run, "test": t["k"], "R": t["reward_T"], "agreed": t["agreed_T"],
                  "rewards": R.tolist()}


def build_report(out: Path, profile: Profile, seeds: int, jobs: int,
                 timing: dict | None = None, progress: bool = True) -> dict:
    """Analyse every finished run and write report.md, figures, JSON and CSV into ``out``."""
    tasks = plan(out, profile, seeds)
    if progress:
        print(f"reproduce: analysing {len(tasks)} runs (curves, {TESTS_PER_POLICY} test "
              f"episodes each)", file=sys.stderr)
    with _pool(jobs) as pool:
        results = list(pool.map(_analyse_run, [str(t.final) for t in tasks],
                                [TESTS_PER_POLICY] * len(tasks)))
    by_arm: dict[str, list[tuple[Task, dict]]] = {}
    for t, r in zip(tasks, results):
        by_arm.setdefault(t.arm.key, []).append((t, r))
    D = {}
    for key, items in by_arm.items():
        D[key] = ArmData(ARMS[key], [t.seed for t, _ in items],
                         np.stack([r["com"] for _, r in items]),
                         np.stack([r["used"] for _, r in items]),
                         np.stack([r["rounds"] for _, r in items]),
                         [r["eval"] for _, r in items],
                         sum(r["summary"].get("wall_time_s", 0.0) for _, r in items))
    rnd = {m: random_policy_baseline(m) for m in (15, 20)}
    claims = _claims(D, rnd)
    for name, (title, keys) in FIGURES.items():
        _plot(out / f"{name}.png", title, [D[k] for k in keys])

    # --- numbers
    final_rows = []
    for key, a in D.items():
        c = a.arm.config(profile, 0)
        fm, fs = mean_se(a.finals)
        lm, ls = mean_se(a.learning_times)
        sm, ss = mean_se(a.stuck)
        final_rows.append([key, c.condition, c.agreement, c.modules, c.steps, a.episodes,
                           len(a.seeds), _num(fm), _num(fs), _num(lm, 1), _num(ls, 1),
                           _num(sm, 2), _num(ss, 2),
                           _num(float(np.mean(a.finals_used))),
                           _num(float(np.mean(a.rounds[:, -final_window(a.episodes):])), 1)])
    final_header = ["arm", "condition", "agreement", "modules", "T", "episodes", "runs",
                    "final_mean", "final_se", "learning_time_mean", "learning_time_se",
                    "stuck_of_10_mean", "stuck_of_10_se", "final_reward_used_mean",
                    "final_agreement_rounds_mean"]
    _write_csv(out / "final_performance.csv", final_header, final_rows)

    comparisons = []

    def cmp(exp, a, b, metric, va, vb):
        w = welch(va, vb)
        comparisons.append({"experiment": exp, "a": a, "b": b, "metric": metric,
                            **{k: _num(v, 4) if isinstance(v, float) else v
                               for k, v in w.__dict__.items()}})

    fin = {k: v.finals for k, v in D.items()}
    lt = {k: v.learning_times for k, v in D.items()}
    for exp, pairs in (
        ("fig2a", [("agree-reward", "common-reward"), ("agree-reward-step", "dgaps"),
                   ("agree-reward", "agree-reward-step"), ("agree-reward", "dgaps"),
                   ("common-reward", "dgaps")]),
        ("fig2b", [("agree-all-x10", "common-reward"), ("agree-all-x10", "agree-all-x1"),
                   ("agree-all-x10", "dgaps"), ("agree-all-x1", "common-reward")]),
    ):
        for a, b in pairs:
            cmp(exp, a, b, "final", fin[f"fig2/{a}"], fin[f"fig2/{b}"])
            cmp(exp, a, b, "learning_time", lt[f"fig2/{a}"], lt[f"fig2/{b}"])
    level = LEARNED_FRACTION * float(np.mean(fin["fig2/common-reward"]))
    for a, b in (("agree-all-x10", "common-reward"), ("agree-all-x10", "agree-all-x1"),
                 ("agree-all-x10", "dgaps")):
        cmp("fig2b", a, b, "time_to_good", D[f"fig2/{a}"].times_to(level),
            D[f"fig2/{b}"].times_to(level))
    for a, b in (("common-reward", "agree-reward"), ("common-reward", "agree-reward-step"),
                 ("agree-reward", "agree-reward-step")):
        cmp("fig3b", a, b, "stuck", D[f"fig2/{a}"].stuck, D[f"fig2/{b}"].stuck)
    for g in ("fig4a", "fig4b"):
        for a, b in (("agree-all", "centralized"), ("dgaps", "centralized"),
                     ("dgaps", "agree-all")):
            cmp(g, a, b, "final", fin[f"{g}/{a}"], fin[f"{g}/{b}"])
            cmp(g, a, b, "learning_time", lt[f"{g}/{a}"], lt[f"{g}/{b}"])
        cmp("table1", f"{g}/agree-all", f"{g}/centralized", "stuck", D[f"{g}/agree-all"].stuck,
            D[f"{g}/centralized"].stuck)
    for b in ("centralized", "agree-all"):
        cmp("beyond", "agree-all-pairwise", b, "final", fin["fig4b/agree-all-pairwise"],
            fin[f"fig4b/{b}"])
        cmp("beyond", "agree-all-pairwise", b, "learning_time", lt["fig4b/agree-all-pairwise"],
            lt[f"fig4b/{b}"])
        cmp("beyond", "agree-all-pairwise", b, "stuck", D["fig4b/agree-all-pairwise"].stuck,
            D[f"fig4b/{b}"].stuck)
    cmp("fig5", "fig4b/agree-all", "fig4b/centralized", "gait_neighbours",
        D["fig4b/agree-all"].compactness(), D["fig4b/centralized"].compactness())
    cmp("fig5", "fig4b/agree-all-pairwise", "fig4b/centralized", "gait_neighbours",
        D["fig4b/agree-all-pairwise"].compactness(), D["fig4b/centralized"].compactness())
    comp_header = ["experiment", "a", "b", "metric", "mean_a", "mean_b", "n_a", "n_b", "t",
                   "df", "p"]
    _write_csv(out / "comparisons.csv", comp_header,
               [[c[k] for k in comp_header] for c in comparisons])

    table1 = []
    for k, ((p15, s15), (p20, s20)) in PAPER_TABLE1.items():
        o15, o20 = mean_se(D[f"fig4a/{k}"].stuck), mean_se(D[f"fig4b/{k}"].stuck)
        table1.append({"condition": k, "ours_15": _num(o15[0], 2), "ours_15_se": _num(o15[1], 2),
                       "paper_15": p15, "paper_15_se": s15, "ours_20": _num(o20[0], 2),
                       "ours_20_se": _num(o20[1], 2), "paper_20": p20, "paper_20_se": s20})
    pw = mean_se(D["fig4b/agree-all-pairwise"].stuck)
    _write_csv(out / "table1.csv", list(table1[0]), [list(r.values()) for r in table1])

    fig3b = []
    for k in ("common-reward", "agree-reward", "agree-reward-step", "dgaps", "agree-all-x1",
              "agree-all-x10"):
        a = D[f"fig2/{k}"]
        m_, s_ = mean_se(a.stuck)
        fig3b.append({"condition": k, "in_paper": k in ("common-reward", "agree-reward",
                                                        "agree-reward-step"),
                      "stuck_mean": _num(m_, 2), "stuck_se": _num(s_, 2),
                      "per_policy": [int(v) for v in a.stuck]})
    _write_csv(out / "fig3b.csv", ["condition", "in_paper", "stuck_mean", "stuck_se",
                                   "per_policy"],
               [[r["condition"], r["in_paper"], r["stuck_mean"], r["stuck_se"],
                 " ".join(map(str, r["per_policy"]))] for r in fig3b])

    fig3a = []
    for key in ("fig2/dgaps", "fig2/common-reward", "fig2/agree-reward",
                "fig2/agree-reward-step", "fig2/agree-all-x10", "fig4a/centralized",
                "fig4a/agree-all", "fig4b/centralized", "fig4b/agree-all",
                "fig4b/agree-all-pairwise"):
        ts = D[key].tests()
        pos = [t for t in ts if t["reward_T"] > 1e-9]
        st = [t for t in pos if t["stuck"]]
        fig3a.append({
            "arm": key, "configurations": len(ts),
            "true_R_mean": _num(np.mean([t["reward_T"] for t in ts]), 3),
            "agreed_R_mean": _num(np.mean([t["agreed_T"] for t in ts]), 3),
            "positive_R": len(pos),
            "share_agreed_below_true": _num(np.mean([t["agreed_T"] < t["reward_T"] - 1e-9
                                                     for t in pos]), 3) if pos else None,
            "ratio_mean": _num(np.mean([t["agreed_T"] / t["reward_T"] for t in pos]), 3)
            if pos else None,
            "ratio_mean_stuck": _num(np.mean([t["agreed_T"] / t["reward_T"] for t in st]), 3)
            if st else None,
            "learning_R_true": _num(float(np.mean(D[key].finals)), 3),
            "learning_R_used": _num(float(np.mean(D[key].finals_used)), 3)})
    _write_csv(out / "fig3a.csv", list(fig3a[0]), [list(r.values()) for r in fig3a])
    example = _example_fig3a(D, out)

    verdict_header = ["id", "where", "verdict", "claim", "evidence"]
    _write_csv(out / "verdicts.csv", verdict_header, [[c[k] for k in verdict_header]
                                                      for c in claims])
    headline = {
        "profile": profile.name, "seeds": seeds,
        "episodes": {"fig2": profile.fig2_episodes, "fig4": profile.fig4_episodes},
        "timing": timing or {},
        "compute_seconds": round(sum(a.wall for a in D.values()), 1),
        "random_policy": {str(m): {"mean": _num(v[0]), "se": _num(v[1])} for m, v in rnd.items()},
        "final_performance": [dict(zip(final_header, r)) for r in final_rows],
        "table1": table1, "table1_pairwise": {"mean": _num(pw[0], 2), "se": _num(pw[1], 2)},
        "fig3b": fig3b, "fig3a": fig3a,
        "fig3a_example": example[1] if example else None,
        "comparisons": comparisons,
        "verdicts": [{k: c[k] for k in ("id", "where", "claim", "verdict", "evidence")}
                     for c in claims],
        "provenance": provenance(),
    }
    write_json(out / "headline.json", headline)
    (out / "report.md").write_text(_report_md(profile, seeds, D, claims, final_rows, comparisons,
                                              table1, pw, fig3b, fig3a, example, rnd, timing,
                                              headline))
    return headline


def _report_md(profile, seeds, D, claims, final_rows, comparisons, table1, pw, fig3b, fig3a,
               example, rnd, timing, headline) -> str:
    L = []
    add = L.append
    add("# Reproduction: Efficient Distributed Reinforcement Learning Through Agreement\n")
    add(f"Varshavskaya, Kaelbling & Rus (2008), reproduced with `swarm reproduce --profile "
        f"{profile.name}`: {seeds} runs (seeds 0..{seeds - 1}) per condition, "
        f"{profile.fig2_episodes:,} episodes for Fig. 2 and 3b, {profile.fig4_episodes:,} for "
        f"Fig. 4 and Table 1, on the in-process engine (the same learner as the swarm).")
    prov = headline["provenance"]
    add(f"Code: agreeswarm {prov['version']}, commit `{prov['git_commit']}`; "
        f"{time.strftime('%Y-%m-%d %H:%M')}. Learning compute: "
        f"{headline['compute_seconds'] / 60:.1f} core-minutes"
        + (f"; wall time of this reproduction: {_fmt_time(timing['total_seconds'])} on "
           f"{timing['jobs']} processes" if timing and timing.get("total_seconds") else "")
        + ".\n")
    if profile.name != "paper":
        add(f"> This is the `{profile.name}` profile: fewer episodes than the paper "
            f"(100,000 for Fig. 2, 10,000 for Fig. 4). Verdicts about late learning and "
            f"about stuck policies may change with the `paper` profile.\n")

    add("## Verdicts\n")
    add(_md_table(["claim (where)", "verdict", "evidence"],
                  [[f"{c['claim']} ({c['where']})", f"**{c['verdict']}**", c["evidence"]]
                   for c in claims]))
    add("\nThe reasons are in [Verdicts in detail](#verdicts-in-detail); the thresholds in "
        "[How verdicts are decided](#how-verdicts-are-decided).\n")

    add("## Setup and MODEL.md's choices\n")
    add("Every point the paper leaves open follows MODEL.md, the project's model "
        "specification. The "
        "ones that matter here:\n")
    for line in [
        "The robot starts as a W x H rectangle at the wall (5x3 for 15 modules, 5x4 for 20); "
        "the wall is not a module and gives no support.",
        "Corner cells are observed only when a face neighbour next to them is occupied.",
        "A timestep applies the modules' actions one at a time, in a fresh uniform random "
        "order; each move is checked against the configuration at its turn.",
        "theta starts uniform on [0, 0.01) from each module's own stream; the GAPS update "
        "has no factor beta.",
        "Fig. 2: alpha 0.01 -> 0.001 and beta 1 -> 3, both over 7,000 episodes (Sect. 4.2).",
        "Fig. 4: alpha 0.1 (15 modules) or 0.2 (20 modules) falling to a tenth over 1,500 "
        "episodes, taken as already scaled by N: every condition uses them with "
        "alpha_scale = 1. Beta 1 -> 3 over 1,500 episodes.",
        "centralized: one shared theta, updated with the mean reward and the mean counts "
        "(the mean form; equal to the paper's sum form with alpha / N).",
        "Agreement: neighbour-average (Alg. 2) by default, to convergence "
        "(max change <= 1e-6, at most 2,000 rounds); agree-reward-step keeps a running "
        "estimate with two exchange rounds after every step. pairwise (Eq. 5) only in the "
        "beyond-the-paper row.",
        "Test episodes (Fig. 3b, Table 1): " + _criterion(),
    ]:
        add(f"- {line}")
    add("")
    rows = []
    for key, a in D.items():
        c = a.arm.config(profile, 0)
        rows.append([key, c.condition, c.agreement, f"{c.modules} ({c.shape[0]}x{c.shape[1]})",
                     c.steps, f"{a.episodes:,}", f"{c.alpha_start:g} -> {c.alpha_end:g} / "
                     f"{c.alpha_episodes}", f"{c.beta_start:g} -> {c.beta_end:g} / "
                     f"{c.beta_episodes}",
                     f"{c.alpha_scale:g}" if c.condition == "agree-all" else "-", len(a.seeds)])
    add(_md_table(["arm", "condition", "agreement", "modules", "T", "episodes",
                   "alpha / episodes", "beta / episodes", "alpha scale", "runs"], rows))
    add(f"\nA uniform random policy moves the CoM {rnd[15][0]:.2f} ± {rnd[15][1]:.2f} cells in "
        f"an episode with 15 modules (T=50) and {rnd[20][0]:.2f} ± {rnd[20][1]:.2f} with 20 "
        f"(T=100) (200 episodes each).\n")

    fr = {r[0]: r for r in final_rows}

    def perf_table(keys):
        return _md_table(
            ["condition", "final CoM (± s.e.)", "learning time (episodes)",
             "stuck of 10 (± s.e.)", "agreement rounds (final)"],
            [[ARMS[k].legend, f"{fr[k][7]:.2f} ± {fr[k][8]:.2f}",
              "n/a" if fr[k][9] is None else f"{fr[k][9]:.0f} ± {fr[k][10]:.0f}",
              f"{fr[k][11]:.1f} ± {fr[k][12]:.1f}", f"{fr[k][14]:.1f}"] for k in keys])

    def cmp_table(exp):
        rows = [[c["a"], c["b"], c["metric"],
                 "n/a" if c["mean_a"] is None else f"{c['mean_a']:.4g}",
                 "n/a" if c["mean_b"] is None else f"{c['mean_b']:.4g}",
                 "n/a" if c["t"] is None else f"{c['t']:.2f}",
                 "n/a" if c["df"] is None else f"{c['df']:.1f}",
                 "n/a" if c["p"] is None else f"{c['p']:.3g}",
                 "yes" if (c["p"] is not None and c["p"] < ALPHA) else "no"]
                for c in comparisons if c["experiment"] == exp]
        return _md_table(["A", "B", "metric", "mean A", "mean B", "t", "df", "p",
                          f"p < {ALPHA}"], rows)

    for name, (title, keys) in FIGURES.items():
        add(f"## {title}\n")
        add(f"![{name}]({name}.png)\n")
        add(f"Mean over runs of the {SMOOTH_WINDOW}-episode smoothed CoM displacement, with a "
            f"standard-error band. Final performance is the mean of the last "
            f"{final_window(D[keys[0]].episodes):,} episodes.\n")
        add(perf_table(keys))
        add("\nWelch t-tests:\n")
        add(cmp_table(name if name != "fig4b" else "fig4b"))
        if name == "fig2b":
            add("\n`time_to_good`: episodes until the smoothed curve reaches 80% of "
                "common-reward's mean final value (the run length if never).")
        add("")

    add("## Fig. 3a: the modified reward of neighbour-average agreement\n")
    add("For each learned policy, the configuration after T steps of each of its test "
        "episodes: the true mean of the local rewards R^i = x_T^i - x_0^i beside the value "
        "R^ that neighbour-average agreement converges to on that configuration (the "
        "(n_i + 1)-weighted mean). The last two columns are from learning: the mean CoM "
        "displacement of the final episodes and the mean reward the modules actually used "
        "(for agree-reward this is R^).\n")
    add(_md_table(["arm", "configurations", "true R (mean)", "agreed R^ (mean)",
                   "with R > 0", "share R^ < R", "R^/R (R > 0)", "R^/R (stuck)",
                   "learning: true R", "learning: R used"],
                  [[r["arm"], r["configurations"], r["true_R_mean"], r["agreed_R_mean"],
                    r["positive_R"], r["share_agreed_below_true"], r["ratio_mean"],
                    r["ratio_mean_stuck"], r["learning_R_true"], r["learning_R_used"]]
                   for r in fig3a]))
    if example:
        text, ex = example
        add(f"\nThe Fig. 2a test configuration with R > 0 and the largest gap R - R^ (run "
            f"`{ex['run']}`, test "
            f"{ex['test']}): true mean R = {ex['R']:.2f}, agreed R^ = {ex['agreed']:.2f} "
            f"(the paper's example: 2.4 and 0.63). Ids as in the start rectangle; `#` is the "
            f"wall.\n")
        add("```\n" + text + "\n```")
        add("Local rewards by id: " + ", ".join(f"{i}: {v:g}" for i, v in
                                                enumerate(ex["rewards"])) + "\n")

    add("## Fig. 3b: stuck test runs of the Fig. 2a policies\n")
    add("Mean number of stuck (non-gait) test runs out of 10, ± standard error over the "
        "learned policies. The paper's numbers are not in our copy; its finding is that all "
        "three conditions give similar numbers. Rows marked * are not in the paper.\n")
    add(_md_table(["condition", "stuck of 10", "per policy"],
                  [[r["condition"] + ("" if r["in_paper"] else " *"),
                    f"{r['stuck_mean']:.1f} ± {r['stuck_se']:.1f}",
                    " ".join(map(str, r["per_policy"]))] for r in fig3b]))
    add("\n" + cmp_table("fig3b") + "\n")

    add("## Table 1: non-gait local optima of the Fig. 4 policies\n")
    add("Mean number of non-gait test runs out of 10, ± standard error over the learned "
        "policies; ours beside the paper's.\n")
    add(_md_table(["", "15 mods, T=50: ours", "paper", "20 mods, T=100: ours", "paper"],
                  [[TABLE1_NAMES[r["condition"]], f"{r['ours_15']:.1f} ± {r['ours_15_se']:.1f}",
                    f"{r['paper_15']:g} ± {r['paper_15_se']:g}",
                    f"{r['ours_20']:.1f} ± {r['ours_20_se']:.1f}",
                    f"{r['paper_20']:g} ± {r['paper_20_se']:g}"] for r in table1]
                  + [["agreement with pairwise averaging (beyond the paper)", "-", "-",
                      f"{pw[0]:.1f} ± {pw[1]:.1f}", "-"]]))
    add("\n" + cmp_table("table1") + "\n")

    add("## Beyond the paper: agree-all with pairwise agreement, 20 modules\n")
    add("The paper explains the Fig. 4b gap by neighbour averaging modifying the reward, and "
        "says exact pairwise averaging (Eq. 5) would not. The dashed curve in Fig. 4b is "
        "agree-all with MODEL.md's pairwise scheme, otherwise as Fig. 4b.\n")
    add(perf_table(["fig4b/centralized", "fig4b/agree-all", "fig4b/agree-all-pairwise"]))
    add("\n" + cmp_table("beyond") + "\n")
    add("Gait compactness (mean face neighbours per module in gait tests):\n")
    add(cmp_table("fig5") + "\n")
    b = next(c for c in claims if c["id"] == "beyond-pairwise")
    add(f"Finding: **{b['verdict']}**. {b['evidence']}.\n")

    add("## Verdicts in detail\n")
    for c in claims:
        add(f"### {c['where']}: {c['verdict']}\n")
        add(f"*Claim.* {c['claim']}\n")
        add(f"*Evidence.* {c['evidence']}.\n")
        if c["reason"] and c["id"] == "beyond-pairwise":
            add(f"*Note.* {c['reason']}\n")
        elif c["reason"] and c["verdict"] != REPRODUCED:
            add(f"*Why we may differ.* {c['reason']}\n")

    add("## How verdicts are decided\n")
    for t in THRESHOLDS:
        add(f"- {t}")
    add("\n## Files\n")
    add("- `fig2a.png`, `fig2b.png`, `fig4a.png`, `fig4b.png`: the learning curves.")
    add("- `headline.json`: every number of this report; `final_performance.csv`, "
        "`comparisons.csv`, `table1.csv`, `fig3a.csv`, `fig3b.csv`, `verdicts.csv`.")
    add("- `runs/<group>/<arm>/seed<k>/`: each run as `swarm sim` writes it (config.json, "
        "summary.json, curve.csv, curve.png, policies.npz) and its `eval.json`; "
        "`swarm eval` and `swarm render` work on these folders.")
    return "\n".join(L) + "\n"


def _criterion() -> str:
    from .evaluate import CRITERION
    return CRITERION


# ---------------------------------------------------------------- the command

LOCK = ".reproduce.lock"
MARKER = "reproduce.json"


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _take_lock(out: Path) -> Path:
    from .cli import UsageError
    lock = out / LOCK
    if lock.exists():
        try:
            pid = int(lock.read_text().strip() or 0)
        except ValueError:
            pid = 0
        if pid and pid != os.getpid() and _pid_alive(pid):
            raise UsageError(f"another swarm reproduce (pid {pid}) is writing to {out}")
    lock.write_text(str(os.getpid()))
    return lock


def _check_marker(out: Path, profile: Profile, seeds: int) -> None:
    from .cli import UsageError
    m = out / MARKER
    want = {"profile": profile.name, "seeds": seeds, "fig2_episodes": profile.fig2_episodes,
            "fig4_episodes": profile.fig4_episodes}
    if m.exists():
        have = json.loads(m.read_text())
        have = {k: have.get(k) for k in want}
        if have != want:
            raise UsageError(f"--out {out} holds a reproduction with profile "
                             f"{have['profile']} and {have['seeds']} seeds; give another --out")
    else:
        write_json(m, {**want, "started": time.strftime("%Y-%m-%d %H:%M:%S")})


def _clean_partial(out: Path) -> int:
    n = 0
    runs = out / "runs"
    if runs.is_dir():
        for tmp in runs.glob("*/*/.seed*.tmp"):
            shutil.rmtree(tmp, ignore_errors=True)
            n += 1
    return n


def reproduce(profile: str | Profile, out: str | Path, jobs: int | None = None,
              seeds: int | None = None, progress: bool = True, report: bool = True) -> dict:
    """Run (or resume) a reproduction and write its report; the Python API of the command."""
    prof = PROFILES[profile] if isinstance(profile, str) else profile
    n_seeds = prof.seeds if seeds is None else seeds
    jobs = jobs or os.cpu_count() or 1
    out = Path(out)
    t0 = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    _check_marker(out, prof, n_seeds)
    lock = _take_lock(out)
    try:
        cleaned = _clean_partial(out)
        tasks = plan(out, prof, n_seeds)
        done = [t for t in tasks if t.done()]
        todo = [t for t in tasks if not t.done()]
        if progress:
            print(f"reproduce: profile {prof.name}, {len(tasks)} runs ({len(ARMS)} arms x "
                  f"{n_seeds} seeds): {len(done)} done already, {len(todo)} to run on {jobs} "
                  f"processes" + (f" ({cleaned} unfinished removed)" if cleaned else ""),
                  file=sys.stderr)
        failures = run_tasks(todo, jobs, progress, len(done))
        t_runs = time.perf_counter() - t0
        result = {"runs": len(tasks), "skipped": len(done), "ran": len(todo) - len(failures),
                  "failed": [(str(t.final), msg) for t, msg in failures],
                  "run_seconds": round(t_runs, 1), "jobs": jobs, "out": str(out)}
        if failures:
            return result
        if report:
            timing = {"total_seconds": None, "run_seconds": round(t_runs, 1), "jobs": jobs,
                      "ran": len(todo), "skipped": len(done)}
            build_report(out, prof, n_seeds, jobs, timing, progress)
            total = time.perf_counter() - t0
            timing["total_seconds"] = round(total, 1)
            # the report records this invocation's total time; rewrite the timing line
            _patch_timing(out, timing)
        result["total_seconds"] = round(time.perf_counter() - t0, 1)
        return result
    finally:
        lock.unlink(missing_ok=True)


def _patch_timing(out: Path, timing: dict) -> None:
    h = json.loads((out / "headline.json").read_text())
    h["timing"] = timing
    write_json(out / "headline.json", h)
    md = (out / "report.md").read_text()
    marker = "Learning compute:"
    i = md.find(marker)
    j = md.find("\n", i)
    if i >= 0:
        line = md[i:j]
        base = line.split("; wall time")[0].rstrip(".")
        new = (f"{base}; wall time of this invocation: {_fmt_time(timing['total_seconds'])} on "
               f"{timing['jobs']} processes ({timing['ran']} runs made, {timing['skipped']} "
               f"already done).")
        md = md[:i] + new + md[j:]
        (out / "report.md").write_text(md)


def cmd_reproduce(args: argparse.Namespace) -> int:
    from .cli import UsageError
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out} exists and is not a folder")
    res = reproduce(args.profile, out, args.jobs, args.seeds, progress=not args.quiet)
    if res["failed"]:
        for run, msg in res["failed"]:
            print(f"swarm reproduce: run {run} failed: {msg}", file=sys.stderr)
        print(f"swarm reproduce: {len(res['failed'])} runs failed; rerun to retry them "
              f"(finished runs are kept)", file=sys.stderr)
        return 1
    print(f"reproduce: {res['ran']} runs made, {res['skipped']} already done; report in "
          f"{out / 'report.md'}")
    print(f"total time {_fmt_time(res['total_seconds'])} ({res['total_seconds']:.1f} s)")
    return 0


def register(sub) -> None:
    lines = [f"  {p.name:6s} {p.fig2_episodes:>7,} episodes for Fig. 2/3b, {p.fig4_episodes:>6,} "
             f"for Fig. 4/Table 1, {p.seeds} seeds" for p in PROFILES.values()]
    import textwrap

    def para(text):
        return textwrap.fill(text, 79)
    p = sub.add_parser(
        "reproduce", help="run the paper's experiments and write a report",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="\n\n".join([
            para("Run every experiment of the paper (Fig. 2a, 2b, 3b, 4a, 4b, Table 1) and a "
                 "beyond-the-paper row (agree-all with pairwise agreement, 20 modules) on the "
                 "in-process engine, then write DIR/report.md with PNG figures, Welch t-tests, "
                 "Table 1 beside the paper's, and a verdict per claim (also as JSON and CSV)."),
            "Profiles:\n" + "\n".join(lines),
            para("Each run is kept in DIR/runs/<group>/<arm>/seed<k>/ once complete; a rerun "
                 "skips finished runs, so an interrupted reproduction resumes."),
            para("Stuck/gait (Fig. 3b, Table 1): " + _criterion())]))
    p.add_argument("--profile", choices=list(PROFILES), default="quick",
                   help="how many episodes and seeds (default quick)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--jobs", type=int_at_least("--jobs", 1), default=None,
                   help=f"processes to use (default: every core, {os.cpu_count()})")
    p.add_argument("--seeds", type=int_at_least("--seeds", 2, " (for standard errors)"),
                   default=None,
                   help="runs per condition (default: the profile's, 10; tiny: 2)")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(func=cmd_reproduce)
