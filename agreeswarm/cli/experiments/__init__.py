"""``swarm reproduce``: the paper's experiments, run as a resumable sweep, and their report.

- ``arms.py``: the profiles, the learning setups (arms) and the figures;
- ``sweep.py``: one learning run per arm and seed, on a pool of processes, resumable;
- ``analysis.py``: each run's curve and test episodes, and every number of the tables;
- ``claims.py``: each claim of the paper's Sect. 4 as a function giving its verdict;
- ``report.py``: report.md, the figures, JSON and CSV, rendered once from the above.
"""
from __future__ import annotations

import argparse
import os
import sys
import textwrap
import time
from pathlib import Path

from ...files.progress import LOOP, fmt_time, python_loop_s
from .analysis import (TESTS_PER_POLICY, analyse_run, gather, random_policy_baseline,
                       shared_level, tables, time_to)
from . import scaling, sensitivity, study, study_run
from .arms import ARMS, PROFILES, Profile
from .claims import Evidence, judge
from .cluster import ClusterError, check_address, runner
from .report import Report, example_fig3a, write
from .cluster import pool
from .sweep import (SweepError, check_marker, clean_partial, invocations, plan,
                    record_invocation, run_tasks, take_lock)

__all__ = ["ARMS", "PROFILES", "plan", "reproduce", "shared_level", "time_to"]


def arms_of(profile: Profile):
    return {"sensitivity": sensitivity.ARMS, "scaling": scaling.ARMS}.get(profile.study, ARMS)


def analyse(out: Path, profile: Profile, seeds: int, jobs: int, progress: bool = True):
    """Every finished run's curve and test episodes, gathered per arm."""
    tasks = plan(out, profile, seeds, arms_of(profile))
    if progress:
        print(f"reproduce: analysing {len(tasks)} runs (curves, {TESTS_PER_POLICY} test "
              f"episodes each)", file=sys.stderr)
    with pool(jobs) as p:
        results = list(p.map(analyse_run, [str(t.final) for t in tasks],
                             [TESTS_PER_POLICY] * len(tasks)))
    return gather(tasks, results)


def write_report(out: Path, profile: Profile, seeds: int, D, timing: dict) -> None:
    """The study's report, from the gathered runs."""
    if profile.study == "sensitivity":
        sensitivity.write(out, profile, seeds, D, timing)
        return
    if profile.study == "scaling":
        scaling.write(out, profile, seeds, D, timing)
        return
    rnd = {m: random_policy_baseline(m) for m in (15, 20)}
    write(out, Report(profile, seeds, D, judge(Evidence(D, rnd)), tables(D, profile), rnd,
                      example_fig3a(D, out), timing))


def reproduce(profile: str | Profile, out: str | Path, jobs: int | None = None,
              seeds: int | None = None, progress: bool = True, report: bool = True,
              scheduler: str | None = None, tensorboard: int | None = None,
              rerun: int | None = None, report_only: bool = False,
              dry_run: bool = False) -> dict:
    """Run (or resume) a reproduction and write its report; the Python API of the command.
    ``scheduler``: a Dask cluster's address for the runs (``cluster.py``); the local pool
    of ``jobs`` processes without. ``tensorboard``: every run writes TensorBoard event
    files too, with an image every that many episodes (0: none); ``rerun``: a Rerun
    recording too (run.rrd), the lattice drawn every that many episodes. ``report_only``:
    no runs, the report again from the finished ones (``report_again``). ``dry_run``
    (the study profiles): no runs, the plan and its estimated CPU time (study.dry_run)."""
    prof = PROFILES[profile] if isinstance(profile, str) else profile
    n_seeds = prof.seeds if seeds is None else seeds
    jobs = jobs or os.cpu_count() or 1
    out = Path(out)
    t0 = time.perf_counter()
    if dry_run:
        if prof.study != "study":
            raise SweepError("--dry-run plans the study profiles only")
        return study.dry_run(out, prof, n_seeds, jobs, progress)
    out.mkdir(parents=True, exist_ok=True)
    check_marker(out, prof, n_seeds)
    lock = take_lock(out)
    try:
        cleaned = clean_partial(out)
        if prof.study == "study":
            return study_run.reproduce(out, prof, n_seeds, jobs, progress, scheduler,
                                       report, report_only, t0)
        tasks = plan(out, prof, n_seeds, arms_of(prof))
        if report_only:
            return report_again(out, prof, n_seeds, tasks, jobs, progress, t0)
        return _run_and_report(out, prof, n_seeds, tasks, jobs, progress, scheduler,
                               tensorboard, rerun, report, cleaned, t0)
    finally:
        lock.unlink(missing_ok=True)


