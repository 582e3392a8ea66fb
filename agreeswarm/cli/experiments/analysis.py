"""Analysis: each finished run's curve and test episodes, gathered per arm, and the
numbers every table of the report shows. No text is written here.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ...rules.config import RunConfig
from ...files.outputs import final_window, read_curve, smooth, write_json
from .stats import benjamini_hochberg, mean_se, welch
from .arms import PAPER_TABLE1, Arm, Profile

SMOOTH_WINDOW = 100  # the paper's 100-point window
LEARNED_FRACTION = 0.8  # learning time: first episode reaching 80% of a shared final value
TESTS_PER_POLICY = 10  # the paper's 10 test runs per learned policy


def shared_level(arms) -> float:
    """The learning-time threshold of arms that are compared: 80% of the lowest mean final
    value among them, one level for all (NaN when that value is not positive: nothing
    was learned)."""
    low = min(float(np.mean(a.finals)) for a in arms)
    return LEARNED_FRACTION * low if low > 0 else math.nan


def time_to(smoothed: np.ndarray, level: float) -> float:
    """First episode whose smoothed value reaches ``level``; the run length when never;
    NaN for a NaN level."""
    if not math.isfinite(level):
        return math.nan
    hit = np.nonzero(smoothed >= level)[0]
    return float(hit[0]) if len(hit) else float(len(smoothed))


def analyse_run(run_dir: str, tests: int) -> dict:
    """Worker: a finished run's curve and its test episodes (also written to eval.json)."""
    from ...engine.evaluate import evaluate_run
    d = Path(run_dir)
    curve = read_curve(d / "curve.csv")
    summary = json.loads((d / "summary.json").read_text())
    ev = evaluate_run(d, tests=tests)
    write_json(d / "eval.json", ev)
    return {"com": curve["com_displacement"], "used": curve["reward_used"],
            "rounds": curve["agreement_rounds"], "summary": summary, "eval": ev}


@dataclass
class ArmData:
    """An arm's runs, as the claims and tables read them (one row per run)."""
    arm: Arm
    seeds: list[int]
    smoothed: np.ndarray  # (runs, episodes): the 100-episode smoothed CoM displacement
    finals: np.ndarray  # (runs,): mean CoM displacement of the final episodes
    finals_used: np.ndarray  # (runs,): mean reward used in the final episodes
    rounds_final: np.ndarray  # (runs,): mean agreement rounds of the final episodes
    evals: list[dict]  # swarm eval's result for each run's policies
    wall: float = 0.0  # summed run wall time (s)
    com: np.ndarray | None = None  # (runs, episodes): the CoM displacement, unsmoothed

    @classmethod
    def from_runs(cls, arm: Arm, seeds: list[int], runs: list[dict]) -> "ArmData":
        com = np.stack([r["com"] for r in runs])
        w = final_window(com.shape[1])
        return cls(arm, seeds, np.stack([smooth(c, SMOOTH_WINDOW) for c in com]),
                   com[:, -w:].mean(axis=1),
                   np.stack([r["used"] for r in runs])[:, -w:].mean(axis=1),
                   np.stack([r["rounds"] for r in runs])[:, -w:].mean(axis=1),
                   [r["eval"] for r in runs],
                   sum(r["summary"].get("wall_time_s", 0.0) for r in runs), com)

    def prefix(self, n: int) -> "ArmData | None":
        """These runs as if they had stopped after ``n`` episodes: a run's first n episodes
        are a run of n (the schedules count from the first episode, not back from the
        last). Curves and finals only: the test episodes stay the full runs'. None when
        a run is shorter or its curve is not kept."""
        if self.com is None or self.episodes < n:
            return None
        w = final_window(n)
        return replace(self, smoothed=self.smoothed[:, :n], com=self.com[:, :n],
                       finals=self.com[:, n - w:n].mean(axis=1))

    @property
    def episodes(self) -> int:
        return self.smoothed.shape[1]

    def times_to(self, level: float) -> np.ndarray:
        return np.array([time_to(s, level) for s in self.smoothed])

    @property
    def stuck(self) -> np.ndarray:
        return np.array([e["stuck"] for e in self.evals], dtype=float)

    def tests(self) -> list[dict]:
        return [t for e in self.evals for t in e["per_test"]]

    def _per_policy_gaits(self, field: str) -> np.ndarray:
        out = []
        for e in self.evals:
            g = [t[field] for t in e["per_test"] if not t["stuck"]]
            out.append(float(np.mean(g)) if g else math.nan)
        return np.array(out)

    def compactness(self) -> np.ndarray:
        """Per policy: mean face neighbours per module over the last window of its gait
        tests (NaN for a policy without a gait)."""
        return self._per_policy_gaits("neighbours_last_window")

    def widths(self) -> np.ndarray:
        return self._per_policy_gaits("width_final")


