"""The study's report.md and figures, rendered from study_report's rows (no numbers are
computed here but for the text's means)."""
from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from ...files.progress import fmt_time
from .analysis import LEARNED_FRACTION, TESTS_PER_POLICY
from .plateau import PER
from .report import made_text, md_table
from .scaling import LINKS, MARGIN
from .stats import Spread, p_text
from .study import (HEADLINE, SCHEMES, SIZES, T_PER_BOUND, UNCAPPED, budget_label,
                    schemes_at, steps_for)
from .study_report import ROUND_EDGES, cap_share, cell, finals, survival

SECTIONS = ("Rules", "The alpha sweep", "Plateaus", "Does agree-all keep up with central GAPS?",
            "Learning times", "Agreement rounds and the round cap",
            "The 40-module gap: neighbour-average against flood",
            "A decentralized baseline of today: average-theta",
            "Gaits or stuck: the learned policies' test episodes", "What it costs on the wire",
            "Agreement on a budget", "The swarm checks", "Files")


def _f(v, fmt=".2f") -> str:
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, fmt)


def _title(prof, seeds, S, h) -> list[str]:
    t, prov = h["timing"], h["provenance"]
    sizes = ", ".join(f"{n} ({SIZES[n][0]}x{SIZES[n][1]}, T = {steps_for(*SIZES[n])}, alpha "
                      f"{h['alphas'][n]:g})" for n in S.sizes)
    return ["# The study: agreement as the robot grows, to a plateau, and what it costs\n",
            f"`swarm reproduce --profile {prof.name}`: {seeds} seeds per arm and size. Sizes "
            f"(start shape, T, alpha chosen): {sizes}. agreeswarm {prov['version']}, commit "
            f"`{prov['git_commit']}`, {time.strftime('%Y-%m-%d %H:%M')}. "
            + made_text(t.get("invocations", []))
            + f" The runs' own times summed, one process each: "
            f"{fmt_time(t['run_cpu_seconds'])}. "
            + ("This report was rendered again from them (`--report-only`), in "
               f"{fmt_time(t['wall_seconds'])}." if t.get("report_only") else
               f"This invocation took {fmt_time(t['wall_seconds'])} of wall time on "
               f"{t['jobs']} processes, the report and the swarm checks included; a "
               f"20-million-iteration Python loop took {t['loop_before_s']:.2f} s before "
               f"and {t['loop_after_s']:.2f} s after (how fast the machine was).") + "\n"]


def _rules(S, h) -> list[str]:
    p = S.plateau
    caps = ", ".join(f"{S.caps[n]:,} at {n}" for n in S.sizes)
    return ["## Rules\n",
            f"- **T** = round({T_PER_BOUND:.2f} N / (W + H)). In one step at most the top "
            "row (W modules, sliding forward on the row below) and the front column (H, "
            "tumbling forward) gain a cell in x, so a W x H robot's centre of mass moves at "
            "most (W + H) / N cells a step, T (W + H) / N in an episode. The rule keeps that "
            "bound at Fig. 4a's (5x3, T = 50: 26.7 cells) at every size (so 20 modules get "
            "T = 59, not Fig. 4b's 100; the `scaling` profile keeps the paper's T and "
            "alpha and is not part of this study).",
            f"- **alpha**: per size, centralized at alpha_start in {list(S.alphas)} (Fig. 4's "
            f"schedule: to a tenth over 1,500 episodes, beta 1 -> 3 over 1,500, alpha_scale "
            f"1), {S.sweep_seeds} seeds, {S.sweep_episodes:,} episodes; the alpha with the "
            "highest mean final is used for every scheme at that size: the question is "
            "whether agreement reproduces the central learner at the central learner's own "
            "settings, and a per-scheme alpha would compare each scheme's best instead.",
            f"- **Plateau**: checked at {p['first']:,} episodes and every {p['chunk']:,} after; "
            f"over the last {p['window']:,} episodes, the OLS slope of the per-episode CoM "
            f"displacement, as a rise per {PER:,.0f} episodes, must have its 90% CI (two "
            f"one-sided t-tests at 5%) inside ±max({p['rel']:.0%} of the window's mean, "
            f"{p['floor']:g} cells): an equivalence test, so a noisy or rising curve is not a "
            f"plateau. Caps: {caps} episodes; a run at its cap is *not at a plateau* "
            "(censored), reported beside every verdict. A later jump (a gait found late) is "
            "not ruled out by any finite window.",
            f"- **Final**: the mean of a run's last {S.final_blocks * S.block:,} episodes. "
            f"**Learning time**: the end of the first {S.block}-episode block whose mean "
            f"reaches {LEARNED_FRACTION:.0%} of centralized's mean final at that size "
            "(centralized alone sets it); a run that never does is censored at its length "
            "(Kaplan-Meier).",
            f"- **Verdicts**: Welch's t-test and the equivalence test (TOST) at ±{MARGIN:.0%} "
            "of centralized's mean final at that size, a margin fixed before the runs; "
            "*equivalent*: TOST p < 0.05; else *better* / *worse*: Welch p < 0.05 with the "
            "difference above / below 0; else *inconclusive*. p-values Holm-corrected over "
            "each table (a TOST and a Welch p per row).\n"]


