"""The report: report.md, the figures, and every number as JSON and CSV, written once.

Everything here renders what ``analysis`` measured and ``claims`` judged; nothing is
computed twice and no text is patched afterwards. Each section of report.md is one
function returning its lines.
"""
from __future__ import annotations

import csv
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ...files.outputs import final_window, provenance, write_json
from ...files.progress import fmt_time
from .analysis import (COMPARISON_HEADER, FINAL_HEADER, FLOOR_SLACK, PAPER_FIG3A,
                       SMOOTH_WINDOW, ArmData, Tables, group_levels, max_face_contacts, num,
                       paper_floor)
from .arms import ARMS, FIGURES, TABLE1_NAMES, Profile
from .stats import Spread, p_text
from .claims import REPRODUCED, THRESHOLDS, Claim


@dataclass
class Report:
    """What one report shows."""
    profile: Profile
    seeds: int
    D: dict[str, ArmData]
    claims: list[Claim]
    tables: Tables
    random: dict[int, tuple[float, float]]
    example: tuple[str, dict] | None
    timing: dict


def plot(path: Path, title: str, arms: list[ArmData]) -> None:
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
        ls = "--" if "pairwise" in a.arm.label or "flood" in a.arm.label else "-"
        ax.plot(x, mean[::step], ls, color=f"C{i}", lw=1.4, label=f"{a.arm.legend} "
                                                                  f"(n={len(s)})")
        ax.fill_between(x, (mean - se)[::step], (mean + se)[::step], color=f"C{i}", alpha=0.25,
                        lw=0)
    ax.set_xlabel("episode")
    ax.set_ylabel(f"CoM displacement, {SMOOTH_WINDOW}-episode mean (cells)")
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def md_table(header: list[str], rows: list[list]) -> str:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


def write_csv(path: Path, header: list[str], rows: list[list]) -> None:
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        w.writerows(rows)


def example_fig3a(D: dict[str, ArmData], out: Path) -> tuple[str, dict] | None:
    """The Fig. 2a test end configuration with the largest R - R^, drawn as text."""
    from ...engine.evaluate import load_policies, run_test_episode
    from ...engine.render import text_frame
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


def headline(r: Report) -> dict:
    """Every number of the report, for headline.json."""
    t = r.tables
    return {
        "profile": r.profile.name, "seeds": r.seeds,
        "episodes": {"fig2": r.profile.fig2_episodes, "fig4": r.profile.fig4_episodes},
        "timing": r.timing,
        "compute_seconds": round(sum(a.wall for a in r.D.values()), 1),
        "learning_levels": {g: num(v) for g, v in group_levels(r.D).items()},
        "random_policy": {str(m): {"mean": num(v[0]), "se": num(v[1])}
                          for m, v in r.random.items()},
        "final_performance": [dict(zip(FINAL_HEADER, row)) for row in t.final_rows],
        "table1": t.table1,
        "table1_pairwise": {"mean": num(t.pairwise_stuck[0], 2),
                            "se": num(t.pairwise_stuck[1], 2)},
        "fig3b": t.fig3b, "fig3a": t.fig3a,
        "fig3a_example": r.example[1] if r.example else None,
        "comparisons": t.comparisons,
        "verdicts": [{k: c.as_dict()[k] for k in ("id", "where", "claim", "verdict",
                                                  "evidence")} for c in r.claims],
        "provenance": provenance(),
    }


def write(out: Path, r: Report) -> dict:
    """Write the figures, the CSV and JSON files and report.md; return the headline."""
    for name, (title, keys) in FIGURES.items():
        plot(out / f"{name}.png", title, [r.D[k] for k in keys if k in r.D])
    t = r.tables
    write_csv(out / "final_performance.csv", FINAL_HEADER, t.final_rows)
    write_csv(out / "comparisons.csv", COMPARISON_HEADER,
              [[c[k] for k in COMPARISON_HEADER] for c in t.comparisons])
    write_csv(out / "table1.csv", list(t.table1[0]), [list(x.values()) for x in t.table1])
    write_csv(out / "fig3b.csv", ["condition", "in_paper", "stuck_mean", "stuck_se",
                                  "per_policy"],
              [[x["condition"], x["in_paper"], x["stuck_mean"], x["stuck_se"],
                " ".join(map(str, x["per_policy"]))] for x in t.fig3b])
    write_csv(out / "fig3a.csv", list(t.fig3a[0]), [list(x.values()) for x in t.fig3a])
    header = ["id", "where", "verdict", "claim", "evidence"]
    write_csv(out / "verdicts.csv", header, [[c.as_dict()[k] for k in header]
                                             for c in r.claims])
    h = headline(r)
    write_json(out / "headline.json", h)
    (out / "report.md").write_text(markdown(r, h))
    return h


