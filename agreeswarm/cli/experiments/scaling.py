"""``swarm reproduce --profile scaling``: learning through agreement as the robot grows, and
what the agreement costs on the wire (the paper's Sect. 5 questions, and Fig. 4b's at more
sizes).

At N = 15, 20, 40 and 100 modules (``SIZES``), four schemes learn at Fig. 4's rates
(``SCHEMES``: centralized GAPS, DGAPS alone, and agree-all with flood and with
neighbour-average agreement). The report says, size by size, whether agree-all keeps up
with the central learner (an equivalence test on the final displacement against a margin
fixed before the runs, +-10% of centralized's final at that size, Holm-corrected over the
table; the learning time as a Kaplan-Meier median beside it), and what each scheme sends
per episode: the engine's
count of every message and byte a closed swarm sends for the first time (summary.json's
``traffic``, agreeswarm/engine/traffic.py), checked against real swarms (``swarm run``) at the
sizes the profile names, and what those bytes take on a module-to-module link.

The report is rendered from the per-run and per-arm rows (learning.csv, traffic.csv), so
``swarm reproduce --report-only`` renders it again from those committed files where the
run folders are not kept.
"""
from __future__ import annotations

import csv
import dataclasses
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from ...bus.transport import free_port
from ...rules.config import RunConfig
from ...files.outputs import provenance, write_json
from ...files.progress import fmt_time
from .stats import (BETTER, EQUIVALENT, INCONCLUSIVE, WORSE, Spread, judged, kaplan_meier,
                    p_text, tost_p, welch)
from .analysis import LEARNED_FRACTION, TESTS_PER_POLICY, ArmData, num, shared_level, sig
from .arms import Arm, Profile, fig4_schedule
from .report import md_table, plot, write_csv
from .sweep import plan

# N -> (start shape, T, alpha_start): 15 and 20 as Fig. 4a and 4b; 40 and 100 keep
# Fig. 4b's T and rate (MODEL.md gives no default for them)
SIZES = {15: ((5, 3), 50, 0.1), 20: ((5, 4), 100, 0.2), 40: ((8, 5), 100, 0.2),
         100: ((10, 10), 100, 0.2)}
SCHEMES = {"centralized": dict(condition="centralized"),
           "dgaps": dict(condition="dgaps"),
           "agree-all-flood": dict(condition="agree-all", agreement="flood"),
           "agree-all-na": dict(condition="agree-all", agreement="neighbour-average")}
AGREEING = ("agree-all-flood", "agree-all-na")
COMPARED = ("centralized",) + AGREEING  # the arms the old rule took the level from
MARGIN = 0.10  # equivalence: +-10% of centralized's mean final at that size, fixed before
# what the learners send each other beyond the world's step messages: agreement's rounds
# and relays, the central learner's counts, average-theta's thetas
COORDINATION = ("agree", "relay", "counts", "consensus")
LINKS = {"115.2 kbit/s": 115_200, "1 Mbit/s": 1_000_000}
SWARM_TIMEOUT = 1800.0  # s for one checking swarm run
# an arm is checked against a swarm only when an episode's traffic is below this: at 40 and
# 100 modules neighbour-average sends far more, hours through one host (docs/benchmarks.md,
# "neighbour-average's traffic")
SWARM_BYTES_MAX = 2e8


def _arms() -> dict[str, Arm]:
    arms = []
    for n, (shape, steps, alpha) in SIZES.items():
        for label, over in SCHEMES.items():
            arms.append(Arm(f"n{n}", label, label, dict(
                modules=n, shape=shape, steps=steps, **over, **fig4_schedule(alpha)), "fig4"))
    return {a.key: a for a in arms}


ARMS = _arms()


def key(n: int, scheme: str) -> str:
    return f"n{n}/{scheme}"


# --- traffic ---------------------------------------------------------------------------

def per_episode(traffic: dict, episodes: int) -> dict:
    """A summary's traffic (whole run) as messages and bytes per episode, by kind."""
    return {what: {k: v / episodes for k, v in traffic[what].items()}
            for what in ("messages", "bytes")}


