"""The Dask scheduler's overhead on one machine: a reproduction profile on the local pool
(--jobs N) and on a Dask cluster of N single-thread workers (--scheduler local:N), in
turns.

    python benchmarks/cluster_overhead.py [--profile tiny] [--workers 2] [--pairs 3]

Each turn runs both, starting with the other each turn (``benchmarks/harness.py``).
Prints each time, the ratio cluster / pool per turn, and the overhead per run:
(cluster - pool) / runs; then the median [min, max] of each, with a 20-million-iteration
Python loop's time before and after. A report, not a test: it asserts nothing.
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import harness  # noqa: E402


def timed(argv: list[str]) -> float:
    t = time.perf_counter()
    p = harness.start(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        if p.wait(timeout=7200):
            sys.exit(f"{' '.join(argv)} failed (exit {p.returncode})")
    finally:
        harness.stop(p)
    return time.perf_counter() - t


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--profile", default="tiny")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--pairs", type=int, default=3)
    a = ap.parse_args()
    from agreeswarm.cli.experiments import PROFILES, arms_of, plan
    prof = PROFILES[a.profile]
    runs = len(plan(Path("/nonexistent"), prof, None, arms_of(prof)))
    report = harness.Report(f"profile {a.profile} ({runs} runs), {a.workers} workers, "
                            f"{a.pairs} turns")
    base = [sys.executable, "-m", "agreeswarm.cli", "reproduce", "--profile", a.profile,
            "--quiet"]
    arms = [("pool", ["--jobs", str(a.workers)]), ("Dask", ["--scheduler", f"local:{a.workers}"])]
    for turn, order in harness.turns(arms, a.pairs):
        with tempfile.TemporaryDirectory() as d:
            wall = {name: timed([*base, "--out", f"{d}/{name}", *more]) for name, more in order}
        pool = report.add(a.profile, "pool s", wall["pool"], ".1f")
        dask = report.add(a.profile, "Dask s", wall["Dask"], ".1f")
        report.add(a.profile, "Dask / pool", dask / pool, ".3f")
        report.add(a.profile, "ms more a run", 1e3 * (dask - pool) / runs, "+.0f")
        print(f"turn {turn + 1}: pool {pool:.1f} s, Dask {dask:.1f} s, {dask / pool:.3f}x, "
              f"{1e3 * (dask - pool) / runs:+.0f} ms a run", flush=True)
    report.end()


if __name__ == "__main__":
    main()
