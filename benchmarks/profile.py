"""Where a module-step's CPU goes: one module and the world of a running swarm, sampled
by py-spy, beside each thread's CPU from /proc.

    pip install py-spy
    python benchmarks/profile.py [--condition agree-all] [--seconds 20] [--out prof]

It starts `swarm run` (15 modules, closed, as shipped; ``harness.Swarm``), waits for the
first episodes, then for ``--seconds`` at once:
- reads every thread's CPU-seconds of module 0 and of the world from
  ``/proc/PID/task/*/stat`` at the start and the end (Zenoh's threads, our receive
  threads, the main thread: what py-spy cannot see, the Rust side, is there), and the
  episodes recorded meanwhile (curve.csv), so that each thread's CPU is also given a step;
- samples both processes' Python threads with py-spy, only while they hold the GIL (a
  thread waiting in Zenoh's channel or on a queue holds none: it is not Python's CPU), sums
  the samples by the file and the function they were in (self), and by the file of our
  code that called out of it (inclusive: the frames nearest the stack's top within
  agreeswarm, world_server or module_node).

It prints the tables in Markdown and writes them to --out as CSV and JSON, with
py-spy's raw stacks and a 20-million-iteration Python loop's time. Proportions, not
speeds: a profile is not a timing.
"""
from __future__ import annotations

import argparse
import collections
import csv
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import harness  # noqa: E402

OURS = ("agreeswarm/", "world_server/", "module_node/")
T = 50  # swarm run's steps an episode: a thread's CPU a step is over the episodes sampled


def threads(pid: int) -> dict[str, float]:
    """CPU-seconds of each thread of ``pid`` so far, by 'name (tid)' (schedstat's: exact)."""
    return {f"{th.name} ({tid})": th.ran_ns / 1e9 for tid, th in harness.threads(pid).items()}


def world_pid(run: harness.Swarm) -> int:
    for p in os.listdir("/proc"):
        if p.isdigit():
            try:
                cmd = Path(f"/proc/{p}/cmdline").read_text()
            except OSError:
                continue
            if cmd.startswith(f"swarm world [{run.name}]"):
                return int(p)
    sys.exit("the world's process was not found")


def frame_file(frame: str) -> str:
    """'func (path/file.py:12)' -> the path from the package on, or the library's name."""
    where = frame[frame.rfind("(") + 1:frame.rfind(")")].rsplit(":", 1)[0]
    for mark in OURS:
        if mark in where:
            return mark + where.split(mark, 1)[1]
    if "site-packages/" in where:
        return where.split("site-packages/", 1)[1].split("/", 1)[0]
    return Path(where).name or frame


def tables(raw: Path) -> dict:
    """Self samples by file and by function, and inclusive samples by our calling file."""
    by_file, by_func, by_ours = (collections.Counter() for _ in range(3))
    total = 0
    for line in raw.read_text().splitlines():
        stack, _, n = line.rpartition(" ")
        frames = stack.split(";")[1:]  # the first is the thread
        if not frames:
            continue
        n = int(n)
        total += n
        leaf = frames[-1]
        by_file[frame_file(leaf)] += n
        by_func[f"{leaf.split(' (')[0]} ({frame_file(leaf)})"] += n
        ours = next((frame_file(f) for f in reversed(frames)
                     if frame_file(f).startswith(OURS)), "outside our code")
        by_ours[ours] += n
    return {"samples": total, "self by file": by_file, "self by function": by_func,
            "inclusive by our file": by_ours}


def record(pid: int, seconds: float, raw: Path) -> subprocess.Popen:
    return harness.start(["py-spy", "record", "--pid", str(pid), "--duration", str(round(seconds)),
                          "--rate", "250", "--format", "raw", "--output", str(raw),
                          "--gil", "--nonblocking"], stdout=subprocess.DEVNULL,
                         stderr=subprocess.PIPE, text=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--condition", default="agree-all")
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--top", type=int, default=12, help="rows a table (default 12)")
    ap.add_argument("--out", type=Path, default=Path("profile-out"))
    a = ap.parse_args()
    if not shutil.which("py-spy"):
        sys.exit("py-spy is not installed: pip install py-spy")
    a.out.mkdir(parents=True, exist_ok=True)
    loop = harness.python_loop_s()
    b = harness.build("now", sys.executable)
    with harness.Swarm(b, ["--condition", a.condition, "--episodes", "100000"]) as run:
        curve = run.out / "curve.csv"
        while (not curve.exists() or len(curve.read_text().splitlines()) < 6) \
                and run.proc.poll() is None:
            time.sleep(0.2)
        pids = {"module 0": int((run.out / "modules" / "0" / "pid").read_text()),
                "world": world_pid(run)}
        before = {k: threads(p) for k, p in pids.items()}
        episodes0 = len(curve.read_text().splitlines())
        spies = {k: record(p, a.seconds, a.out / f"{k.replace(' ', '')}.raw")
                 for k, p in pids.items()}
        t0 = time.perf_counter()
        for k, s in spies.items():
            _, err = s.communicate(timeout=a.seconds + 60)
            if s.returncode:
                sys.exit(f"py-spy on the {k} failed: {err[-1000:]}")
        wall = time.perf_counter() - t0
        after = {k: threads(p) for k, p in pids.items()}
        episodes = len(curve.read_text().splitlines()) - episodes0
    result = {"condition": a.condition, "seconds": wall, "python_loop_s": loop,
              "episodes": episodes, "steps": episodes * T, "procs": {}}
    for k in pids:
        cpu = {t: after[k][t] - before[k].get(t, 0.0) for t in after[k]}
        result["procs"][k] = {"threads_cpu_s": cpu, **tables(a.out / f"{k.replace(' ', '')}.raw")}
    show(result, a.top)
    write(a.out, result)


def show(result: dict, top: int) -> None:
    print(f"{result['condition']}, {result['seconds']:.1f} s sampled; 20M-iteration Python "
          f"loop {result['python_loop_s']:.2f} s")
    for k, r in result["procs"].items():
        cpu = r["threads_cpu_s"]
        total = sum(cpu.values())
        steps = max(result["steps"], 1)
        print(f"\n### {k}: {total:.2f} CPU-seconds in {result['seconds']:.1f} s, "
              f"{result['episodes']} episodes ({1e6 * total / steps:.0f} CPU us a step)\n")
        print("| thread | CPU s | share | CPU us a step |\n|---|---|---|---|")
        for t, s in sorted(cpu.items(), key=lambda x: -x[1]):
            if s > 0:
                print(f"| {t} | {s:.2f} | {s / total:.0%} | {1e6 * s / steps:.0f} |")
        for table in ("inclusive by our file", "self by file", "self by function"):
            n = r["samples"]
            print(f"\n| {table} ({n} samples holding the GIL) | share |\n|---|---|")
            for name, c in r[table].most_common(top):
                print(f"| `{name}` | {c / n:.1%} |")


def write(out: Path, result: dict) -> None:
    with open(out / "profile.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["process", "table", "name", "value"])
        for k, r in result["procs"].items():
            for t, s in r["threads_cpu_s"].items():
                w.writerow([k, "thread CPU s", t, f"{s:.3f}"])
            for table in ("inclusive by our file", "self by file", "self by function"):
                for name, c in r[table].most_common():
                    w.writerow([k, table + " (samples)", name, c])
    (out / "profile.json").write_text(json.dumps(result, indent=1, default=dict) + "\n")
    print(f"\nwrote {out / 'profile.csv'}, {out / 'profile.json'} and the raw stacks")


if __name__ == "__main__":
    main()
