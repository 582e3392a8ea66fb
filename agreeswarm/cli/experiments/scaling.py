"""``swarm reproduce --profile scaling``: learning through agreement as the robot grows, and
what the agreement costs on the wire (the paper's Sect. 5 questions, and Fig. 4b's at more
sizes).

At N = 15, 20, 40 and 100 modules (``SIZES``), four schemes learn at Fig. 4's rates
(``SCHEMES``: centralized GAPS, DGAPS alone, and agree-all with flood and with
neighbour-average agreement). The report says, size by size, whether agree-all keeps up
with the central learner (Welch tests on the final displacement and the learning time, as
the paper profile judges Fig. 4a), and what each scheme sends per episode: the engine's
count of every message and byte a closed swarm sends for the first time (summary.json's
``traffic``, agreeswarm/engine/traffic.py), checked against real swarms (``swarm run``) at the
sizes the profile names, and what those bytes take on a module-to-module link.
"""
from __future__ import annotations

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

from ...rules.config import RunConfig
from ...files.outputs import provenance, write_json
from ...files.progress import fmt_time
from .analysis import TESTS_PER_POLICY, ArmData, learning_times, num
from .arms import Arm, Profile, fig4_schedule
from .report import md_table, plot, write_csv
from .sweep import plan
from .verdicts import REPRODUCED, ms, p_text, same

# N -> (start shape, T, alpha_start): 15 and 20 as Fig. 4a and 4b; 40 and 100 keep
# Fig. 4b's T and rate (MODEL.md gives no default for them)
SIZES = {15: ((5, 3), 50, 0.1), 20: ((5, 4), 100, 0.2), 40: ((8, 5), 100, 0.2),
         100: ((10, 10), 100, 0.2)}
SCHEMES = {"centralized": dict(condition="centralized"),
           "dgaps": dict(condition="dgaps"),
           "agree-all-flood": dict(condition="agree-all", agreement="flood"),
           "agree-all-na": dict(condition="agree-all", agreement="neighbour-average")}
AGREEING = ("agree-all-flood", "agree-all-na")
COMPARED = ("centralized",) + AGREEING  # the arms whose learning times share a level
AGREEMENT_KINDS = ("agree", "relay", "counts")  # what agreement (or the centre) sends
LINKS = {"115.2 kbit/s": 115_200, "1 Mbit/s": 1_000_000}
SWARM_TIMEOUT = 1800.0  # s for one checking swarm run
# an arm is checked against a swarm only when an episode's traffic is below this: at 40 and
# 100 modules neighbour-average sends 1.7 and 6.3 GB an episode, hours through one host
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
    b = sum(traffic["bytes"].get(k, 0.0) for k in AGREEMENT_KINDS)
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
    cmd = [sys.executable, "-m", "agreeswarm.cli.run", "--config", str(where / "config.toml"),
           "--out", str(where / "swarm"), "--force", "--quiet"]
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


def traffic_rows(T: dict[str, dict], checks: dict[str, dict]) -> list[list]:
    rows = []
    for n in SIZES:
        for scheme, over in SCHEMES.items():
            k = key(n, scheme)
            t = T[k]
            row = [n, over["condition"], scheme, num(sum(t["messages"].values()), 1),
                   num(sum(t["bytes"].values()), 1)]
            c = checks.get(k)
            if c:  # the kinds the engine counts (the swarm's others: other_bytes_swarm)
                s = per_episode(c["swarm"], c["episodes"])
                counted = c["engine"]["messages"]
                row += [num(sum(s["messages"].get(kind, 0) for kind in counted), 1),
                        num(sum(s["bytes"].get(kind, 0) for kind in counted), 1),
                        same_counts(c),
                        num(sum(v for kind, v in s["bytes"].items() if kind not in counted), 1)]
            else:
                row += [None, None, None, None]
            row += [num(sum(t["bytes"].get(kind, 0.0) for kind in AGREEMENT_KINDS), 1)]
            row += [num(link_seconds(t, n, r), 4) for r in LINKS.values()]
            rows.append(row)
    return rows


TRAFFIC_HEADER = ["modules", "condition", "scheme", "messages_engine", "bytes_engine",
                  "messages_swarm", "bytes_swarm", "swarm_equals_engine", "other_bytes_swarm",
                  "agreement_bytes_engine"] + [
    f"agreement_seconds_{name.split()[0].replace('.', '_')}" for name in LINKS]


# --- learning --------------------------------------------------------------------------

