"""The Dask scheduler's overhead on one machine: a reproduction profile on the local pool
(--jobs N) and on a Dask cluster of N single-thread workers (--scheduler local:N), in
turns.

    python benchmarks/cluster_overhead.py [--profile tiny] [--workers 2] [--pairs 3]

Prints each time, the ratio cluster / pool per turn, its median and range, and the
overhead per run: (cluster - pool) / runs. A report, not a test: it asserts nothing.
"""
from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from floors import python_loop_s  # noqa: E402


def timed(argv: list[str]) -> float:
    t = time.perf_counter()
    subprocess.run(argv, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                   start_new_session=True, timeout=7200)
    return time.perf_counter() - t


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--profile", default="tiny")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--pairs", type=int, default=3)
    a = ap.parse_args()
    from agreeswarm.experiments import PROFILES, arms_of, plan
    prof = PROFILES[a.profile]
    runs = len(plan(Path("/nonexistent"), prof, None, arms_of(prof)))
    print(f"profile {a.profile} ({runs} runs), {a.workers} workers; 20M-iteration Python loop "
          f"{python_loop_s():.2f} s", flush=True)
    ratios, per_run = [], []
    for turn in range(a.pairs):
        with tempfile.TemporaryDirectory() as d:
            base = [sys.executable, "-m", "agreeswarm.cli", "reproduce", "--profile", a.profile,
                    "--quiet"]
            pool = timed([*base, "--out", f"{d}/pool", "--jobs", str(a.workers)])
            dask = timed([*base, "--out", f"{d}/dask", "--scheduler", f"local:{a.workers}"])
        ratios.append(dask / pool)
        per_run.append((dask - pool) / runs)
        print(f"turn {turn + 1}: pool {pool:.1f} s, Dask {dask:.1f} s, {dask / pool:.3f}x, "
              f"{1e3 * (dask - pool) / runs:+.0f} ms a run", flush=True)
    print(f"\nDask / pool: median {statistics.median(ratios):.3f}x [{min(ratios):.3f}, "
          f"{max(ratios):.3f}]; overhead a run {1e3 * statistics.median(per_run):+.0f} ms "
          f"[{1e3 * min(per_run):+.0f}, {1e3 * max(per_run):+.0f}] (loop now "
          f"{python_loop_s():.2f} s)")


if __name__ == "__main__":
    main()