# --- report.md, section by section -------------------------------------------------------

def markdown(r: Report, h: dict) -> str:
    lines = []
    for section in (_title, _verdicts, _setup, _figures, _fig3a, _fig3b, _table1, _beyond,
                    _flood, _details, _how):
        lines += section(r, h)
    return "\n".join(lines) + "\n"


def processes(n: int) -> str:
    return f"{n} process" + ("" if n == 1 else "es")


def made_text(parts: list[dict]) -> str:
    """How the runs were made, from the marker's ledger (``sweep.invocations``): each
    invocation that made some, its wall time, processes, niceness and the loop's time
    before and after its runs. A reproduction resumed over several invocations adds each."""
    if not parts:
        return "No invocation's timing of the runs is kept."
    def one(p):
        loop = "" if p.get("loop_before_s") is None else (
            f", the 20M-iteration loop {p['loop_before_s']:.2f} s before and "
            f"{p['loop_after_s']:.2f} s after")
        nice = "" if p.get("nice") is None else f", nice {p['nice']}"
        when = "" if not p.get("finished") else f" (finished {p['finished']})"
        return f"{fmt_time(p['run_seconds'])} on {processes(p['jobs'])}{nice}{loop}{when}"
    total = sum(p["run_seconds"] for p in parts)
    return (f"The runs took {fmt_time(total)} of wall time in {len(parts)} invocation"
            f"{'s' if len(parts) > 1 else ''}: " + "; ".join(one(p) for p in parts) + ".")


def timing_text(t: dict) -> str:
    """How long the runs took (every invocation that made some, kept in the marker) and this
    report's invocation."""
    text = made_text(t.get("invocations", []))
    if t.get("total_seconds") is not None:
        text += (f" This invocation took {fmt_time(t['total_seconds'])} of wall time on "
                 f"{processes(t['jobs'])} ({t['ran']} runs made, {t['skipped']} already done).")
    return text


def _title(r: Report, h: dict) -> list[str]:
    p, t, prov = r.profile, r.timing, h["provenance"]
    out = ["# Reproduction: Efficient Distributed Reinforcement Learning Through Agreement\n",
           f"Varshavskaya, Kaelbling & Rus (2008), reproduced with `swarm reproduce --profile "
           f"{p.name}`: {r.seeds} runs (seeds 0..{r.seeds - 1}) per condition, "
           f"{p.fig2_episodes:,} episodes for Fig. 2 and 3b, {p.fig4_episodes:,} for "
           f"Fig. 4 and Table 1, on the in-process engine (the same learner as the swarm).",
           f"Code: agreeswarm {prov['version']}, commit `{prov['git_commit']}`; "
           f"{time.strftime('%Y-%m-%d %H:%M')}. Learning compute: "
           f"{h['compute_seconds'] / 60:.1f} core-minutes. {timing_text(t)}\n"]
    if p.name != "paper":
        out.append(f"> This is the `{p.name}` profile: fewer episodes than the paper "
                   f"(100,000 for Fig. 2, 10,000 for Fig. 4). Verdicts about late learning and "
                   f"about stuck policies may change with the `paper` profile.\n")
    return out


def _verdicts(r: Report, h: dict) -> list[str]:
    return ["## Verdicts\n",
            md_table(["claim (where)", "verdict", "evidence"],
                     [[f"{c.claim} ({c.where})", f"**{c.verdict}**", c.evidence]
                      for c in r.claims]),
            "\nThe reasons are in [Verdicts in detail](#verdicts-in-detail); the thresholds in "
            "[How verdicts are decided](#how-verdicts-are-decided).\n"]


SETUP = [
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
    "Agreement: neighbour-average (Alg. 2) in every figure, to convergence "
    "(max change <= 1e-6, at most 2,000 rounds); agree-reward-step keeps a running "
    "estimate with two exchange rounds after every step. pairwise (Eq. 5) and flood only "
    "in the beyond-the-paper rows.",
]


def _criterion() -> str:
    from ...engine.criterion import CRITERION
    return CRITERION


