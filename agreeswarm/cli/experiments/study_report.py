"""The study's numbers: each run read back (``read_run``), the rows every table and CSV of
docs/results/study/ shows, and the verdicts. The text and figures: study_text.py.

Every number is recomputable from the committed CSVs: a run's final is the mean of its last
``final_blocks`` points of curves.csv; its learning time the end of its first point at or
above the size's threshold; the verdicts Welch and TOST on the finals of runs.csv.
"""
from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from ...files.outputs import read_curve, write_json
from ...rules.conditions import condition
from .analysis import LEARNED_FRACTION, TESTS_PER_POLICY, num, sig
from .cluster import pool
from .report import write_csv
from .scaling import (COORDINATION, LINKS, MARGIN, _checked, _swarm_run, per_episode,
                      same_counts)
from .stats import Spread, judged, kaplan_meier, tost_p, welch
from .study import (COMPARED, HEADLINE, UNCAPPED, Setup, budget_label, final_of,
                    schemes_at)

ROUND_EDGES = np.unique(np.round(np.geomspace(1, 2 * UNCAPPED, 31))).astype(int)
SWARM_BYTES_MAX = 2e8  # as the scaling study: a check above this takes hours on one host


# --- a run, read back ------------------------------------------------------------------

def read_run(path: str, block: int, tests: int = TESTS_PER_POLICY) -> dict:
    """Worker: a finished run's curve in blocks of ``block`` episodes (CoM mean, rounds
    mean and max, episodes stopped by the round cap), its rounds' histogram, its traffic
    per episode, its plateau test, and its learned policies' test episodes (``swarm eval``:
    a gait or stuck, each of ``tests``)."""
    d = Path(path)
    curve = read_curve(d / "curve.csv")
    cfg = json.loads((d / "config.json").read_text())
    summary = json.loads((d / "summary.json").read_text())
    com, rounds = curve["com_displacement"], curve["agreement_rounds"].astype(int)
    n = len(com) // block * block
    capped = _rounds_capped(cfg)
    hits = rounds >= cfg["agree_max_rounds"] if capped else np.zeros(len(rounds), bool)
    plateau = d / "plateau.json"
    return {"episodes": len(com), "config": cfg, "com": com[:n].reshape(-1, block).mean(1),
            "rounds_mean": rounds[:n].reshape(-1, block).mean(1),
            "rounds_max": rounds[:n].reshape(-1, block).max(1),
            "cap_hits": hits[:n].reshape(-1, block).sum(1),
            "hist": np.histogram(rounds, bins=np.r_[0, ROUND_EDGES])[0],
            "rounds": {"mean": float(rounds.mean()), "p50": float(np.percentile(rounds, 50)),
                       "p95": float(np.percentile(rounds, 95)), "max": int(rounds.max()),
                       "cap_hits": int(hits.sum()) if capped else None},
            "traffic": _per_episode(summary["traffic"], len(com)),
            "plateau": json.loads(plateau.read_text()) if plateau.exists() else None,
            "eval": eval_of(d, tests), "wall": summary.get("wall_time_s", 0.0)}


def eval_of(d: Path, tests: int) -> dict:
    """The run's test episodes (its eval.json, made once: the test streams are fixed), as
    the paper's Table 1 counts a policy stuck or a gait."""
    from ...engine.evaluate import evaluate_run
    f = d / "eval.json"
    if f.exists():
        ev = json.loads(f.read_text())
        if ev.get("tests") == tests:
            return ev
    ev = evaluate_run(d, tests=tests)
    write_json(f, ev)
    return ev


def _rounds_capped(cfg: dict) -> bool:
    """Whether the run's end agreement is rounds to convergence, which the cap can stop."""
    from ...rules.conditions import condition
    from ...rules.schemes import scheme
    return condition(cfg["condition"]).agrees_at_end and \
        scheme(cfg["agreement"]).family == "rounds"