def learning_rows(D: dict[str, ArmData]) -> list[list]:
    rows = []
    for n in SIZES:
        lt = learning_times(D, [key(n, s) for s in COMPARED])
        for scheme, over in SCHEMES.items():
            a = D[key(n, scheme)]
            times = lt.get(key(n, scheme), np.full(len(a.seeds), math.nan))
            for i, seed in enumerate(a.seeds):
                rows.append([n, over["condition"], scheme, seed, num(a.finals[i]),
                             num(times[i], 0), int(TESTS_PER_POLICY - a.stuck[i])])
    return rows


def keeps_up(D: dict[str, ArmData], n: int, scheme: str) -> tuple[str, str]:
    """Does ``scheme`` learn as well and as fast as centralized GAPS at ``n`` modules?"""
    fa, fc = D[key(n, scheme)].finals, D[key(n, "centralized")].finals
    la, lc = (learning_times(D, [key(n, s) for s in COMPARED])[key(n, x)]
              for x in (scheme, "centralized"))
    (vf, wf), (vl, wl) = same(fa, fc), same(la, lc)
    if not np.isfinite(la).all():
        return "n/a (nothing learned: a final at or below 0)", \
            f"final {ms(fa)} vs {ms(fc)} (p = {p_text(wf)})"
    higher = "above" if np.mean(fa) > np.mean(fc) else "below"
    text = (f"final {ms(fa)} vs {ms(fc)} ({higher}; p = {p_text(wf)}); learning time "
            f"{ms(la, 0)} vs {ms(lc, 0)} episodes (p = {p_text(wl)})")
    if vf == vl == REPRODUCED:
        return "keeps up", text
    if np.mean(fa) >= np.mean(fc) and (vl == REPRODUCED or np.mean(la) <= np.mean(lc)):
        return "keeps up (better)", text
    return "falls behind", text


# --- the report ------------------------------------------------------------------------

def write(out: Path, profile: Profile, seeds: int, D: dict[str, ArmData], timing: dict,
          progress: bool = True) -> dict:
    """learning.csv, traffic.csv, headline.json, report.md and its figures."""
    T = engine_traffic(out, profile, seeds)
    checks = swarm_check(out, profile, T, progress)
    lrows, trows = learning_rows(D), traffic_rows(T, checks)
    write_csv(out / "learning.csv", ["modules", "condition", "scheme", "seed", "final",
                                     "learning_time", "gaits"], lrows)
    write_csv(out / "traffic.csv", TRAFFIC_HEADER, trows)
    verdicts = {n: {s: keeps_up(D, n, s) for s in AGREEING} for n in SIZES}
    for n, ((w, h), steps, _) in SIZES.items():
        plot(out / f"curves-n{n}.png", f"{n} modules ({w}x{h}, T = {steps})",
             [D[key(n, s)] for s in SCHEMES])
    _finals_plot(out / "finals.png", D)
    _traffic_plot(out / "traffic.png", T)
    h = {"profile": profile.name, "seeds": seeds, "sizes": SIZES, "timing": timing,
         "verdicts": {str(n): {s: {"verdict": v, "evidence": e} for s, (v, e) in vs.items()}
                      for n, vs in verdicts.items()},
         "traffic": [dict(zip(TRAFFIC_HEADER, r)) for r in trows],
         "provenance": provenance()}
    write_json(out / "headline.json", h)
    (out / "report.md").write_text(markdown(profile, seeds, D, verdicts, trows, checks,
                                            timing, h))
    return h


def _finals_plot(path: Path, D: dict[str, ArmData]) -> None:
    def draw(ax, scheme, xs):
        f = [D[key(n, scheme)].finals for n in xs]
        se = [float(np.std(v, ddof=1) / math.sqrt(len(v))) if len(v) > 1 else 0.0 for v in f]
        ax.errorbar(xs, [float(np.mean(v)) for v in f], yerr=se, marker="o", capsize=3,
                    label=scheme)
    _by_size(path, "Final displacement as the robot grows",
             "final CoM displacement (± s.e.)", draw, log=False)


def _traffic_plot(path: Path, T: dict[str, dict]) -> None:
    def draw(ax, scheme, xs):
        ax.plot(xs, [sum(T[key(n, scheme)]["bytes"].values()) for n in xs], marker="o",
                label=scheme)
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