def _setup(r: Report, h: dict) -> list[str]:
    out = ["## Setup and MODEL.md's choices\n",
           "Every point the paper leaves open follows MODEL.md, the project's model "
           "specification. The ones that matter here:\n"]
    out += [f"- {line}" for line in SETUP + ["Test episodes (Fig. 3b, Table 1): "
                                             + _criterion()]]
    out.append("")
    rows = []
    for key, a in r.D.items():
        c = a.arm.config(r.profile, 0)
        rows.append([key, c.condition, c.agreement, f"{c.modules} ({c.shape[0]}x{c.shape[1]})",
                     c.steps, f"{a.episodes:,}", f"{c.alpha_start:g} -> {c.alpha_end:g} / "
                     f"{c.alpha_episodes}", f"{c.beta_start:g} -> {c.beta_end:g} / "
                     f"{c.beta_episodes}",
                     f"{c.alpha_scale:g}" if c.condition == "agree-all" else "-", len(a.seeds)])
    out.append(md_table(["arm", "condition", "agreement", "modules", "T", "episodes",
                         "alpha / episodes", "beta / episodes", "alpha scale", "runs"], rows))
    rnd = r.random
    out.append(f"\nA uniform random policy moves the CoM {rnd[15][0]:.2f} ± {rnd[15][1]:.2f} "
               f"cells in an episode with 15 modules (T=50) and {rnd[20][0]:.2f} ± "
               f"{rnd[20][1]:.2f} with 20 (T=100) (mean ± SE, n = 200 episodes each).\n")
    return out


def perf_table(r: Report, keys: list[str]) -> str:
    fr = {row[0]: row for row in r.tables.final_rows}
    levels = group_levels(r.D)
    return md_table(
        ["condition", "final CoM, mean ± SD (n)", "learning time (episodes), mean ± SD (n)",
         "stuck of 10, mean ± SD (n)", "agreement rounds (final, mean)"],
        [[ARMS[k].legend if k in ARMS else k, format(Spread.of(r.D[k].finals), ".2f"),
          "n/a" if fr[k][9] is None else format(
              Spread.of(r.D[k].times_to(levels[r.D[k].arm.group])), ".0f"),
          format(Spread.of(r.D[k].stuck), ".1f"), f"{fr[k][14]:.1f}"] for k in keys])


CMP_NOTE = ("Welch t-tests (A - B with its 95% Welch CI; q: Benjamini-Hochberg over this "
            "table's tests; the verdicts are decided with Holm, see below):\n")


def cmp_table(r: Report, exp: str) -> str:
    def f(v, fmt):
        return "n/a" if v is None else format(v, fmt)
    rows = [[c["a"], c["b"], c["metric"], f(c["mean_a"], ".4g"), f(c["mean_b"], ".4g"),
             f"{f(c['difference'], '+.3g')} [{f(c['ci95_low'], '+.3g')}, "
             f"{f(c['ci95_high'], '+.3g')}]", f(c["t"], ".2f"), f(c["df"], ".1f"),
             p_text(c["p"]), p_text(c["q_bh"])]
            for c in r.tables.comparisons if c["experiment"] == exp]
    return md_table(["A", "B", "metric", "mean A", "mean B", "A - B [95% CI]", "t", "df", "p",
                     "q (BH)"], rows)


def _figures(r: Report, h: dict) -> list[str]:
    out = []
    for name, (title, keys) in FIGURES.items():
        out += [f"## {title}\n", f"![{name}]({name}.png)\n",
                f"Mean over runs of the {SMOOTH_WINDOW}-episode smoothed CoM displacement, "
                f"with a standard-error band. Final performance is the mean of the last "
                f"{final_window(r.D[keys[0]].episodes):,} episodes. Learning time: episodes "
                f"until the smoothed curve reaches {h['learning_levels'][keys[0].split('/')[0]]}"
                f" (80% of the lowest mean final value of this group's conditions).\n",
                perf_table(r, keys), "\n" + CMP_NOTE, cmp_table(r, name)]
        if name == "fig2b":
            out.append("\n`time_to_good`: episodes until the smoothed curve reaches 80% of "
                       "common-reward's mean final value (the run length if never).")
        out.append("")
    return out