def _per_episode(traffic: dict, episodes: int) -> dict:
    """Messages, bytes, coordination bytes, and coordination bytes with float32 rows, per
    episode."""
    t = per_episode(traffic, episodes)
    coord = sum(t["bytes"].get(k, 0.0) for k in COORDINATION)
    agree32 = traffic.get("compressed_bytes", {}).get("agree")
    short = coord - t["bytes"].get("agree", 0.0) + agree32 / episodes \
        if agree32 is not None else coord
    return {"messages": sum(t["messages"].values()), "bytes": sum(t["bytes"].values()),
            "coordination": coord, "compressed": short, "by_kind": t["bytes"]}


def read_all(tasks, S: Setup, jobs: int) -> list[dict]:
    with pool(jobs) as p:
        got = list(p.map(read_run, [str(t.final) for t in tasks], [S.block] * len(tasks)))
    for t, r in zip(tasks, got):
        r.update(modules=t.cfg.modules, scheme=t.arm.label, seed=t.seed, cap=t.cfg.episodes,
                 final=final_of(np.repeat(r["com"], S.block), S))
    return got


# --- learning: thresholds, times, cells ----------------------------------------------------

def levels(runs: list[dict]) -> dict[int, float]:
    """Each size's learning-time threshold: a fraction of centralized's mean final alone."""
    out = {}
    for n in dict.fromkeys(r["modules"] for r in runs):
        m = float(np.mean([r["final"] for r in runs
                           if r["modules"] == n and r["scheme"] == "centralized"]))
        out[n] = LEARNED_FRACTION * m if m > 0 else math.nan
    return out


def learning_time(r: dict, level: float, block: int) -> tuple[float, bool]:
    """The end of the run's first block at or above ``level``, and True; else its episodes
    and False (censored)."""
    hit = np.nonzero(r["com"] >= level)[0] if math.isfinite(level) else []
    return (float((hit[0] + 1) * block), True) if len(hit) else (float(r["episodes"]), False)


def cell(runs: list[dict], n: int, scheme: str) -> list[dict]:
    return [r for r in runs if r["modules"] == n and r["scheme"] == scheme]


def finals(runs: list[dict], n: int, scheme: str) -> np.ndarray:
    return np.array([r["final"] for r in cell(runs, n, scheme)])


def survival(runs: list[dict], n: int, scheme: str):
    c = cell(runs, n, scheme)
    return kaplan_meier([r["learning_time"] for r in c], [r["reached"] for r in c])


def with_times(runs: list[dict], S: Setup) -> dict[int, float]:
    """Each run's learning time against its size's threshold; the thresholds."""
    lv = levels(runs)
    for r in runs:
        r["level"] = lv[r["modules"]]
        r["learning_time"], r["reached"] = learning_time(r, r["level"], S.block)
    return lv


# --- the verdicts ------------------------------------------------------------------------

def against(runs, pairs) -> dict:
    """``pairs``: (size, A, B) -> A's finals against B's, judged at +-MARGIN of
    centralized's mean final at that size, Holm over the table (stats.judged)."""
    tests = {}
    for n, a, b in pairs:
        ref = abs(float(np.mean(finals(runs, n, "centralized"))))
        tests[n, a, b] = (welch(finals(runs, n, a), finals(runs, n, b)), MARGIN * ref)
    return judged(tests)


def verdict_tables(runs: list[dict], S: Setup) -> dict[str, dict]:
    """The three tables of tests: each agreeing arm against centralized; average-theta
    against agree-all (flood); neighbour-average, capped and uncapped, against flood."""
    sizes = sorted({r["modules"] for r in runs})
    gap = [(n, s, HEADLINE) for n in S.budget_sizes for s in
           ("agree-all-na",) + ((budget_label(UNCAPPED),) if UNCAPPED in S.budget_rounds
                                else ())]
    return {"central": against(runs, [(n, s, "centralized") for n in sizes for s in COMPARED]),
            "theta": against(runs, [(n, "average-theta", HEADLINE) for n in sizes]),
            "gap": against(runs, gap)}