def engine_traffic(out: Path, profile: Profile, seeds: int) -> dict[str, dict]:
    """Per arm: the engine's traffic per episode, the mean over its seeds."""
    runs: dict[str, list[dict]] = {}
    for t in plan(out, profile, seeds, ARMS):
        s = json.loads((t.final / "summary.json").read_text())
        runs.setdefault(t.arm.key, []).append(per_episode(s["traffic"], s["episodes"]))
    return {k: {what: {kind: float(np.mean([r[what].get(kind, 0.0) for r in rs]))
                       for kind in rs[0][what]} for what in ("messages", "bytes")}
            for k, rs in runs.items()}


def link_seconds(traffic: dict, modules: int, rate: float) -> float:
    """Seconds a module's link is busy with agreement per episode: the mean module's share
    of the agreement's bytes, sent one after the other at ``rate`` bits a second."""
    b = sum(traffic["bytes"].get(k, 0.0) for k in COORDINATION)
    return 8.0 * b / modules / rate


# --- the check against real swarms -----------------------------------------------------

def _toml(cfg: RunConfig) -> str:
    def value(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, (list, tuple)):
            return "[" + ", ".join(value(x) for x in v) + "]"
        return repr(v)
    return "".join(f"{k} = {value(v)}\n" for k, v in cfg.to_dict().items() if v is not None)


def _swarm_run(cfg: RunConfig, where: Path) -> dict:
    """``swarm run`` of ``cfg`` into ``where`` (its own process group, ended by its id on
    every outcome); its summary."""
    where.mkdir(parents=True, exist_ok=True)
    (where / "config.toml").write_text(_toml(cfg))
    # a port and a name of its own: a swarm of the user's (swarm run's default endpoint)
    # or another check may be running beside it
    cmd = [sys.executable, "-m", "agreeswarm.cli.run", "--config", str(where / "config.toml"),
           "--out", str(where / "swarm"), "--force", "--quiet",
           "--listen", f"tcp/127.0.0.1:{free_port()}", "--name", f"check{os.getpid()}"]
    with open(where / "swarm.log", "w") as log:
        p = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        try:
            rc = p.wait(timeout=SWARM_TIMEOUT)
        finally:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()
    if rc != 0:
        raise RuntimeError(f"swarm run in {where} ended with {rc}; see {where / 'swarm.log'}")
    return json.loads((where / "swarm" / "summary.json").read_text())


def swarm_check(out: Path, profile: Profile, T: dict[str, dict],
                progress: bool = True) -> dict[str, dict]:
    """Per arm checked: the swarm's first sends and the engine's count for the same
    episodes (seed 0); kept in ``out/swarm/`` and not run again. ``T``: the engine's
    traffic per episode of each arm (an arm above SWARM_BYTES_MAX is not checked)."""
    from ...engine.sim import simulate
    found = {}
    for n, episodes in profile.swarm_check:
        for scheme in SCHEMES:
            if sum(T[key(n, scheme)]["bytes"].values()) > SWARM_BYTES_MAX:
                continue
            where = out / "swarm" / f"n{n}" / scheme
            done = where / "check.json"
            if not done.exists():
                cfg = dataclasses.replace(ARMS[key(n, scheme)].config(profile, 0),
                                          episodes=episodes)
                t0 = time.perf_counter()
                if progress:
                    print(f"reproduce: checking the traffic of {n} modules, {scheme}, "
                          f"{episodes} episodes, against swarm run", file=sys.stderr)
                swarm = _swarm_run(cfg, where)
                engine = simulate(cfg, plot=False).summary
                # a missed deadline leaves a module where it was: another run than the
                # engine's (a starved host); the report says so beside the check
                write_json(done, {"episodes": episodes, "swarm": swarm["traffic"],
                                  "engine": engine["traffic"],
                                  "missed_actions": swarm.get("missed_actions", 0),
                                  "seconds": round(time.perf_counter() - t0, 1)})
            c = json.loads(done.read_text())
            found[key(n, scheme)] = c
    return found