# --- Fig. 3a: how low neighbour-average's limit can be ------------------------------------

PAPER_FIG3A = {"modules": 15, "R": 2.4, "agreed": 0.63}  # the paper's example (Sect. 4.3)


def max_face_contacts(n: int) -> int:
    """The most face contacts (lattice edges) among n cells: 2n - ceil(2 sqrt n) (Harary
    and Harborth 1976); 22 for 15, the 5x3 rectangle's."""
    return 2 * n - (math.isqrt(4 * n - 1) + 1)  # isqrt(4n - 1) + 1 = ceil(2 sqrt n)


def agreement_floor(reward_mean: float, neighbours_mean: float) -> float:
    """The least value neighbour-average's limit sum (n_i + 1) R_i / sum (n_i + 1) takes on a
    face-connected robot whose local rewards are all >= 0: every n_i >= 1 and
    sum (n_i + 1) = N + 2E, so it is >= 2 sum R_i / (N + 2E) = 2 R / (1 + n), with R the
    mean reward and n = 2E / N the mean number of face neighbours."""
    return 2.0 * reward_mean / (1.0 + neighbours_mean)


def paper_floor() -> float:
    """The floor for the paper's example at the most contacts 15 modules can have:
    2 * 2.4 / (1 + 44 / 15) = 72 / 59."""
    n = PAPER_FIG3A["modules"]
    return agreement_floor(PAPER_FIG3A["R"], 2 * max_face_contacts(n) / n)


def floor_tests(tests: list[dict]) -> list[dict]:
    """The test end configurations the floor applies to: R > 0, no local reward below 0,
    and the neighbour count recorded."""
    return [t for t in tests if t["reward_T"] > 1e-9 and t.get("min_reward_T", -1.0) >= 0
            and t.get("neighbours_T") is not None]


FLOOR_SLACK = 1e-3  # agreement stops at a tolerance, a little short of its limit


def floor_summary(tests: list[dict]) -> dict:
    """Over the configurations the floor applies to: how many, their mean floor and mean
    R, the least R^/R, and whether every R^ is at least its floor (to FLOOR_SLACK)."""
    fl = floor_tests(tests)
    if not fl:
        return {"floor_configurations": 0, "floor_mean": None, "floor_R_mean": None,
                "ratio_min": None, "floor_holds": None}
    floors = [agreement_floor(t["reward_T"], t["neighbours_T"]) for t in fl]
    return {"floor_configurations": len(fl), "floor_mean": num(np.mean(floors), 3),
            "floor_R_mean": num(np.mean([t["reward_T"] for t in fl]), 3),
            "ratio_min": num(min(t["agreed_T"] / t["reward_T"] for t in fl), 3),
            "floor_holds": all(t["agreed_T"] >= f - FLOOR_SLACK for t, f in zip(fl, floors))}


RANDOM_TESTS = 200  # test episodes of the uniform random policy, for its baseline


def random_policy_baseline(modules: int, tests: int = RANDOM_TESTS,
                           physics: dict | None = None) -> tuple[float, float]:
    """(mean, s.e.) CoM displacement after T steps of the uniform random policy, under
    the world's choices ``physics`` (RunConfig fields; MODEL.md's defaults if None)."""
    from ...engine.evaluate import run_test_episode
    cfg = RunConfig(modules=modules, condition="dgaps", episodes=1, seed=0,
                    **(physics or {})).resolved()
    theta = np.zeros((modules, 256, 9))
    vals = [run_test_episode(theta, cfg, k, cfg.steps, beta=1.0).com[-1] for k in range(tests)]
    return mean_se(vals)


def num(x, digits=3):
    """A number for a table or JSON: rounded, or None when not finite."""
    return None if x is None or not math.isfinite(float(x)) else round(float(x), digits)


def sig(x, figures=3):
    """A p-value for a table or JSON: to ``figures`` significant figures, None if not finite."""
    return None if x is None or not math.isfinite(float(x)) else float(f"{x:.{figures}g}")


FINAL_HEADER = ["arm", "condition", "agreement", "modules", "T", "episodes", "runs",
                "final_mean", "final_se", "learning_time_mean", "learning_time_se",
                "stuck_of_10_mean", "stuck_of_10_se", "final_reward_used_mean",
                "final_agreement_rounds_mean"]
COMPARISON_HEADER = ["experiment", "a", "b", "metric", "mean_a", "mean_b", "n_a", "n_b",
                     "difference", "ci95_low", "ci95_high", "t", "df", "p", "q_bh"]