def pareto(points: list[tuple[str, float, float]]) -> set[str]:
    """The labels of the points (label, bytes, final) no other point beats: none with at
    most its bytes and at least its final, one of them strictly."""
    front = set()
    for lab, b, f in points:
        if not any((b2 <= b and f2 >= f) and (b2 < b or f2 > f) for _, b2, f2 in points):
            front.add(lab)
    return front


def budget_rows(runs: list[dict], S: Setup) -> list[dict]:
    """At each budget size, every agreeing arm's coordination bytes an episode (mean over
    its runs) against its final, and whether it is on the front."""
    rows = []
    for n in S.budget_sizes:
        labels = [s for s in schemes_at(S, n) if s not in ("centralized", "dgaps")]
        pts = [(s, float(np.mean([r["traffic"]["coordination"] for r in cell(runs, n, s)])),
                float(np.mean(finals(runs, n, s)))) for s in labels]
        front = pareto(pts)
        for s, b, f in pts:
            c = cell(runs, n, s)
            rows.append({"modules": n, "arm": s, "agree_max_rounds":
                         c[0]["config"]["agree_max_rounds"] if s.startswith("na-") or
                         s == "agree-all-na" else None,
                         "coordination_bytes": num(b, 1), "final_mean": num(f),
                         "final_sd": num(Spread.of(finals(runs, n, s)).sd), "runs": len(c),
                         "cap_share": num(cap_share(c), 6), "rounds_mean": num(
                             np.mean([r["rounds"]["mean"] for r in c]), 1),
                         "on_front": s in front})
    return rows


def cap_share(c: list[dict]) -> float | None:
    """The share of a cell's episodes stopped by the round cap (None: no cap applies)."""
    if not c or c[0]["rounds"]["cap_hits"] is None:
        return None
    return sum(r["rounds"]["cap_hits"] for r in c) / sum(r["episodes"] for r in c)


# --- the swarm checks ----------------------------------------------------------------------

def swarm_checks(out: Path, prof, S: Setup, tasks, runs, progress: bool) -> dict:
    """Seed 0 of each checked arm for its size's few episodes under ``swarm run``, beside
    the engine's count of the same episodes; kept in ``out/swarm/`` and not run again. An
    arm whose episode sends more than SWARM_BYTES_MAX is not checked."""
    from ...engine.sim import simulate
    import dataclasses
    found = {}
    for t in tasks:
        n, label = t.cfg.modules, t.arm.label
        if t.seed or n not in S.swarm_check or not t.arm.group.startswith("n") or (
                S.swarm_arms is not None and label not in S.swarm_arms):
            continue
        mine = cell(runs, n, label)
        if mine and np.mean([r["traffic"]["bytes"] for r in mine]) > SWARM_BYTES_MAX:
            continue
        where = out / "swarm" / f"n{n}" / label
        done = where / "check.json"
        if not done.exists():
            cfg = dataclasses.replace(t.cfg, episodes=S.swarm_check[n])
            if progress:
                print(f"reproduce: checking {n} modules, {label}, {cfg.episodes} episodes "
                      f"against swarm run", file=sys.stderr)
            t0 = time.perf_counter()
            swarm = _swarm_run(cfg, where)
            engine = simulate(cfg, plot=False).summary
            write_json(done, {"episodes": cfg.episodes, "swarm": swarm["traffic"],
                              "engine": engine["traffic"],
                              "missed_actions": swarm.get("missed_actions", 0),
                              "seconds": round(time.perf_counter() - t0, 1)})
        found[n, label] = json.loads(done.read_text())
    return found