def same_counts(c: dict) -> bool:
    """The engine's every kind equals the swarm's first sends, messages and bytes."""
    e, s = c["engine"], c["swarm"]
    return all(s["messages"].get(k) == v and s["bytes"].get(k) == e["bytes"][k]
               for k, v in e["messages"].items())


TRAFFIC_HEADER = ["modules", "condition", "scheme", "messages_engine", "bytes_engine",
                  "check_episodes", "messages_engine_checked", "bytes_engine_checked",
                  "messages_swarm", "bytes_swarm", "swarm_equals_engine", "missed_actions",
                  "other_bytes_swarm", "agreement_bytes_engine"] + [
    f"agreement_seconds_{name.split()[0].replace('.', '_')}" for name in LINKS]


def _checked(c: dict, side: str) -> tuple[float, float]:
    """Messages and bytes per episode of one side of a check, over the kinds the engine
    counts (the swarm's others are other_bytes_swarm)."""
    t, counted = per_episode(c[side], c["episodes"]), c["engine"]["messages"]
    return (sum(t["messages"].get(k, 0) for k in counted),
            sum(t["bytes"].get(k, 0) for k in counted))


def traffic_rows(T: dict[str, dict], checks: dict[str, dict]) -> list[dict]:
    """A row per size and scheme: the engine's traffic per episode over every seed's
    episodes, and, where a swarm checked it, both counts on the checking swarm's episodes."""
    rows = []
    for n in SIZES:
        for scheme, over in SCHEMES.items():
            t, c = T[key(n, scheme)], checks.get(key(n, scheme))
            row = [n, over["condition"], scheme, num(sum(t["messages"].values()), 1),
                   num(sum(t["bytes"].values()), 1)]
            if c:
                (me, be), (ms_, bs) = _checked(c, "engine"), _checked(c, "swarm")
                swarm = per_episode(c["swarm"], c["episodes"])
                row += [c["episodes"], num(me, 1), num(be, 1), num(ms_, 1), num(bs, 1),
                        same_counts(c), c.get("missed_actions", 0),
                        num(sum(v for k, v in swarm["bytes"].items()
                                                if k not in c["engine"]["messages"]), 1)]
            else:
                row += [None] * 8
            row += [num(sum(t["bytes"].get(kind, 0.0) for kind in COORDINATION), 1)]
            row += [num(link_seconds(t, n, r), 4) for r in LINKS.values()]
            rows.append(dict(zip(TRAFFIC_HEADER, row)))
    return rows


# --- learning --------------------------------------------------------------------------

LEARNING_HEADER = ["modules", "condition", "scheme", "seed", "final", "learning_time",
                   "reached", "level", "level_rule", "gaits"]
# how a size's learning-time threshold was chosen, as learning.csv's level_rule says
LEVEL_RULES = {
    "centralized": f"{LEARNED_FRACTION:.0%} of centralized's mean final at that size "
                   f"(centralized alone)",
    "lowest-compared": f"{LEARNED_FRACTION:.0%} of the lowest mean final among centralized "
                       f"and the agree-all schemes at that size (the rule when these runs "
                       f"were analysed; the curves to measure them against centralized's "
                       f"{LEARNED_FRACTION:.0%} are not committed)",
}


def centralized_level(finals) -> float:
    """The learning-time threshold of a size: a fraction of centralized's mean final only,
    so that no scheme's result moves the bar it is timed against (NaN: nothing learned)."""
    m = float(np.mean(finals))
    return LEARNED_FRACTION * m if m > 0 else math.nan