def _alpha(S, d) -> list[str]:
    rows = []
    for n in S.sizes:
        for a in S.alphas:
            f = [r["final"] for r in d["alpha"] if r["modules"] == n and r["alpha"] == a]
            rows.append([n, f"{a:g}", format(Spread.of(f), ".2f"),
                         "**chosen**" if d["alphas"][n] == a else ""])
    return ["## The alpha sweep\n", "Centralized's final at each alpha (`alpha.csv`).\n",
            md_table(["modules", "alpha_start", "final, mean ± SD (n)", ""], rows), ""]


def _plateaus(S, runs) -> list[str]:
    rows = []
    for n in S.sizes:
        for s in schemes_at(S, n):
            c = cell(runs, n, s)
            e = [r["episodes"] for r in c]
            at = sum(bool((r["plateau"] or {}).get("at_plateau")) for r in c)
            rows.append([n, s, len(c), at, len(c) - at, f"{int(np.median(e)):,}",
                         f"{min(e):,} - {max(e):,}", f"{S.caps[n]:,}"])
    return ["## Plateaus\n",
            "Runs at a plateau by the rule, and not (stopped by the cap: censored).\n",
            md_table(["modules", "arm", "runs", "at a plateau", "not (at the cap)",
                      "episodes, median", "range", "cap"], rows), ""]


def _verdict_row(v) -> list:
    ref = v["mean_b"]
    rel = f" ({v['difference'] / ref:+.0%})" if ref else ""
    return [v["modules"], v["a"], f"{_f(v['mean_a'])} ± {_f(v['sd_a'])} ({v['n_a']})",
            f"{_f(v['mean_b'])} ± {_f(v['sd_b'])} ({v['n_b']})",
            f"{_f(v['difference'], '+.2f')} [{_f(v['ci95_low'], '+.2f')}, "
            f"{_f(v['ci95_high'], '+.2f')}]{rel}", f"± {_f(v['margin'])}",
            f"{p_text(v['p_tost'])} ({p_text(v['p_tost_holm'])})",
            f"{p_text(v['p_welch'])} ({p_text(v['p_welch_holm'])})", f"**{v['verdict']}**",
            f"{v['a_not_at_plateau']} / {v['b_not_at_plateau']}"]


VERDICT_COLUMNS = ["modules", "A", "A final, mean ± SD (n)", "B final, mean ± SD (n)",
                   "A - B [95% CI] (of B)", "margin", "TOST p (Holm)", "Welch p (Holm)",
                   "verdict", "not at a plateau, A / B"]


def _keeps_up(S, d) -> list[str]:
    mine = [v for v in d["verdicts"] if v["table"] == "central"]
    head = [v for v in mine if v["a"] == HEADLINE]
    words = "; ".join(f"{v['modules']} modules: **{v['verdict']}**" for v in head)
    return ["## Does agree-all keep up with central GAPS?\n",
            f"**agree-all (flood) against centralized** — {words}.\n",
            f"Every agreeing arm (A) against centralized (B) at the same size; Holm over "
            f"this table's {2 * len(mine)} p-values. CIs: the raw 95% Welch CIs.\n",
            md_table(VERDICT_COLUMNS, [_verdict_row(v) for v in mine]),
            "\n![finals by size](finals.png)\n",
            "One panel a size: T and alpha differ between sizes, so no line joins them.\n"]


def _km(km, cap) -> str:
    if km.n == 0:
        return "-"
    med, lo, hi = km.median()

    def at(v):
        return "not reached" if not math.isfinite(v) else f"{v:,.0f}"
    return f"{at(med)} [{at(lo)}, {at(hi)}] ({km.events} of {km.n})"