def check_rows(checks: dict) -> list[dict]:
    rows = []
    for (n, label), c in checks.items():
        (me, be), (ms, bs) = _checked(c, "engine"), _checked(c, "swarm")
        rows.append({"modules": n, "arm": label, "episodes": c["episodes"],
                     "messages_engine": num(me, 1), "bytes_engine": num(be, 1),
                     "messages_swarm": num(ms, 1), "bytes_swarm": num(bs, 1),
                     "equal": same_counts(c), "missed_actions": c.get("missed_actions", 0),
                     "seconds": c.get("seconds")})
    return rows


def traffic_rows(runs: list[dict], sizes) -> list[dict]:
    """Per size and scheme, the engine's count over every episode of every seed, per
    episode: what the learners exchange, a mean module's share, centralized's hub, and
    neighbour-average's with float32 rows; the link seconds of the busiest module."""
    from .study import SCHEMES
    rows = []
    for n in sizes:
        for s in SCHEMES:
            c = cell(runs, n, s)
            coord = float(np.mean([r["traffic"]["coordination"] for r in c]))
            counts = float(np.mean([r["traffic"]["by_kind"].get("counts", 0.0) for r in c]))
            # every module gathers every other's counts: a receiver gets the N - 1 others',
            # total / N on average and never more than total / (N - 1): the hub's bound
            hub = counts / (n - 1) if counts else None
            busiest = hub if hub is not None else coord / n
            rows.append({"modules": n, "scheme": s,
                         "messages": num(np.mean([r["traffic"]["messages"] for r in c]), 1),
                         "bytes": num(np.mean([r["traffic"]["bytes"] for r in c]), 1),
                         "coordination_bytes": num(coord, 1),
                         "per_module_bytes": num(coord / n, 1), "hub_received_bytes": num(hub, 1),
                         "compressed_coordination_bytes": num(np.mean(
                             [r["traffic"]["compressed"] for r in c]), 1),
                         **{f"seconds_{k.split()[0].replace('.', '_')}": num(8 * busiest / v, 4)
                            for k, v in LINKS.items()}})
    return rows


# --- the files ---------------------------------------------------------------------------

RUN_HEADER = ["modules", "W", "H", "T", "alpha", "scheme", "condition", "agreement",
              "agree_max_rounds", "seed", "episodes", "cap", "at_plateau", "rise_per_1000",
              "rise_low", "rise_high", "plateau_margin", "final", "learning_time", "reached",
              "level", "tests", "stuck", "test_com", "rounds_mean", "rounds_p50",
              "rounds_p95", "rounds_max", "cap_hits",
              "messages", "bytes", "coordination_bytes", "compressed_coordination_bytes",
              "wall_s"]
CURVE_HEADER = ["modules", "scheme", "seed", "first_episode", "com_mean", "rounds_mean",
                "rounds_max", "cap_hits"]
VERDICT_HEADER = ["table", "modules", "a", "b", "n_a", "n_b", "mean_a", "sd_a", "mean_b",
                  "sd_b", "difference", "ci95_low", "ci95_high", "ci90_low", "ci90_high",
                  "margin", "p_tost", "p_tost_holm", "p_welch", "p_welch_holm", "verdict",
                  "a_not_at_plateau", "b_not_at_plateau"]


def run_row(r: dict) -> list:
    """A run's row; its agreement scheme and cap only when its condition agrees (a run's
    config holds the defaults of both whatever its condition)."""
    c, p = r["config"], r["plateau"] or {}
    cond = condition(c["condition"])
    agrees = cond.agrees_at_end or cond.step_exchanges > 0
    return [r["modules"], c["shape"][0], c["shape"][1], c["steps"], c["alpha_start"],
            r["scheme"], c["condition"], c["agreement"] if agrees else "",
            c["agree_max_rounds"] if agrees else "", r["seed"],
            r["episodes"], r["cap"], p.get("at_plateau"), num(p.get("rise")),
            num(p.get("low")), num(p.get("high")), num(p.get("margin")), num(r["final"], 4),
            num(r["learning_time"], 0), r["reached"], num(r["level"], 4),
            r["eval"]["tests"], r["eval"]["stuck"], num(r["eval"]["mean_com_final"], 4),
            num(r["rounds"]["mean"], 2), r["rounds"]["p50"], r["rounds"]["p95"],
            r["rounds"]["max"], r["rounds"]["cap_hits"], num(r["traffic"]["messages"], 1),
            num(r["traffic"]["bytes"], 1), num(r["traffic"]["coordination"], 1),
            num(r["traffic"]["compressed"], 1), r["wall"]]