def markdown(profile, seeds, D, verdicts, trows, checks, timing, h) -> str:
    sizes = ", ".join(f"{n} ({s[0]}x{s[1]}, T = {t}, alpha {a} -> {a / 10:g})"
                      for n, (s, t, a) in SIZES.items())
    L = ["# Scaling: agreement as the robot grows, and what it costs on the wire\n",
         f"`swarm reproduce --profile {profile.name}`: {seeds} seeds per scheme and size, "
         f"{profile.fig4_episodes:,} episodes each at Fig. 4's schedule (alpha to a tenth "
         f"and beta 1 -> 3 over 1,500 episodes, alpha_scale 1). Sizes: {sizes}. Code: "
         f"agreeswarm {h['provenance']['version']}, commit "
         f"`{h['provenance']['git_commit']}`; {time.strftime('%Y-%m-%d %H:%M')}"
         + f"; the runs took {fmt_time(sum(a.wall for a in D.values()))} of one process "
         f"each (their wall times summed); this invocation, its runs and analysis, "
         f"{fmt_time(timing['total_seconds'])}"
         f" on {timing['jobs']} processes ({timing['ran']} runs made, {timing['skipped']} "
         f"kept).\n",
         "## Does agree-all keep up with central GAPS?\n",
         "Each agree-all scheme against centralized at the same size: Welch tests on the "
         "final displacement (mean of the last 10% of episodes) and on the learning time "
         "(the first episode whose 100-episode mean reaches 80% of the lowest final among "
         "centralized and the agree-all schemes at that size). *Keeps up*: no significant "
         "difference (p >= 0.05) in either, or agree-all at least as good in both.\n",
         md_table(["modules", "scheme", "verdict", "evidence"],
                  [[n, s, v, e] for n, vs in verdicts.items() for s, (v, e) in vs.items()]),
         "\n## Learning at each size\n",
         md_table(["modules", "scheme", "final", "learning time", "gaits of 10 tests"],
                  [[n, s, ms(D[key(n, s)].finals),
                    ms(learning_times(D, [key(n, c) for c in COMPARED])[key(n, s)], 0)
                    if s in COMPARED else "-",
                    f"{TESTS_PER_POLICY - float(np.mean(D[key(n, s)].stuck)):.1f}"]
                   for n in SIZES for s in SCHEMES]),
         "\n![final displacement by size](finals.png)\n"]
    L += [f"![{n} modules](curves-n{n}.png)" for n in SIZES]
    L += _traffic_section(trows, checks)
    L += ["\n## Files\n",
          "- `learning.csv`: a row per run (modules, condition, scheme, seed, final, "
          "learning_time, gaits of its 10 test episodes).",
          "- `traffic.csv`: a row per size and scheme: the engine's messages and bytes per "
          "episode (the mean over seeds), the checking swarm's, whether they are equal, "
          "the agreement's bytes and its seconds per episode on each link.",
          "- `headline.json`: the verdicts and the traffic; `runs/n<N>/<scheme>/seed<k>/`: "
          "each run as `swarm sim` writes it; `swarm/n<N>/<scheme>/`: the checking swarms."]
    return "\n".join(L) + "\n"


def _missed(check: dict | None) -> str:
    n = (check or {}).get("missed_actions", 0)
    return f" ({n} actions missed their deadline: not the engine's run)" if n else ""


def _traffic_section(trows, checks) -> list[str]:
    L = ["\n## What agreement costs on the wire\n",
         "Per episode, every process of a closed swarm together, first sends only (resends "
         "depend on the network): the engine's count (agreeswarm/engine/traffic.py, exact by "
         "construction of the protocol; the mean over the seeds' runs). The checking "
         "swarms are `swarm run` of seed 0 for a few episodes"
         + (" (" + ", ".join(f"{c['episodes']} episodes at {k.split('/')[0][1:]} modules"
                             for k, c in checks.items() if k.endswith("/dgaps")) + ")"
            if checks else "") + ": *equal* means every kind the engine counts, "
         "messages and bytes, equals what the swarm's processes counted for the same "
         "episodes (the swarm's columns: those kinds, per episode of its few; what the "
         "engine does not count, the hellos, pings and the policies sent at the end, is "
         "`other_bytes_swarm` in traffic.csv). Neighbour-average is checked only where an "
         f"episode sends less than {SWARM_BYTES_MAX / 1e6:.0f} MB. The link time is "
         "the agreement's bytes (agree, relay, counts) a mean module sends, one message "
         "after the other at the link's rate: a lower bound on a robot whose module sends "
         "on one serial port (framing and the step's own messages aside).\n",
         md_table(["modules", "scheme", "messages", "bytes", "swarm: messages", "bytes",
                   "equal", "agreement bytes"] + [f"s on {name}" for name in LINKS],
                  [[r[0], r[2], f"{r[3]:,.0f}", f"{r[4]:,.0f}",
                    "-" if r[5] is None else f"{r[5]:,.0f}",
                    "-" if r[6] is None else f"{r[6]:,.0f}",
                    "-" if r[7] is None else ("yes" if r[7] else "no")
                    + _missed(checks.get(key(r[0], r[2]))),
                    f"{r[9]:,.0f}"] + [f"{x:.3g}" for x in r[10:]] for r in trows]),
         "\n![bytes per episode](traffic.png)\n"]
    return L