def _learning(S, runs, d) -> list[str]:
    rows = [[n, s, _km(survival(runs, n, s), S.caps[n])] for n in S.sizes for s in SCHEMES]
    lv = ", ".join(f"{_f(d['levels'][n], '.3f')} at {n}" for n in S.sizes)
    return ["## Learning times\n",
            f"Kaplan-Meier median [95% Brookmeyer-Crowley CI] (runs reaching the threshold). "
            f"Thresholds: {lv}.\n",
            md_table(["modules", "scheme", "learning time: median [95% CI] (reached)"], rows),
            ""] + [f"![{n} modules](curves-n{n}.png)" for n in S.sizes] + [
            "\nEach curve: the mean over the runs still running of their "
            f"{S.block}-episode means; a run that stopped at its plateau leaves the mean.\n"]


def _rounds(S, runs) -> list[str]:
    rows = []
    for n in S.sizes:
        for s in schemes_at(S, n):
            c = cell(runs, n, s)
            if s in ("centralized", "dgaps") or not c:
                continue
            share = cap_share(c)
            rows.append([n, s, c[0]["config"]["agree_max_rounds"] if share is not None
                         else "-", _f(np.mean([r["rounds"]["mean"] for r in c]), ".1f"),
                         f"{min(r['rounds']['p50'] for r in c):g} - "
                         f"{max(r['rounds']['p50'] for r in c):g}",
                         f"{max(r['rounds']['p95'] for r in c):g}",
                         max(r["rounds"]["max"] for r in c),
                         "-" if share is None else f"{share:.1%}",
                         "-" if share is None else f"{1 - share:.1%}"])
    return ["## Agreement rounds and the round cap\n",
            "Rounds of the end-of-episode agreement, every episode of every run: the mean, "
            "the runs' medians (range), the largest 95th percentile, the maximum, and the "
            "share of episodes stopped by the cap (`agree_max_rounds`; an episode that "
            "converged exactly at the cap counts as stopped by it) and the converged share. "
            "Per run and block: `curves.csv`; the distribution: `rounds_hist.csv`.\n",
            md_table(["modules", "arm", "cap", "rounds, mean", "median (runs)", "p95 (max)",
                      "max", "stopped by the cap", "converged"], rows),
            "\n![rounds](rounds.png)\n"]


def gap_finding(capped: dict, uncapped: dict | None, share: float | None) -> str:
    """The cap hypothesis at one size, by a stated rule: supported when neighbour-average
    at the default cap is not equivalent to flood, and with the cap ten times higher it is
    (the two have the same limit, MODEL.md)."""
    if capped["verdict"] == "equivalent":
        return "no gap: neighbour-average at the default cap is equivalent to flood"
    if capped["verdict"] == "inconclusive":
        return ("no gap shown: at the default cap neighbour-average is neither equivalent "
                "to flood nor different from it, so there is no gap here for the cap to "
                f"explain (stopped by the cap in {_f(100 * (share or 0.0), '.1f')}% of "
                "episodes)")
    if uncapped is None:
        return "not tested: this profile has no uncapped neighbour-average"
    if uncapped["verdict"] == "equivalent":
        return (f"**the cap explains the gap**: stopped by the cap in {_f(100 * share, '.1f')}"
                f"% of episodes at the default cap, neighbour-average is "
                f"{capped['verdict']} against flood; with the cap at {UNCAPPED:,} it is "
                f"equivalent")
    return (f"**the cap alone does not explain it**: with the cap at {UNCAPPED:,} "
            f"neighbour-average is still {uncapped['verdict']} against flood")


def _gap(S, runs, d) -> list[str]:
    mine = {(v["modules"], v["a"]): v for v in d["verdicts"] if v["table"] == "gap"}
    lines = []
    for n in S.budget_sizes:
        share = cap_share(cell(runs, n, "agree-all-na"))
        lines.append(f"- {n} modules: " + gap_finding(
            mine[n, "agree-all-na"], mine.get((n, budget_label(UNCAPPED))), share) + ".")
    return ["## The 40-module gap: neighbour-average against flood\n",
            "Neighbour-average and flood have the same limit (MODEL.md), so a gap between "
            "them is agreement stopped short. The hypothesis: neighbour-average hits the "
            "round cap (2,000) and stops unconverged. Test: neighbour-average at the default "
            f"cap and at {UNCAPPED:,} against flood, the same rule as above (Holm over this "
            "table); the rounds and the share stopped by the cap are in the table above.\n",
            md_table(VERDICT_COLUMNS, [_verdict_row(v) for v in mine.values()]), ""] + lines + [""]