GAIT_HEADER = ["modules", "arm", "runs", "tests", "stuck_mean", "stuck_sd", "all_stuck",
               "test_com_mean", "test_com_sd", "final_mean"]


def gait_rows(runs: list[dict], S: Setup) -> list[dict]:
    """At each size, each arm's test episodes: how many of a run's are stuck (mean and SD
    over its runs), the runs whose every test is stuck, the CoM at a test's end (3T steps),
    beside the final (T steps, learning's own measure)."""
    rows = []
    for n in S.sizes:
        for s in schemes_at(S, n):
            c = cell(runs, n, s)
            stuck = Spread.of([r["eval"]["stuck"] for r in c])
            com = Spread.of([r["eval"]["mean_com_final"] for r in c])
            tests = c[0]["eval"]["tests"]
            rows.append({"modules": n, "arm": s, "runs": len(c), "tests": tests,
                         "stuck_mean": num(stuck.mean), "stuck_sd": num(stuck.sd),
                         "all_stuck": sum(r["eval"]["stuck"] == tests for r in c),
                         "test_com_mean": num(com.mean), "test_com_sd": num(com.sd),
                         "final_mean": num(float(np.mean(finals(runs, n, s))))})
    return rows


def curve_rows(runs: list[dict], block: int) -> list[list]:
    return [[r["modules"], r["scheme"], r["seed"], i * block, num(r["com"][i], 4),
             num(r["rounds_mean"][i], 2), int(r["rounds_max"][i]), int(r["cap_hits"][i])]
            for r in runs for i in range(len(r["com"]))]


def hist_rows(runs: list[dict]) -> list[list]:
    """Per size and scheme, the episodes of every run by agreement rounds."""
    lows = np.r_[0, ROUND_EDGES[:-1]]
    out = []
    for key in dict.fromkeys((r["modules"], r["scheme"]) for r in runs):
        h = sum(r["hist"] for r in cell(runs, *key))
        out += [[*key, int(lo), int(hi) - 1, int(v)] for lo, hi, v in zip(lows, ROUND_EDGES, h)
                if v]
    return out


def verdict_rows(tables: dict, runs: list[dict]) -> list[dict]:
    rows = []
    for table, verdicts in tables.items():
        for (n, a, b), c in verdicts.items():
            w = c.welch
            sa, sb = Spread.of(finals(runs, n, a)), Spread.of(finals(runs, n, b))
            lo, hi = w.ci()
            lo90, hi90 = w.ci(0.90)
            rows.append(dict(zip(VERDICT_HEADER, [
                table, n, a, b, sa.n, sb.n, num(sa.mean), num(sa.sd), num(sb.mean),
                num(sb.sd), num(w.diff), num(lo), num(hi), num(lo90), num(hi90),
                num(c.margin), sig(tost_p(w, c.margin)), sig(c.p_equivalence),
                sig(w.p), sig(c.p_difference), c.verdict,
                sum(not (r["plateau"] or {}).get("at_plateau") for r in cell(runs, n, a)),
                sum(not (r["plateau"] or {}).get("at_plateau") for r in cell(runs, n, b))])))
    return rows


def _csv(path: Path, rows: list[dict], header: list[str] | None = None) -> None:
    header = header or (list(rows[0]) if rows else ["none"])
    write_csv(path, header, [[r.get(k) for k in header] for r in rows])