@dataclass
class Tables:
    """Every number of the report besides the verdicts."""
    final_rows: list[list]
    comparisons: list[dict]
    table1: list[dict]
    pairwise_stuck: tuple[float, float]
    fig3b: list[dict]
    fig3a: list[dict]


def learning_times(D: dict[str, ArmData], keys) -> dict[str, np.ndarray]:
    """Each arm's runs' learning times, against the one level these arms share."""
    level = shared_level([D[k] for k in keys])
    return {k: D[k].times_to(level) for k in keys}


def group_levels(D: dict[str, ArmData]) -> dict[str, float]:
    """The shared learning-time level of each group of arms (fig2, fig4a, fig4b)."""
    groups: dict[str, list] = {}
    for a in D.values():
        groups.setdefault(a.arm.group, []).append(a)
    return {g: shared_level(arms) for g, arms in groups.items()}


def final_rows(D: dict[str, ArmData], profile: Profile) -> list[list]:
    rows = []
    levels = group_levels(D)
    for key, a in D.items():
        c = a.arm.config(profile, 0)
        fm, fs = mean_se(a.finals)
        lm, ls = mean_se(a.times_to(levels[a.arm.group]))
        sm, ss = mean_se(a.stuck)
        rows.append([key, c.condition, c.agreement, c.modules, c.steps, a.episodes,
                     len(a.seeds), num(fm), num(fs), num(lm, 1), num(ls, 1), num(sm, 2),
                     num(ss, 2), num(float(np.mean(a.finals_used))),
                     num(float(np.mean(a.rounds_final)), 1)])
    return rows


# (experiment, metric, arm A, arm B) for every Welch test the report lists
FIG2_PAIRS = {
    "fig2a": [("agree-reward", "common-reward"), ("agree-reward-step", "dgaps"),
              ("agree-reward", "agree-reward-step"), ("agree-reward", "dgaps"),
              ("common-reward", "dgaps")],
    "fig2b": [("agree-all-x10", "common-reward"), ("agree-all-x10", "agree-all-x1"),
              ("agree-all-x10", "dgaps"), ("agree-all-x1", "common-reward")],
}


def comparisons(D: dict[str, ArmData]) -> list[dict]:
    out = []

    def cmp(exp, a, b, metric, va, vb):
        w = welch(va, vb)
        lo, hi = w.ci()
        out.append({"experiment": exp, "a": a, "b": b, "metric": metric,
                    **{k: num(v, 4) if isinstance(v, float) else v
                       for k, v in w.__dict__.items()}, "p": sig(w.p, 4),
                    "difference": num(w.diff, 4), "ci95_low": num(lo, 4),
                    "ci95_high": num(hi, 4)})

    fin = {k: v.finals for k, v in D.items()}

    def cmp_lt(exp, a, b, ka, kb):
        lt = learning_times(D, (ka, kb))
        cmp(exp, a, b, "learning_time", lt[ka], lt[kb])

    for exp, pairs in FIG2_PAIRS.items():
        for a, b in pairs:
            cmp(exp, a, b, "final", fin[f"fig2/{a}"], fin[f"fig2/{b}"])
            cmp_lt(exp, a, b, f"fig2/{a}", f"fig2/{b}")
    level = LEARNED_FRACTION * float(np.mean(fin["fig2/common-reward"]))
    for a, b in FIG2_PAIRS["fig2b"][:3]:
        cmp("fig2b", a, b, "time_to_good", D[f"fig2/{a}"].times_to(level),
            D[f"fig2/{b}"].times_to(level))
    for a, b in (("common-reward", "agree-reward"), ("common-reward", "agree-reward-step"),
                 ("agree-reward", "agree-reward-step")):
        cmp("fig3b", a, b, "stuck", D[f"fig2/{a}"].stuck, D[f"fig2/{b}"].stuck)
    for g in ("fig4a", "fig4b"):
        for a, b in (("agree-all", "centralized"), ("dgaps", "centralized"),
                     ("dgaps", "agree-all")):
            cmp(g, a, b, "final", fin[f"{g}/{a}"], fin[f"{g}/{b}"])
            cmp_lt(g, a, b, f"{g}/{a}", f"{g}/{b}")
        cmp("table1", f"{g}/agree-all", f"{g}/centralized", "stuck", D[f"{g}/agree-all"].stuck,
            D[f"{g}/centralized"].stuck)
    for b in ("centralized", "agree-all"):
        p = "fig4b/agree-all-pairwise"
        cmp("beyond", "agree-all-pairwise", b, "final", fin[p], fin[f"fig4b/{b}"])
        cmp_lt("beyond", "agree-all-pairwise", b, p, f"fig4b/{b}")
        cmp("beyond", "agree-all-pairwise", b, "stuck", D[p].stuck, D[f"fig4b/{b}"].stuck)
    for g in ("fig4a", "fig4b"):
        f, na = f"{g}/agree-all-flood", f"{g}/agree-all"
        cmp("flood", f, na, "final", fin[f], fin[na])
        cmp_lt("flood", f, na, f, na)
        cmp("flood", f, na, "stuck", D[f].stuck, D[na].stuck)
        cmp("flood", f, na, "agreement_rounds", D[f].rounds_final, D[na].rounds_final)
    for a in ("fig4b/agree-all", "fig4b/agree-all-pairwise"):
        cmp("fig5", a, "fig4b/centralized", "gait_neighbours", D[a].compactness(),
            D["fig4b/centralized"].compactness())
    return with_q(out)