def _theta(S, runs, d) -> list[str]:
    mine = [v for v in d["verdicts"] if v["table"] == "theta"]
    tr = {(r["modules"], r["scheme"]): r for r in d["traffic"]}
    bytes_rows = [[n, _f(tr[n, "average-theta"]["coordination_bytes"], ",.0f"),
                   _f(tr[n, HEADLINE]["coordination_bytes"], ",.0f"),
                   _f(tr[n, "average-theta"]["coordination_bytes"]
                      / tr[n, HEADLINE]["coordination_bytes"], ".2f")
                   if tr[n, HEADLINE]["coordination_bytes"] else "-"] for n in S.sizes]
    return ["## A decentralized baseline of today: average-theta\n",
            "Each module, after its own GAPS update (own reward, own counts), averages "
            "theta with its lattice neighbours (Metropolis-Hastings weights: decentralized "
            "SGD's consensus step). Against agree-all (flood), margin ±10% of centralized's "
            "final (Holm over this table):\n",
            md_table(VERDICT_COLUMNS, [_verdict_row(v) for v in mine]),
            "\nWhat each sends per episode for it (engine, every episode of every seed: "
            "average-theta's thetas against flood's relays):\n",
            md_table(["modules", "average-theta bytes", "agree-all (flood) bytes",
                      "ratio"], bytes_rows), ""]


def _gaits(S, d) -> list[str]:
    rows = [[r["modules"], r["arm"], r["runs"],
             f"{_f(r['stuck_mean'])} ± {_f(r['stuck_sd'])} of {r['tests']}",
             r["all_stuck"], f"{_f(r['test_com_mean'])} ± {_f(r['test_com_sd'])}",
             _f(r["final_mean"])] for r in d["gaits"]]
    by = {(r["modules"], r["arm"]): r for r in d["gaits"]}
    notes = [f"- {n} modules: average-theta's runs are stuck in "
             f"{_f(by[n, 'average-theta']['stuck_mean'], '.1f')} of {by[n, 'average-theta']['tests']} "
             f"tests on average ({by[n, 'average-theta']['all_stuck']} of "
             f"{by[n, 'average-theta']['runs']} runs in every one), centralized's in "
             f"{_f(by[n, 'centralized']['stuck_mean'], '.1f')}, agree-all (flood)'s in "
             f"{_f(by[n, HEADLINE]['stuck_mean'], '.1f')}."
             for n in S.sizes if (n, "average-theta") in by and (n, "centralized") in by
             and (n, HEADLINE) in by]
    return ["## Gaits or stuck: the learned policies' test episodes\n",
            "Each run's final policies, run from the start configuration for 3T steps in "
            f"{TESTS_PER_POLICY} test episodes (`swarm eval`: MODEL.md's test streams, the "
            "run's final beta), counted as the paper's Table 1 counts them: a test is "
            "**stuck** (a non-gait local optimum) when the centre of mass advances less than "
            "1 cell over its last T steps, and a gait otherwise. The final, learning's "
            "measure (the CoM displacement in T steps), does not tell a gait from a robot "
            "that spreads forward once and stops. Each ± is an SD over the runs (their number "
            "in the table); these counts are described, not tested.\n",
            md_table(["modules", "arm", "runs", "stuck (mean ± SD)", "runs stuck in every test",
                      "CoM after 3T (mean ± SD)", "final (T steps)"], rows), ""] + notes + [""]


def _traffic(S, d) -> list[str]:
    links = [f"s on {k} (busiest)" for k in LINKS]
    rows = [[r["modules"], r["scheme"], _f(r["messages"], ",.0f"), _f(r["bytes"], ",.0f"),
             _f(r["coordination_bytes"], ",.0f"), _f(r["per_module_bytes"], ",.0f"),
             _f(r["hub_received_bytes"], ",.0f"),
             _f(r["compressed_coordination_bytes"], ",.0f")]
            + [_f(r[k], ".3g") for k in r if k.startswith("seconds_")] for r in d["traffic"]]
    return ["## What it costs on the wire\n",
            "The engine's count (agreeswarm/engine/traffic.py), per episode, the mean over "
            "every episode of every seed; first sends only. *Coordination*: what the "
            "learners send each other beyond the world's step messages (agree, relay, "
            "counts, consensus). *Per module*: coordination / N. *Hub (centralized)*: every "
            "module gathers every other's counts, so each is a hub; a receiver gets the "
            "N - 1 others' counts, total / N on average and never more than total / (N - 1), "
            "the column's bound (the whole total is what all modules together receive). "
            "*Compressed*: the same messages with each row of counts as ten float32 instead "
            "of float64 (vals 40 bytes a row, not 80; neighbour-average's and pairwise's "
            "agree messages only, the rest unchanged). Link seconds: the busiest module's "
            "bytes (the hub's for centralized, else the mean module's) at the link's rate.\n",
            md_table(["modules", "scheme", "messages", "bytes", "coordination",
                      "per module", "hub receives", "compressed"] + links, rows), ""]