def learning_rows(D: dict[str, ArmData]) -> list[dict]:
    """A row per run: its final, and its time to the size's threshold or, when it never
    reached it, its budget with reached False (censored)."""
    rows = []
    for n in SIZES:
        level = centralized_level(D[key(n, "centralized")].finals)
        for scheme, over in SCHEMES.items():
            a = D[key(n, scheme)]
            times = a.times_to(level)
            for i, seed in enumerate(a.seeds):
                rows.append(dict(zip(LEARNING_HEADER, [
                    n, over["condition"], scheme, seed, num(a.finals[i]), num(times[i], 0),
                    bool(times[i] < a.episodes), num(level), "centralized",
                    int(TESTS_PER_POLICY - a.stuck[i])])))
    return rows


def _value(text: str):
    """A CSV cell as written by ``write_csv``: None, a bool, a number or the text."""
    if text in ("", "None"):
        return None
    if text in ("True", "False"):
        return text == "True"
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def read_rows(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return [{k: _value(v) for k, v in r.items()} for r in csv.DictReader(f)]


def upgrade_learning(rows: list[dict], budget: int) -> list[dict]:
    """learning.csv as written before it said which runs reached the threshold and which
    threshold: a time equal to the budget is a run that never reached it (censored), and
    the level is the rule of then (``shared_level`` of the compared schemes' finals)."""
    if rows and "reached" in rows[0]:
        return rows
    out = []
    for n in SIZES:
        mine = [r for r in rows if r["modules"] == n]
        level = shared_level([_Finals(np.array([r["final"] for r in mine if r["scheme"] == s]))
                              for s in COMPARED])
        for r in mine:
            t = r["learning_time"]
            out.append({**r, "reached": t is not None and t < budget, "level": num(level),
                        "level_rule": "lowest-compared", "gaits": r["gaits"]})
    return [{k: r.get(k) for k in LEARNING_HEADER} for r in out]


@dataclasses.dataclass
class _Finals:
    finals: np.ndarray


def upgrade_traffic(rows: list[dict], profile: Profile) -> list[dict]:
    """traffic.csv as written before it gave the engine's count on the checking swarm's
    episodes: where the check found them equal, kind by kind, they are the swarm's; the
    episodes are the profile's checks."""
    episodes = dict(profile.swarm_check)
    out = []
    for r in rows:
        r = dict(r)
        if "bytes_engine_checked" not in r:
            eq = r["swarm_equals_engine"] is True
            r["messages_engine_checked"] = r["messages_swarm"] if eq else None
            r["bytes_engine_checked"] = r["bytes_swarm"] if eq else None
            r["check_episodes"] = episodes.get(r["modules"]) if eq else None
        out.append({k: r.get(k) for k in TRAFFIC_HEADER})
    return out


# --- the verdicts ----------------------------------------------------------------------

def _cell(rows: list[dict], n: int, scheme: str) -> list[dict]:
    return [r for r in rows if r["modules"] == n and r["scheme"] == scheme]


def finals(rows: list[dict], n: int, scheme: str) -> np.ndarray:
    return np.array([r["final"] for r in _cell(rows, n, scheme)], dtype=float)


def survival(rows: list[dict], n: int, scheme: str):
    """Kaplan-Meier of a cell's learning times (censored where a run never reached)."""
    cell = [r for r in _cell(rows, n, scheme) if r["learning_time"] is not None]
    return kaplan_meier([r["learning_time"] for r in cell], [r["reached"] for r in cell])


def keeps_up(rows: list[dict]) -> dict[tuple[int, str], object]:
    """Per size and agree-all scheme: its final against centralized's, judged by the
    equivalence rule (stats.Comparison) with a margin of MARGIN times centralized's mean
    final, the table's TOST and Welch p-values (two per row) Holm-corrected together."""
    tests = {}
    for n in SIZES:
        c = finals(rows, n, "centralized")
        for s in AGREEING:
            tests[n, s] = (welch(finals(rows, n, s), c), MARGIN * abs(float(np.mean(c))))
    return judged(tests)


VERDICT_WORDS = {EQUIVALENT: "keeps up (equivalent)", BETTER: "better",
                 WORSE: "falls behind (worse)", INCONCLUSIVE: "inconclusive"}


def _median_text(km, budget: int) -> str:
    if km.n == 0:
        return "not measured"
    med, lo, hi = km.median()

    def at(v):
        return f"> {budget:,}" if not math.isfinite(v) else f"{v:,.0f}"
    return f"{at(med)} [{at(lo)}, {at(hi)}] ({km.events} of {km.n} reached)"


def _verdict_row(rows, n, s, c, budget) -> list:
    w = c.welch
    lo, hi = w.ci()
    ref = float(np.mean(finals(rows, n, "centralized")))
    return [n, s, format(Spread.of(finals(rows, n, s)), ".2f"),
            format(Spread.of(finals(rows, n, "centralized")), ".2f"),
            f"{w.diff:+.2f} [{lo:+.2f}, {hi:+.2f}]" + (f" ({w.diff / ref:+.0%})" if ref else ""),
            f"± {c.margin:.2f}", f"{p_text(tost_p(w, c.margin))} ({p_text(c.p_equivalence)})",
            f"{p_text(w.p)} ({p_text(c.p_difference)})", f"**{VERDICT_WORDS[c.verdict]}**",
            _median_text(survival(rows, n, s), budget),
            _median_text(survival(rows, n, "centralized"), budget)]


# --- the report ------------------------------------------------------------------------

def write(out: Path, profile: Profile, seeds: int, D: dict[str, ArmData], timing: dict,
          progress: bool = True) -> dict:
    """From the runs: learning.csv, traffic.csv, the curves, and the report (``render``)."""
    T = engine_traffic(out, profile, seeds)
    checks = swarm_check(out, profile, T, progress)
    for n, ((w, h), steps, _) in SIZES.items():
        plot(out / f"curves-n{n}.png", f"{n} modules ({w}x{h}, T = {steps})",
             [D[key(n, s)] for s in SCHEMES])
    meta = {"runs_provenance": provenance(), "run_wall_seconds": sum(a.wall for a in D.values()),
            "from": "runs"}
    return render(out, profile, seeds, learning_rows(D), traffic_rows(T, checks), meta, timing)


def write_from_csv(out: Path, profile: Profile, seeds: int, timing: dict) -> dict:
    """From the committed learning.csv, traffic.csv and headline.json alone (no run
    folders): the report again, with today's statistics; the curves' figures are kept."""
    old = json.loads((out / "headline.json").read_text())
    rows = upgrade_learning(read_rows(out / "learning.csv"), profile.fig4_episodes)
    trows = upgrade_traffic(read_rows(out / "traffic.csv"), profile)
    meta = {"runs_provenance": old.get("runs_provenance", old["provenance"]),
            "run_wall_seconds": old.get("timing", {}).get("run_wall_seconds"),
            "from": "csv"}
    return render(out, profile, seeds, rows, trows, meta, timing)


def render(out: Path, profile: Profile, seeds: int, rows: list[dict], trows: list[dict],
           meta: dict, timing: dict) -> dict:
    """learning.csv, traffic.csv, headline.json, report.md, finals.png and traffic.png."""
    write_csv(out / "learning.csv", LEARNING_HEADER, [[r[k] for k in LEARNING_HEADER]
                                                      for r in rows])
    write_csv(out / "traffic.csv", TRAFFIC_HEADER, [[r[k] for k in TRAFFIC_HEADER]
                                                    for r in trows])
    verdicts = keeps_up(rows)
    _finals_plot(out / "finals.png", rows)
    _traffic_plot(out / "traffic.png", trows)
    timing = {**timing, "run_wall_seconds": meta["run_wall_seconds"]}
    h = {"profile": profile.name, "seeds": seeds, "sizes": SIZES, "timing": timing,
         "margin": MARGIN, "correction": "Holm",
         "verdicts": {str(n): {s: _verdict_json(rows, n, s, c, profile.fig4_episodes)
                               for (m, s), c in verdicts.items() if m == n} for n in SIZES},
         "traffic": trows, "runs_provenance": meta["runs_provenance"],
         "provenance": provenance()}
    write_json(out / "headline.json", h)
    (out / "report.md").write_text(markdown(profile, seeds, rows, verdicts, trows, meta,
                                            timing, h))
    return h


def _verdict_json(rows, n, s, c, budget) -> dict:
    w = c.welch
    med = {x: dict(zip(("median", "low", "high"), map(num, survival(rows, n, x).median())))
           for x in (s, "centralized")}
    return {"verdict": c.verdict, "words": VERDICT_WORDS[c.verdict], "difference": num(w.diff),
            "ci95": [num(v) for v in w.ci()], "ci90": [num(v) for v in w.ci(0.90)],
            "margin": num(c.margin), "p_tost": sig(tost_p(w, c.margin)),
            "p_tost_holm": sig(c.p_equivalence), "p_welch": sig(w.p),
            "p_welch_holm": sig(c.p_difference), "df": num(w.df, 2),
            "learning_time_median": med, "budget": budget}


def _finals_plot(path: Path, rows: list[dict]) -> None:
    def draw(ax, scheme, xs):
        f = [Spread.of(finals(rows, n, scheme)) for n in xs]
        # no line between sizes: T and alpha differ between 15 and the others
        ax.errorbar(xs, [s.mean for s in f], yerr=[s.sd for s in f], fmt="o", capsize=3,
                    label=scheme)
    _by_size(path, "Final displacement as the robot grows (T = 50 at 15 modules, 100 above)",
             "final CoM displacement (mean ± SD over seeds)", draw, log=False)


def _traffic_plot(path: Path, trows: list[dict]) -> None:
    def draw(ax, scheme, xs):
        ax.plot(xs, [next(r["bytes_engine"] for r in trows if r["modules"] == n
                          and r["scheme"] == scheme) for n in xs], marker="o", label=scheme)
    _by_size(path, "What a closed swarm sends per episode",
             "bytes per episode, every process (engine's count)", draw, log=True)
def _by_size(path: Path, title: str, ylabel: str, draw, log: bool) -> None:
    """A figure of one line per scheme against N (``draw(ax, scheme, sizes)``)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6.5, 4))
    xs = list(SIZES)
    for scheme in SCHEMES:
        draw(ax, scheme, xs)
    ax.set_xscale("log")
    if log:
        ax.set_yscale("log")
    ax.set_xticks(xs, [str(n) for n in xs])
    ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    ax.set_xlabel("modules N")
    ax.set_ylabel(ylabel)
    ax.legend(fontsize=8)
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _title(profile, seeds, meta, timing, h) -> list[str]:
    sizes = ", ".join(f"{n} ({s[0]}x{s[1]}, T = {t}, alpha {a} -> {a / 10:g})"
                      for n, (s, t, a) in SIZES.items())
    runs_at, now = meta["runs_provenance"]["git_commit"], h["provenance"]["git_commit"]
    wall = meta["run_wall_seconds"]
    made = (f"the runs took {fmt_time(wall)} of one process each (their wall times summed)"
            if wall else "the runs' wall time is not in the committed files")
    how = (f"this invocation, its runs and analysis, {fmt_time(timing['total_seconds'])} on "
           f"{timing['jobs']} processes ({timing['ran']} runs made, {timing['skipped']} kept)"
           if meta["from"] == "runs" else
           "this report was rendered again from the committed `learning.csv` and "
           "`traffic.csv` (`swarm reproduce --report-only`; the run folders are not "
           "committed, so the curves' figures are the runs' own)")
    return ["# Scaling: agreement as the robot grows, and what it costs on the wire\n",
            f"`swarm reproduce --profile {profile.name}`: {seeds} seeds per scheme and size, "
            f"{profile.fig4_episodes:,} episodes each at Fig. 4's schedule (alpha to a tenth "
            f"and beta 1 -> 3 over 1,500 episodes, alpha_scale 1). Sizes: {sizes}. Runs "
            f"made with agreeswarm {meta['runs_provenance']['version']} at commit "
            f"`{runs_at}`; statistics by commit `{now}`, {time.strftime('%Y-%m-%d %H:%M')}; "
            f"{made}; {how}.\n"]


def _keeps_up_section(profile, rows, verdicts) -> list[str]:
    budget = profile.fig4_episodes
    return [
        "## Does agree-all keep up with central GAPS?\n",
        f"Each agree-all scheme against centralized at the same size, on the final "
        f"displacement (the mean of a run's last 10% of episodes; cells). The margin, fixed "
        f"before the runs, is ±{MARGIN:.0%} of centralized's mean final at that size. "
        f"*keeps up (equivalent)*: the equivalence test (two one-sided Welch tests, TOST) "
        f"has p < 0.05 after the correction (for one test: the 90% CI of the difference "
        f"inside ±margin); *better* / *falls behind (worse)*: not equivalent, and the "
        f"two-sided Welch test has p < 0.05 after the correction, with the difference above "
        f"/ below 0 (for one test: the 95% CI entirely above / below 0); *inconclusive* "
        f"otherwise: no significant difference is not taken for equivalence. Correction: "
        f"**Holm** over this table's {2 * len(verdicts)} p-values (a TOST and a Welch p per "
        f"row), shown in parentheses beside the raw ones. The CIs shown are the raw 95% "
        f"Welch CIs (Welch-Satterthwaite df). Learning time is not part of the verdict: "
        f"its Kaplan-Meier medians are beside it (see below).\n",
        md_table(["modules", "scheme", "agree-all final, mean ± SD (n)",
                  "centralized final, mean ± SD (n)", "difference [95% CI] (of centralized)",
                  "margin", "TOST p (Holm)", "Welch p (Holm)", "verdict",
                  "learning time, agree-all: median [95% CI]",
                  "centralized: median [95% CI]"],
                 [_verdict_row(rows, n, s, c, budget) for (n, s), c in verdicts.items()])]


def _learning_section(profile, rows) -> list[str]:
    budget = profile.fig4_episodes
    levels = {n: _cell(rows, n, "centralized")[0] for n in SIZES}
    rules = {r["level_rule"] for r in levels.values()}
    own = [n for n in SIZES if levels[n]["level"] is not None and math.isclose(
        levels[n]["level"], num(centralized_level(finals(rows, n, "centralized"))) or math.nan,
        abs_tol=1e-3)]
    return [
        "\n## Learning at each size\n",
        f"Learning time: the first episode whose 100-episode mean reaches the size's "
        f"threshold, {'; '.join(LEVEL_RULES[r] for r in sorted(rules))}"
        + ("" if rules == {"centralized"} else
           f"; at {', '.join(map(str, own)) or 'no size'} modules that is centralized's own "
           f"{LEARNED_FRACTION:.0%}") + ". A run that never "
        f"reaches it within its {budget:,} episodes is censored at {budget:,}, not averaged "
        f"in: the median is Kaplan-Meier's, with a 95% Brookmeyer-Crowley CI from "
        f"Greenwood's variance on the log-log scale ('> {budget:,}': not reached within the "
        f"budget). Thresholds: " + ", ".join(
            ("none (nothing learned)" if levels[n]["level"] is None else
             f"{levels[n]['level']:.3f}") + f" at {n} modules" for n in SIZES) + ".\n",
        md_table(["modules", "scheme", "final, mean ± SD (n)",
                  "learning time: median [95% CI] (runs reaching the threshold)",
                  "gaits of 10 tests, mean ± SD (n)"],
                 [[n, s, format(Spread.of(finals(rows, n, s)), ".2f"),
                   _median_text(survival(rows, n, s), budget),
                   format(Spread.of([r["gaits"] for r in _cell(rows, n, s)]), ".1f")]
                  for n in SIZES for s in SCHEMES]),
        "\n![final displacement by size](finals.png)\n",
        "Each point is a size's mean ± SD over its seeds; the sizes are not joined, since T "
        "and alpha differ between 15 modules and the others.\n"]


def markdown(profile, seeds, rows, verdicts, trows, meta, timing, h) -> str:
    L = _title(profile, seeds, meta, timing, h)
    L += _keeps_up_section(profile, rows, verdicts)
    L += _learning_section(profile, rows)
    L += [f"![{n} modules](curves-n{n}.png)" for n in SIZES]
    L += ["\nThe curves: the mean over seeds of the 100-episode smoothed displacement, with a "
          "band of ± one standard error of that mean (SE = SD / sqrt(n))."]
    L += _traffic_section(trows)
    L += ["\n## Files\n",
          "- `learning.csv`: a row per run (modules, condition, scheme, seed, final, "
          "learning_time, reached: whether it reached the threshold (False: censored at the "
          "budget), level and level_rule: the threshold and how it was chosen, gaits of its "
          "10 test episodes).",
          "- `traffic.csv`: a row per size and scheme: the engine's messages and bytes per "
          "episode over every seed's episodes; for the sizes checked, the checking swarm's "
          "episodes, the engine's count on them and the swarm's, whether they are equal kind "
          "by kind; the agreement's bytes and its seconds per episode on each link.",
          "- `headline.json`: the verdicts with their CIs and p-values, and the traffic; "
          "`runs/n<N>/<scheme>/seed<k>/` (not committed): each run as `swarm sim` writes it; "
          "`swarm/n<N>/<scheme>/`: the checking swarms."]
    return "\n".join(L) + "\n"


def _missed(row: dict) -> str:
    n = row.get("missed_actions") or 0
    return f" ({n} actions missed their deadline: not the engine's run)" if n else ""


def _traffic_section(trows) -> list[str]:
    def n0(v):
        return "-" if v is None else f"{v:,.0f}"
    checked = sorted({(r["modules"], r["check_episodes"]) for r in trows if r["check_episodes"]})
    return [
        "\n## What agreement costs on the wire\n",
        "Per episode, every process of a closed swarm together, first sends only (resends "
        "depend on the network). *Engine, all episodes*: the engine's count "
        "(agreeswarm/engine/traffic.py, exact by construction of the protocol), the mean over every "
        "seed's episodes. The checking swarms are `swarm run` of seed 0 for its first few "
        "episodes (" + ", ".join(f"{e} at {n} modules" for n, e in checked) + "): *engine, "
        "check episodes* is the engine's count on those same episodes and *swarm* what the "
        "swarm's processes counted on them, both per episode, over the kinds the engine "
        "counts (what it does not count, the hellos, pings and the policies sent at the end, "
        "is `other_bytes_swarm` in traffic.csv). *swarm = engine* compares those two, kind "
        "by kind, messages and bytes; it does not compare them with the all-episodes "
        "columns, which average other episodes. Neighbour-average is checked only where an "
        f"episode sends less than {SWARM_BYTES_MAX / 1e6:.0f} MB. The link time is the "
        "agreement's bytes (agree, relay, counts) a mean module sends, one message after the "
        "other at the link's rate: a lower bound on a robot whose module sends on one serial "
        "port (framing and the step's own messages aside).\n",
        md_table(["modules", "scheme", "engine, all episodes: messages", "bytes",
                  "engine, check episodes: messages", "bytes", "swarm: messages", "bytes",
                  "swarm = engine", "agreement bytes (engine, all episodes)"]
                 + [f"s on {name}" for name in LINKS],
                 [[r["modules"], r["scheme"], n0(r["messages_engine"]), n0(r["bytes_engine"]),
                   n0(r["messages_engine_checked"]), n0(r["bytes_engine_checked"]),
                   n0(r["messages_swarm"]), n0(r["bytes_swarm"]),
                   "-" if r["swarm_equals_engine"] is None else
                   ("yes" if r["swarm_equals_engine"] else "no") + _missed(r),
                   n0(r["agreement_bytes_engine"])]
                  + [f"{r[k]:.3g}" for k in TRAFFIC_HEADER[-len(LINKS):]] for r in trows]),
        "\n![bytes per episode](traffic.png)\n"]