def _fig3a(r: Report, h: dict) -> list[str]:
    out = ["## Fig. 3a: the modified reward of neighbour-average agreement\n",
           "For each learned policy, the configuration after T steps of each of its test "
           "episodes: the true mean of the local rewards R^i = x_T^i - x_0^i beside the value "
           "R^ that neighbour-average agreement converges to on that configuration (the "
           "(n_i + 1)-weighted mean). The last two columns are from learning: the mean CoM "
           "displacement of the final episodes and the mean reward the modules actually used "
           "(for agree-reward this is R^).\n",
           md_table(["arm", "configurations", "true R (mean)", "agreed R^ (mean)",
                     "with R > 0", "share R^ < R", "R^/R (R > 0)", "R^/R (stuck)",
                     "no R_i < 0", "floor 2R/(1+n) (mean)", "least R^/R", "R^ >= floor",
                     "learning: true R", "learning: R used"],
                    [[x["arm"], x["configurations"], x["true_R_mean"], x["agreed_R_mean"],
                      x["positive_R"], x["share_agreed_below_true"], x["ratio_mean"],
                      x["ratio_mean_stuck"], x["floor_configurations"],
                      _or_dash(x["floor_mean"]), _or_dash(x["ratio_min"]),
                      {True: "all", False: "NOT all", None: "-"}[
                          x["floor_holds"]], x["learning_R_true"], x["learning_R_used"]]
                     for x in r.tables.fig3a]), ""] + _fig3a_floor()
    if r.example:
        text, ex = r.example
        out += [f"\nThe Fig. 2a test configuration with R > 0 and the largest gap R - R^ (run "
                f"`{ex['run']}`, test {ex['test']}): true mean R = {ex['R']:.2f}, agreed R^ = "
                f"{ex['agreed']:.2f} (the paper's example: 2.4 and 0.63). Ids as in the start "
                f"rectangle; `#` is the wall.\n",
                "```\n" + text + "\n```",
                "Local rewards by id: " + ", ".join(f"{i}: {v:g}" for i, v in
                                                    enumerate(ex["rewards"])) + "\n"]
    return out


def _or_dash(v) -> str:
    return "-" if v is None else str(v)


def _fig3a_floor() -> list[str]:
    """How low neighbour-average's limit can be, and the paper's example against it."""
    n, R, agreed = PAPER_FIG3A["modules"], PAPER_FIG3A["R"], PAPER_FIG3A["agreed"]
    e = max_face_contacts(n)
    return [
        "**The paper's example cannot happen under Alg. 2 as printed (MODEL.md's "
        "neighbour-average).** Its limit is R^ = sum (n_i + 1) R_i / sum (n_i + 1), n_i the "
        "face neighbours of module i. On a face-connected robot every n_i >= 1, and "
        "sum (n_i + 1) = N + 2E, E the face contacts. So when no local reward is negative "
        "(the example: modules 1-10 at 0, the rest >= 0):\n",
        "`R^ >= 2 sum R_i / (N + 2E) = 2R / (1 + n)`, with n = 2E / N the mean number of face "
        "neighbours,\n",
        f"and E <= 2N - ceil(2 sqrt N) = {e} for N = {n} (the most contacts {n} lattice "
        f"cells can have, the 5x3 rectangle's; Harary and Harborth 1976). The example has "
        f"R = {R:g}, sum R = {n * R:g}: R^ >= {2 * n * R:g} / {n + 2 * e} = "
        f"{paper_floor():.2f}, against the paper's {agreed:g} (R^/R >= {2 * n / (n + 2 * e):.2f}"
        f" for every such configuration; the example's is {agreed / R:.2f}). The columns "
        f"'no R_i < 0' to 'R^ >= floor' check the floor on this run's own configurations "
        f"(to {FLOOR_SLACK:g}, the agreement's stopping short of its limit).\n",
        f"The alternative limit we have, the plain mean (`--agreement pairwise`, and "
        f"`flood-mean` exactly), gives R^ = R = {R:g}, further from {agreed:g}; it is what "
        f"common-reward learns from (agree-reward with flood-mean is common-reward bit for "
        f"bit), so that arm is already here beside agree-reward. Reaching {agreed:g} needs "
        f"the zero-reward modules to weigh on average at least "
        f"{R / agreed:.1f} times a one-neighbour module (for any weight w_i = w(n_i) that does "
        f"not fall with n_i, R^ >= w(1) sum R / sum w_i), where n_i + 1 gives at most "
        f"{(n + 2 * e) / (2 * n):.2f}. So our Alg. 2 differs from the paper's here: ours is "
        f"the algorithm the paper prints, and no setting of ours makes {agreed:g}; the paper "
        f"does not say how its simulator agreed.\n"]


def _fig3b(r: Report, h: dict) -> list[str]:
    return ["## Fig. 3b: stuck test runs of the Fig. 2a policies\n",
            f"Mean number of stuck (non-gait) test runs out of 10, ± standard error (SE) over "
            f"the {r.seeds} learned policies. The paper's numbers are not in our copy; its "
            f"finding is that all three conditions give similar numbers. Rows marked * are not "
            f"in the paper.\n",
            md_table(["condition", "stuck of 10, mean ± SE", "per policy"],
                     [[x["condition"] + ("" if x["in_paper"] else " *"),
                       f"{x['stuck_mean']:.1f} ± {x['stuck_se']:.1f}",
                       " ".join(map(str, x["per_policy"]))] for x in r.tables.fig3b]),
            "\n" + cmp_table(r, "fig3b") + "\n"]