def _run_and_report(out: Path, prof: Profile, n_seeds: int, tasks, jobs: int, progress: bool,
                    scheduler: str | None, tensorboard: int | None, rerun: int | None,
                    report: bool, cleaned: int, t0: float) -> dict:
    """The runs not made yet, on the pool or the cluster; then, all made, the report."""
    done = [t for t in tasks if t.done()]
    todo = [t for t in tasks if not t.done()]
    loop0 = _loop(progress)
    with runner(scheduler, jobs) as where:
        if progress:
            print(f"reproduce: profile {prof.name}, {len(tasks)} runs "
                  f"({len(arms_of(prof))} arms x {n_seeds} seeds): {len(done)} done "
                  f"already, {len(todo)} to run on {where.label}"
                  + (f" ({cleaned} unfinished removed)" if cleaned else ""),
                  file=sys.stderr)
        failures = run_tasks(todo, where, progress, len(done), tensorboard, rerun)
    t_runs = time.perf_counter() - t0
    loops = [round(loop0, 2), round(_loop(progress), 2)]
    result = {"runs": len(tasks), "skipped": len(done), "ran": len(todo) - len(failures),
              "failed": [(str(t.final), msg) for t, msg in failures],
              "run_seconds": round(t_runs, 1), "jobs": jobs, "out": str(out),
              "scheduler": scheduler}
    if failures:
        return result
    if todo:
        # this invocation's share of the runs, kept for every report after it
        record_invocation(out, {"finished": time.strftime("%Y-%m-%d %H:%M:%S"),
                                "run_seconds": round(t_runs, 1), "ran": len(todo),
                                "skipped": len(done), "jobs": jobs, "nice": os.nice(0),
                                "loop_before_s": loops[0], "loop_after_s": loops[1]})
    if report:
        timing = {"total_seconds": None, "run_seconds": round(t_runs, 1), "jobs": jobs,
                  "ran": len(todo), "skipped": len(done), "loop_s": loops,
                  "invocations": invocations(out)}
        D = analyse(out, prof, n_seeds, jobs, progress)
        # the report records this invocation's whole time: writing it takes no more
        timing["total_seconds"] = round(time.perf_counter() - t0, 1)
        write_report(out, prof, n_seeds, D, timing)
    result["total_seconds"] = round(time.perf_counter() - t0, 1)
    return result


def report_again(out: Path, prof: Profile, seeds: int, tasks, jobs: int, progress: bool,
                 t0: float) -> dict:
    """The report from the finished runs, none made; for the scaling study without its run
    folders, from its committed learning.csv and traffic.csv."""
    done = sum(t.done() for t in tasks)
    timing = {"total_seconds": None, "run_seconds": 0.0, "jobs": jobs, "ran": 0,
              "skipped": done, "invocations": invocations(out)}
    if done == len(tasks):
        D = analyse(out, prof, seeds, jobs, progress)
        timing["total_seconds"] = round(time.perf_counter() - t0, 1)
        write_report(out, prof, seeds, D, timing)
    elif prof.study == "scaling" and (out / "learning.csv").exists():
        scaling.write_from_csv(out, prof, seeds, timing)
    else:
        raise SweepError(f"--report-only needs every run in {out / 'runs'}: {done} of "
                         f"{len(tasks)} are there")
    return {"runs": len(tasks), "skipped": done, "ran": 0, "failed": [], "run_seconds": 0.0,
            "jobs": jobs, "out": str(out), "scheduler": None,
            "total_seconds": round(time.perf_counter() - t0, 1)}


def _loop(progress: bool) -> float:
    """The machine's speed just now (a shared machine's drifts): the loop's seconds."""
    s = python_loop_s()
    if progress:
        print(f"reproduce: a {LOOP / 1e6:g}M-iteration Python loop takes {s:.2f} s",
              file=sys.stderr)
    return s


def cmd_reproduce(args: argparse.Namespace) -> int:
    from ..options import rerun_from, tensorboard_from
    from ...exits import UsageError
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out} exists and is not a folder")
    try:
        res = reproduce(args.profile, out, args.jobs, args.seeds, progress=not args.quiet,
                        scheduler=args.scheduler, tensorboard=tensorboard_from(args),
                        rerun=rerun_from(args), report_only=args.report_only,
                        dry_run=args.dry_run)
    except SweepError as e:
        raise UsageError(str(e)) from None
    except ClusterError as e:
        print(f"swarm reproduce: {e}", file=sys.stderr)
        return 1
    if res.get("dry_run"):
        return 0
    if res["failed"]:
        for run, msg in res["failed"]:
            print(f"swarm reproduce: run {run} failed: {msg}", file=sys.stderr)
        print(f"swarm reproduce: {len(res['failed'])} runs failed; rerun to retry them "
              f"(finished runs are kept)", file=sys.stderr)
        return 1
    print(f"reproduce: {res['ran']} runs made, {res['skipped']} already done; report in "
          f"{out / 'report.md'}")
    print(f"total time {fmt_time(res['total_seconds'])} ({res['total_seconds']:.1f} s)")
    return 0


