"""``swarm reproduce --profile study``, the command: the alpha sweep, every arm to a
plateau at the alphas chosen, the swarm checks, and every file of the report (the plan,
arms and rules: study.py; the rows: study_report.py; the text and figures: study_text.py).
"""
from __future__ import annotations

import os
import sys
import time
from pathlib import Path

from ...files.outputs import provenance, write_json
from ...files.progress import python_loop_s
from .analysis import num
from .arms import Profile
from .report import write_csv
from .scaling import MARGIN
from .study import SETUPS, SIZES, Setup, choose_alpha, planned, steps_for, sweep_rows
from .study_report import (CURVE_HEADER, GAIT_HEADER, RUN_HEADER, VERDICT_HEADER, _csv,
                           budget_rows, check_rows, curve_rows, gait_rows, hist_rows, read_all,
                           run_row, swarm_checks, traffic_rows, verdict_rows, verdict_tables,
                           with_times)
from .sweep import SweepError, Task, invocations, record_invocation, run_tasks


def _run(tasks: list[Task], where, progress: bool) -> tuple[list, int]:
    """The tasks not done yet, run; (the failures, how many ran)."""
    todo = [t for t in tasks if not t.done()]
    if progress:
        print(f"reproduce: {len(tasks)} runs: {len(tasks) - len(todo)} done already, "
              f"{len(todo)} to run on {where.label}", file=sys.stderr)
    return run_tasks(todo, where, progress, len(tasks) - len(todo)), len(todo)


def reproduce(out: Path, prof: Profile, seeds: int, jobs: int, progress: bool,
              scheduler: str | None, report: bool, report_only: bool, t0: float) -> dict:
    """The study: the alpha sweep, then every arm to a plateau at the alphas chosen, then
    the swarm checks and the report (study_report.write). Resumable as every sweep;
    ``report_only``: no runs, the report from the finished ones."""
    from .cluster import runner
    S = SETUPS[prof.name]
    loop = [python_loop_s()]
    failures, ran, main = [], 0, []
    with runner(scheduler, jobs) as where:
        sweep, _ = planned(out, prof, seeds, S)
        if not report_only:
            failures, ran = _run(sweep, where, progress)
        if not failures:
            _need_done(sweep)
            alphas = choose_alpha(sweep_rows(sweep, S))
            _, main = planned(out, prof, seeds, S, alphas)
            if not report_only:
                failures, more = _run(main, where, progress)
                ran += more
    result = {"runs": len(sweep) + len(main), "skipped": len(sweep) + len(main) - ran,
              "ran": ran - len(failures), "failed": [(str(t.final), m) for t, m in failures],
              "run_seconds": round(time.perf_counter() - t0, 1), "jobs": jobs,
              "out": str(out), "scheduler": scheduler}
    if ran:  # this invocation's share of the runs, kept for every report after it
        record_invocation(out, {"finished": time.strftime("%Y-%m-%d %H:%M:%S"),
                                "run_seconds": result["run_seconds"], "ran": ran,
                                "jobs": jobs, "nice": os.nice(0),
                                "loop_before_s": round(loop[0], 3),
                                "loop_after_s": round(python_loop_s(), 3)})
    if failures or not report:
        return result
    _need_done(main)
    timing = {"run_seconds": result["run_seconds"], "jobs": jobs, "t0": t0, "loop": loop,
              "invocations": invocations(out), "report_only": report_only}
    write(out, prof, seeds, S, sweep, main, alphas, timing, progress)
    result["total_seconds"] = round(time.perf_counter() - t0, 1)
    return result


def _need_done(tasks: list[Task]) -> None:
    missing = [t for t in tasks if not t.done()]
    if missing:
        raise SweepError(f"--report-only needs every run: {len(missing)} of {len(tasks)} "
                         f"are not there (the first: {missing[0].final})")


def write(out: Path, prof, seeds: int, S: Setup, sweep, main, alphas: dict, timing: dict,
          progress: bool = True) -> dict:
    """Every CSV, the figures, headline.json and report.md, from the finished runs."""
    from . import study_text
    runs = read_all(main, S, timing["jobs"])
    lv = with_times(runs, S)
    checks = check_rows(swarm_checks(out, prof, S, main, runs, progress))
    tables = verdict_tables(runs, S)
    d = {"alpha": [dict(r, chosen=alphas[r["modules"]] == r["alpha"])
                   for r in sweep_rows(sweep, S)],
         "verdicts": verdict_rows(tables, runs), "budget": budget_rows(runs, S),
         "traffic": traffic_rows(runs, S.sizes), "gaits": gait_rows(runs, S),
         "checks": checks,
         "levels": {n: num(v, 4) for n, v in lv.items()}, "alphas": alphas}
    write_csv(out / "runs.csv", RUN_HEADER, [run_row(r) for r in runs])
    write_csv(out / "curves.csv", CURVE_HEADER, curve_rows(runs, S.block))
    write_csv(out / "rounds_hist.csv", ["modules", "scheme", "rounds_low", "rounds_high",
                                        "episodes"], hist_rows(runs))
    for name, header in (("alpha", None), ("verdicts", VERDICT_HEADER), ("budget", None),
                         ("traffic", None), ("gaits", GAIT_HEADER)):
        _csv(out / f"{name}.csv", d[name], header)
    _csv(out / "swarm_checks.csv", checks, ["modules", "arm", "episodes", "messages_engine",
                                            "bytes_engine", "messages_swarm", "bytes_swarm",
                                            "equal", "missed_actions", "seconds"])
    study_text.figures(out, S, runs, d)
    loop_after = python_loop_s()
    timing = {"wall_seconds": round(time.perf_counter() - timing["t0"], 1),
              "run_seconds": timing["run_seconds"], "jobs": timing["jobs"],
              "loop_before_s": round(timing["loop"][0], 3), "loop_after_s": round(loop_after, 3),
              "run_cpu_seconds": round(sum(r["wall"] for r in runs), 1),
              "report_only": timing["report_only"],
              "invocations": timing["invocations"]}
    h = {"profile": prof.name, "seeds": seeds, "timing": timing, "margin": MARGIN,
         "correction": "Holm", "levels": d["levels"], "alphas": alphas,
         "steps": {n: steps_for(*SIZES[n]) for n in S.sizes},
         "verdicts": [{k: v[k] for k in ("table", "modules", "a", "b", "verdict")}
                      for v in d["verdicts"]],
         "swarm_checks": checks, "provenance": provenance()}
    write_json(out / "headline.json", h)
    (out / "report.md").write_text(study_text.markdown(prof, seeds, S, runs, d, h))
    return h