def with_q(comparisons: list[dict]) -> list[dict]:
    """Each comparison's Benjamini-Hochberg q-value over the tests of its table (its
    ``experiment``)."""
    for exp in dict.fromkeys(c["experiment"] for c in comparisons):
        mine = [c for c in comparisons if c["experiment"] == exp]
        for c, q in zip(mine, benjamini_hochberg([c["p"] for c in mine])):
            c["q_bh"] = sig(q, 4)
    return comparisons


def table1(D: dict[str, ArmData]) -> list[dict]:
    rows = []
    for k, ((p15, s15), (p20, s20)) in PAPER_TABLE1.items():
        o15, o20 = mean_se(D[f"fig4a/{k}"].stuck), mean_se(D[f"fig4b/{k}"].stuck)
        rows.append({"condition": k, "ours_15": num(o15[0], 2), "ours_15_se": num(o15[1], 2),
                     "paper_15": p15, "paper_15_se": s15, "ours_20": num(o20[0], 2),
                     "ours_20_se": num(o20[1], 2), "paper_20": p20, "paper_20_se": s20})
    return rows


FIG3B_ARMS = ("common-reward", "agree-reward", "agree-reward-step", "dgaps", "agree-all-x1",
              "agree-all-x10")
FIG3B_IN_PAPER = ("common-reward", "agree-reward", "agree-reward-step")


def fig3b(D: dict[str, ArmData]) -> list[dict]:
    rows = []
    for k in FIG3B_ARMS:
        a = D[f"fig2/{k}"]
        m_, s_ = mean_se(a.stuck)
        rows.append({"condition": k, "in_paper": k in FIG3B_IN_PAPER,
                     "stuck_mean": num(m_, 2), "stuck_se": num(s_, 2),
                     "per_policy": [int(v) for v in a.stuck]})
    return rows


FIG3A_ARMS = ("fig2/dgaps", "fig2/common-reward", "fig2/agree-reward", "fig2/agree-reward-step",
              "fig2/agree-all-x10", "fig4a/centralized", "fig4a/agree-all",
              "fig4b/centralized", "fig4b/agree-all", "fig4b/agree-all-pairwise")


def fig3a(D: dict[str, ArmData]) -> list[dict]:
    rows = []
    for key in FIG3A_ARMS:
        ts = D[key].tests()
        pos = [t for t in ts if t["reward_T"] > 1e-9]
        st = [t for t in pos if t["stuck"]]

        def ratio(group):
            return num(np.mean([t["agreed_T"] / t["reward_T"] for t in group]), 3) \
                if group else None
        rows.append({
            "arm": key, "configurations": len(ts),
            "true_R_mean": num(np.mean([t["reward_T"] for t in ts]), 3),
            "agreed_R_mean": num(np.mean([t["agreed_T"] for t in ts]), 3),
            "positive_R": len(pos),
            "share_agreed_below_true": num(np.mean([t["agreed_T"] < t["reward_T"] - 1e-9
                                                    for t in pos]), 3) if pos else None,
            "ratio_mean": ratio(pos), "ratio_mean_stuck": ratio(st),
            **floor_summary(ts),
            "learning_R_true": num(float(np.mean(D[key].finals)), 3),
            "learning_R_used": num(float(np.mean(D[key].finals_used)), 3)})
    return rows


def tables(D: dict[str, ArmData], profile: Profile) -> Tables:
    return Tables(final_rows(D, profile), comparisons(D), table1(D),
                  mean_se(D["fig4b/agree-all-pairwise"].stuck), fig3b(D), fig3a(D))


def gather(tasks, results) -> dict[str, ArmData]:
    """The analysed runs, gathered per arm in the order of ``tasks``."""
    by_arm: dict[str, list] = {}
    for t, r in zip(tasks, results):
        by_arm.setdefault(t.arm.key, []).append((t, r))
    return {key: ArmData.from_runs(items[0][0].arm, [t.seed for t, _ in items],
                                   [r for _, r in items])
            for key, items in by_arm.items()}
