"""Context switches and CPU a module-step, by process role and thread, in turns.

    python benchmarks/switches.py [--build NAME=BUILD ...] [--condition dgaps]
                                  [--warm 12] [--seconds 20] [--pairs 3] [--out DIR]

On this 2-core machine a swarm's processes take turns on the cores, and a thread woken
costs the kernel a switch both ways; so the wake-ups a module-step are a figure of their
own beside its CPU, and they do not drift with the machine's speed as time does. Each
run is a `swarm run` (15 modules, T = 50, `--condition`, closed) of one build; after
``--warm`` seconds, every thread of every process of the run (world and its router,
zygote, modules) is read from /proc (``harness.threads``: its context switches and the
nanoseconds it ran), and again ``--seconds`` later; the episodes finished between the two
readings (curve.csv) give the module-steps. Threads are grouped by their process's
role (world, module) and their name: ``main`` (the process's main thread), ``drain``
(a thread of ours: ``Bus``'s receive thread, a timer), or Zenoh's runtime's name
(``app``, ``rx``, ``tx``, ``acc``). The figures are a module-step's, summed over the
processes of a role: median [min, max] over the turns. ``x world rx`` is a run's CPU
over its world's ``rx`` threads' (Zenoh's receive threads in the router): their work a
message is Zenoh's alone, the same in every build of one protocol, so the ratio is a
floor measured in the run itself, and it drifts less with the machine than CPU does.
A report, not a test.
Writes switches.csv and switches.json.
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import sys
import time
from collections import defaultdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import harness  # noqa: E402


def tree(root: int) -> list[int]:
    """``root`` and every process below it."""
    kids: dict[int, list[int]] = defaultdict(list)
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                stat = Path(f"/proc/{d}/stat").read_text()
            except OSError:
                continue
            kids[int(stat.rsplit(")", 1)[1].split()[1])].append(int(d))
    out, todo = [], [root]
    while todo:
        p = todo.pop()
        out.append(p)
        todo += kids.get(p, [])
    return out


def group(comm: str, pid: int, tid: int, name: str) -> tuple[str, str] | None:
    role = "world" if "world" in comm else "module" if "module" in comm else None
    if role is None:
        return None  # the launcher and the zygote: nothing a step
    if pid == tid:
        return role, "main"
    if name.startswith(("swarm", "python")):  # a Python thread keeps its process's name
        return role, "drain"
    return role, name.split("-")[0]


def read(root: int) -> dict[tuple[int, int], tuple[tuple[str, str], int, int, int]]:
    """(pid, tid) -> (group, voluntary, involuntary switches, ns on a CPU)."""
    out = {}
    for pid in tree(root):
        try:
            comm = Path(f"/proc/{pid}/comm").read_text().strip()
        except OSError:
            continue
        for tid, th in harness.threads(pid).items():
            g = group(comm, pid, tid, th.name)
            if g is not None:
                out[(pid, tid)] = (g, th.voluntary, th.involuntary, th.ran_ns)
    return out


def episodes(out: Path) -> int:
    try:
        with open(out / "curve.csv") as f:
            return sum(1 for _ in f) - 1
    except OSError:
        return 0


def measure(build: harness.Build, condition: str, warm: float, seconds: float) -> dict:
    """One run's figures a module-step: {(role, thread): [voluntary, involuntary, CPU us]}."""
    with harness.Swarm(build, ["--condition", condition, "--episodes", "100000"]) as sw:
        time.sleep(warm)
        e0, a = episodes(sw.out), read(sw.proc.pid)
        time.sleep(seconds)
        e1, b = episodes(sw.out), read(sw.proc.pid)
        if sw.proc.poll() is not None:
            sys.exit(f"build {build.name}: the swarm ended early: "
                     f"{sw.proc.stderr.read()[-2000:]}")
    steps = (e1 - e0) * 50 * 15
    if steps <= 0:
        sys.exit(f"build {build.name}: no episode ended in {seconds} s")
    figs: dict[tuple[str, str], list[float]] = defaultdict(lambda: [0.0, 0.0, 0.0])
    for k, (g, vol, invol, ran) in b.items():
        if k in a:  # a thread that began or ended between the readings is left out
            _, v0, i0, r0 = a[k]
            f = figs[g]
            f[0] += (vol - v0) / steps
            f[1] += (invol - i0) / steps
            f[2] += (ran - r0) / 1e3 / steps
    return {"steps": steps, "episodes": e1 - e0, "figures": dict(figs)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog="The rest of the description is the module's "
                                 "docstring.")
    ap.add_argument("--build", action="append", type=harness.named_build,
                    help="NAME=BUILD, once or more (default: now=this interpreter); BUILD: "
                    + harness.BUILD_HELP)
    ap.add_argument("--condition", default="dgaps",
                    help="the runs' condition (default dgaps: the step alone)")
    ap.add_argument("--warm", type=float, default=12.0,
                    help="seconds from a run's start to its first reading (default 12)")
    ap.add_argument("--seconds", type=float, default=20.0,
                    help="seconds between a run's two readings (default 20)")
    ap.add_argument("--pairs", type=int, default=3, help="turns (default 3)")
    ap.add_argument("--out", type=Path, default=Path("switches-bench"),
                    help="folder for switches.csv and switches.json (default "
                    "./switches-bench)")
    args = ap.parse_args()
    builds = [harness.build(name, spec) for name, spec in
              (args.build or [("now", sys.executable)])]
    report = harness.Report(f"{args.condition}, 15 modules, T = 50, {args.pairs} turns, "
                            f"{args.seconds:g} s a run")
    rows = []
    for turn, order in harness.turns(builds, args.pairs):
        print(f"turn {turn + 1}:", flush=True)
        for b in order:
            r = measure(b, args.condition, args.warm, args.seconds)
            total = [sum(f[i] for f in r["figures"].values()) for i in range(3)]
            rx = r["figures"].get(("world", "rx"), [0, 0, 0])[2]
            print(f"  {b.name:10s} {r['episodes']} episodes: {total[0] + total[1]:.2f} "
                  f"switches a module-step ({total[1]:.2f} involuntary), "
                  f"{total[2]:.0f} CPU us ({total[2] / rx if rx else float('nan'):.2f}x the "
                  f"world's rx)", flush=True)
            for (role, thread), (vol, invol, cpu) in sorted(r["figures"].items()):
                rows.append({"turn": turn + 1, "build": b.name, "role": role,
                             "thread": thread, "voluntary": vol, "involuntary": invol,
                             "cpu_us": cpu, "episodes": r["episodes"]})
                if vol + invol >= 0.05 or cpu >= 1:
                    report.add(f"{b.name} {role} {thread}", "switches", vol + invol)
                    report.add(f"{b.name} {role} {thread}", "CPU us", cpu, ".1f")
            report.add(f"{b.name} all", "switches", total[0] + total[1])
            report.add(f"{b.name} all", "CPU us", total[2], ".1f")
            report.add(f"{b.name} all", "x world rx", total[2] / rx if rx else float("nan"))
    report.end()
    args.out.mkdir(parents=True, exist_ok=True)
    with open(args.out / "switches.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    (args.out / "switches.json").write_text(json.dumps(
        {"condition": args.condition, "pairs": args.pairs, "seconds": args.seconds,
         "builds": {b.name: b.python for b in builds}, "rows": rows}, indent=1))
    print(f"wrote {args.out}/switches.csv and switches.json")


if __name__ == "__main__":
    main()