def _table1(r: Report, h: dict) -> list[str]:
    pw = r.tables.pairwise_stuck
    return ["## Table 1: non-gait local optima of the Fig. 4 policies\n",
            f"Mean number of non-gait test runs out of 10, ± standard error (SE) over the "
            f"learned policies (ours: n = {r.seeds}; the paper's: n = 10), as the paper gives "
            f"them; ours beside the paper's.\n",
            md_table(["", "15 mods, T=50: ours, mean ± SE", "paper, mean ± SE",
                      "20 mods, T=100: ours, mean ± SE", "paper, mean ± SE"],
                     [[TABLE1_NAMES[x["condition"]],
                       f"{x['ours_15']:.1f} ± {x['ours_15_se']:.1f}",
                       f"{x['paper_15']:g} ± {x['paper_15_se']:g}",
                       f"{x['ours_20']:.1f} ± {x['ours_20_se']:.1f}",
                       f"{x['paper_20']:g} ± {x['paper_20_se']:g}"] for x in r.tables.table1]
                     + [["agreement with pairwise averaging (beyond the paper)", "-", "-",
                         f"{pw[0]:.1f} ± {pw[1]:.1f}", "-"]]),
            "\n" + cmp_table(r, "table1") + "\n"]


def _beyond(r: Report, h: dict) -> list[str]:
    b = next(c for c in r.claims if c.id == "beyond-pairwise")
    return ["## Beyond the paper: agree-all with pairwise agreement, 20 modules\n",
            "The paper explains the Fig. 4b gap by neighbour averaging modifying the reward, "
            "and says exact pairwise averaging (Eq. 5) would not. The dashed curve in Fig. 4b "
            "is agree-all with MODEL.md's pairwise scheme, otherwise as Fig. 4b.\n",
            perf_table(r, ["fig4b/centralized", "fig4b/agree-all", "fig4b/agree-all-pairwise"]),
            "\n" + CMP_NOTE, cmp_table(r, "beyond") + "\n",
            "Gait compactness (mean face neighbours per module in gait tests):\n",
            cmp_table(r, "fig5") + "\n",
            f"Finding: **{b.verdict}**. {b.evidence}.\n"]


def _flood(r: Report, h: dict) -> list[str]:
    b = next(c for c in r.claims if c.id == "beyond-flood")
    return ["## Beyond the paper: agree-all with flood agreement\n",
            "flood (MODEL.md) ends exactly where neighbour-average converges, the "
            "(n_i + 1)-weighted mean, in about a diameter of rounds instead of hundreds. The "
            "dashed `flood` curves in Fig. 4a and 4b are agree-all with it, otherwise as "
            "there.\n",
            perf_table(r, ["fig4a/agree-all", "fig4a/agree-all-flood", "fig4b/agree-all",
                           "fig4b/agree-all-flood"]),
            "\n" + CMP_NOTE, cmp_table(r, "flood") + "\n",
            f"Finding: **{b.verdict}**. {b.evidence}.\n"]


def _details(r: Report, h: dict) -> list[str]:
    out = ["## Verdicts in detail\n"]
    for c in r.claims:
        out += [f"### {c.where}: {c.verdict}\n", f"*Claim.* {c.claim}\n",
                f"*Evidence.* {c.evidence}.\n"]
        if c.reason and c.id.startswith("beyond"):
            out.append(f"*Note.* {c.reason}\n")
        elif c.reason and c.verdict != REPRODUCED:
            out.append(f"*Why we may differ.* {c.reason}\n")
    return out


def _how(r: Report, h: dict) -> list[str]:
    return (["## How verdicts are decided\n"] + [f"- {t}" for t in THRESHOLDS] +
            ["\n## Files\n",
             "- `fig2a.png`, `fig2b.png`, `fig4a.png`, `fig4b.png`: the learning curves.",
             "- `headline.json`: every number of this report; `final_performance.csv`, "
             "`comparisons.csv`, `table1.csv`, `fig3a.csv`, `fig3b.csv`, `verdicts.csv`.",
             "- `runs/<group>/<arm>/seed<k>/`: each run as `swarm sim` writes it (config.json, "
             "summary.json, curve.csv, policies.npz; no curve.png: the figures above draw "
             "every curve) and its `eval.json`; "
             "`swarm eval` and `swarm render` work on these folders."])