def _budget(S, d) -> list[str]:
    rows = [[r["modules"], r["arm"], _f(r["agree_max_rounds"], "d") if r["agree_max_rounds"]
             else "-", _f(r["coordination_bytes"], ",.0f"),
             f"{_f(r['final_mean'])} ± {_f(r['final_sd'])} ({r['runs']})",
             "-" if r["cap_share"] is None else f"{r['cap_share']:.1%}",
             "**yes**" if r["on_front"] else ""] for r in d["budget"]]
    return ["## Agreement on a budget\n",
            "Neighbour-average stopped after k rounds (`--agree-max-rounds k`), beside the "
            f"default cap (2,000), {UNCAPPED:,} (to convergence), flood, flood-mean and "
            "average-theta: the final against the coordination bytes per episode. On the "
            "front: no other arm has at most its bytes and at least its mean final.\n",
            md_table(["modules", "arm", "k", "bytes / episode", "final, mean ± SD (n)",
                      "stopped by the cap", "on the front"], rows),
            "\n![budget front](budget-front.png)\n"]


def _checks(d) -> list[str]:
    rows = [[r["modules"], r["arm"], r["episodes"], _f(r["messages_engine"], ",.0f"),
             _f(r["bytes_engine"], ",.0f"), _f(r["messages_swarm"], ",.0f"),
             _f(r["bytes_swarm"], ",.0f"), "**equal**" if r["equal"] else "**differ**",
             r["missed_actions"]] for r in d["checks"]]
    return ["## The swarm checks\n",
            "Seed 0 of each arm for its first few episodes, as `swarm run` (one process a "
            "module, closed swarm) and as the engine, per episode on **those same "
            "episodes**, over the kinds the engine counts; *equal*: every kind's messages "
            "and bytes the same. Arms whose episode sends over 200 MB are not checked (hours "
            "through one host).\n",
            md_table(["modules", "arm", "episodes", "engine messages", "engine bytes",
                      "swarm messages", "swarm bytes", "verdict", "missed actions"], rows),
            ""]


FILES = [
    "- `runs.csv`: a row per run: size, T, alpha, arm, seed, episodes and cap, the plateau "
    "test (rise per 1,000 episodes, its 90% CI, the margin), final, learning time and "
    "whether reached, the threshold, the test episodes (how many, how many stuck, the CoM at "
    "their end), rounds (mean, median, p95, max, stopped by the cap), traffic per episode.",
    "- `gaits.csv`: per size and arm, the test episodes stuck and the CoM after 3T steps "
    "(the table above).",
    "- `curves.csv`: per run, per block of episodes: the CoM mean, rounds mean and max, "
    "episodes stopped by the cap.",
    "- `rounds_hist.csv`: per size and arm, episodes by rounds.",
    "- `alpha.csv`: the alpha sweep's runs and the alpha chosen.",
    "- `verdicts.csv`: every test of the three tables (central, theta, gap), raw and Holm "
    "p-values, CIs, verdicts.",
    "- `budget.csv`, `traffic.csv`, `swarm_checks.csv`: the tables above; `headline.json`: "
    "the verdicts, timing and provenance.",
]


def markdown(prof, seeds, S, runs, d, h) -> str:
    L = _title(prof, seeds, S, h) + _rules(S, h) + _alpha(S, d) + _plateaus(S, runs)
    L += _keeps_up(S, d) + _learning(S, runs, d) + _rounds(S, runs) + _gap(S, runs, d)
    L += _theta(S, runs, d) + _gaits(S, d) + _traffic(S, d) + _budget(S, d) + _checks(d)
    L += ["## Files\n"] + FILES
    return "\n".join(L) + "\n"


# --- figures (each drawn from rows a CSV holds) --------------------------------------------