def _profile_line(p: Profile) -> str:
    if p.study == "scaling":
        return f"{p.fig4_episodes:>6,} episodes at N = 15, 20, 40, 100, {p.seeds} seeds"
    if p.study == "study":
        sizes = ", ".join(map(str, study.SETUPS[p.name].sizes))
        return f"to a plateau at N = {sizes}, {p.seeds} seeds"
    return (f"{p.fig2_episodes:>7,} episodes for Fig. 2/3b, {p.fig4_episodes:>6,} for "
            f"Fig. 4/Table 1, {p.seeds} seeds")


def register(sub) -> None:
    from ...args import int_at_least
    from ...engine.criterion import CRITERION
    lines = [f"  {p.name:16s} " + _profile_line(p) for p in PROFILES.values()]

    def para(text):
        return textwrap.fill(text, 79)
    p = sub.add_parser(
        "reproduce", help="run the paper's experiments and write a report",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="\n\n".join([
            para("Run every experiment of the paper (Fig. 2a, 2b, 3b, 4a, 4b, Table 1) and "
                 "beyond-the-paper rows (agree-all with pairwise agreement, and with flood "
                 "agreement) on the in-process engine, then write DIR/report.md with PNG "
                 "figures, Welch t-tests, Table 1 beside the paper's, and a verdict per claim "
                 "(also as JSON and CSV)."),
            para("The sensitivity profiles instead vary each of MODEL.md's open choices "
                 "(arbitration, wall support, corners, connectivity, initial theta) alone, "
                 "learn dgaps, common-reward and agree-reward at the Sect. 4.2 rates under "
                 "each (and the Fig. 4a conditions under each arbitration rule), and report "
                 "which claims depend on which choice."),
            para("The scaling profiles learn centralized, dgaps and agree-all (flood and "
                 "neighbour-average) at 15, 20, 40 and 100 modules at Fig. 4's rates, check "
                 "the engine's traffic count against swarm runs, and report whether "
                 "agreement keeps up with central GAPS and what it costs on the wire."),
            para("The study profiles redo the scaling study (T by the robot's size, alpha "
                 "by a sweep on centralized, every run to a plateau, 20 seeds; flood-mean "
                 "and average-theta beside) with agreement on a budget, and check every arm "
                 "against swarm runs; --dry-run prints their plan and estimated time."),
            "Profiles:\n" + "\n".join(lines),
            para("Each run is kept in DIR/runs/<group>/<arm>/seed<k>/ once complete; a rerun "
                 "skips finished runs, so an interrupted reproduction resumes."),
            para("Stuck/gait (Fig. 3b, Table 1): " + CRITERION)]))
    p.add_argument("--profile", choices=list(PROFILES), default="quick",
                   help="how many episodes and seeds (default quick)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--jobs", type=int_at_least("--jobs", 1), default=None,
                   help=f"processes to use (default: every core, {os.cpu_count()})")
    p.add_argument("--seeds", type=int_at_least("--seeds", 2, " (for standard errors)"),
                   default=None,
                   help="runs per condition (default: the profile's, 10; tiny: 2)")
    p.add_argument("--scheduler", type=_address, default=None, metavar="ADDRESS",
                   help="run on a Dask cluster: tcp://HOST:PORT (a running scheduler) or "
                        "local:N (N worker processes here); needs the extra .[cluster]. "
                        "Default: a local pool of --jobs processes")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.add_argument("--dry-run", action="store_true",
                   help="the study profiles: make no runs; measure the engine's speed on "
                        "short runs and print the plan with its estimated CPU time")
    p.add_argument("--report-only", action="store_true",
                   help="make no runs: write the report again from the finished ones (the "
                        "scaling study: from its learning.csv and traffic.csv when the run "
                        "folders are gone)")
    from ..options import add_rerun_option, add_tensorboard_option
    add_tensorboard_option(p)
    add_rerun_option(p)
    p.set_defaults(func=cmd_reproduce)


def _address(text: str) -> str:
    try:
        return check_address(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e).removeprefix("--scheduler ")) from None