def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _curve(ax, c: list[dict], block: int, label: str, i: int) -> None:
    """The mean over the runs still running of their block means."""
    longest = max(len(r["com"]) for r in c)
    m = [np.mean([r["com"][k] for r in c if len(r["com"]) > k]) for k in range(longest)]
    ax.plot(np.arange(longest) * block + block, m, color=f"C{i}", lw=1.3,
            label=f"{label} (n={len(c)})")


def figures(out: Path, S, runs, d) -> None:
    plt = _plt()
    for n in S.sizes:
        fig, ax = plt.subplots(figsize=(7.5, 4.5))
        for i, s in enumerate(SCHEMES):
            if cell(runs, n, s):
                _curve(ax, cell(runs, n, s), S.block, s, i)
        ax.set_xlabel("episode")
        ax.set_ylabel(f"CoM displacement, {S.block}-episode mean (cells)")
        ax.set_title(f"{n} modules ({SIZES[n][0]}x{SIZES[n][1]}, T = {steps_for(*SIZES[n])}, "
                     f"alpha {d['alphas'][n]:g})", fontsize=10)
        ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(out / f"curves-n{n}.png", dpi=100)
        plt.close(fig)
    _finals_figure(plt, out, S, runs, d)
    _front_figure(plt, out, S, d)
    _rounds_figure(plt, out, S, runs)


def _finals_figure(plt, out, S, runs, d) -> None:
    fig, axes = plt.subplots(1, len(S.sizes), figsize=(3.2 * len(S.sizes), 3.8), squeeze=False)
    for ax, n in zip(axes[0], S.sizes):
        names = list(SCHEMES)
        sp = [Spread.of(finals(runs, n, s)) for s in names]
        ax.errorbar(range(len(names)), [s.mean for s in sp], yerr=[s.sd for s in sp],
                    fmt="o", capsize=3)
        ax.set_xticks(range(len(names)), names, rotation=60, ha="right", fontsize=7)
        ax.set_title(f"{n} modules, T = {steps_for(*SIZES[n])}, alpha {d['alphas'][n]:g}",
                     fontsize=8)
    axes[0][0].set_ylabel("final CoM displacement (mean ± SD)")
    fig.tight_layout()
    fig.savefig(out / "finals.png", dpi=100)
    plt.close(fig)


def _front_figure(plt, out, S, d) -> None:
    fig, axes = plt.subplots(1, len(S.budget_sizes), figsize=(5 * len(S.budget_sizes), 4),
                             squeeze=False)
    for ax, n in zip(axes[0], S.budget_sizes):
        pts = [r for r in d["budget"] if r["modules"] == n and r["coordination_bytes"]]
        for r in pts:
            ax.errorbar(r["coordination_bytes"], r["final_mean"], yerr=r["final_sd"],
                        fmt="o" if r["on_front"] else "x", capsize=2,
                        color="C3" if r["on_front"] else "C0")
            ax.annotate(r["arm"], (r["coordination_bytes"], r["final_mean"]), fontsize=6)
        front = sorted((r["coordination_bytes"], r["final_mean"]) for r in pts if r["on_front"])
        if front:
            ax.step(*zip(*front), where="post", color="C3", lw=0.8)
        ax.set_xscale("log")
        ax.set_xlabel("coordination bytes per episode (engine)")
        ax.set_ylabel("final (mean ± SD)")
        ax.set_title(f"{n} modules: learning against agreement bytes", fontsize=9)
    fig.tight_layout()
    fig.savefig(out / "budget-front.png", dpi=100)
    plt.close(fig)


def _rounds_figure(plt, out, S, runs) -> None:
    fig, axes = plt.subplots(1, len(S.sizes), figsize=(3.5 * len(S.sizes), 3.5), squeeze=False)
    lows = np.r_[0, ROUND_EDGES[:-1]]
    for ax, n in zip(axes[0], S.sizes):
        for i, s in enumerate(("agree-all-flood", "agree-all-na")):
            c = cell(runs, n, s)
            if c:
                h = sum(r["hist"] for r in c)
                ax.stairs(h / h.sum(), np.r_[lows, ROUND_EDGES[-1]] + 0.5, label=s,
                          color=f"C{i}")
        ax.set_xscale("log")
        ax.set_xlabel("rounds of an episode's agreement")
        ax.set_title(f"{n} modules", fontsize=9)
        ax.legend(fontsize=7)
    axes[0][0].set_ylabel("share of episodes")
    fig.tight_layout()
    fig.savefig(out / "rounds.png", dpi=100)
    plt.close(fig)
