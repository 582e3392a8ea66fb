"""Two or more swarm builds or settings, in turns with the plain floor: which is faster.

    python benchmarks/swarm_ab.py --build base=/tmp/base/.venv/bin/python \\
        --build new=.venv/bin/python [--condition agree-all] [--episodes 60] [--pairs 3]
    python benchmarks/swarm_ab.py --build tcp=.venv/bin/python \\
        --build lowlatency=.venv/bin/python:--zenoh-config=ll.json5

A build is NAME=PYTHON, the interpreter of a virtual environment where that build is
installed (a git worktree of another commit, say), and after a colon, more options of
`swarm run`, comma-separated. Each turn measures the plain floor (``floors.py``), then
runs `swarm run` once per build (15 modules, closed as shipped); the summary gives, per
build, the median and range over the turns of its step and agreement round as ratios
to the plain floor of the same turn, and its episodes per second. A report, not a
test: it asserts nothing.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from floors import BY_NAME, fan_floor, free_port, python_loop_s  # noqa: E402


def build(text: str) -> tuple[str, str, list[str]]:
    name, _, rest = text.partition("=")
    python, _, more = rest.partition(":")
    if not name or not python:
        raise argparse.ArgumentTypeError(f"--build must be NAME=PYTHON[:OPTIONS], got {text!r}")
    return name, python, [o for o in more.split(",") if o]


def run(python: str, more: list[str], condition: str, episodes: int) -> dict:
    with tempfile.TemporaryDirectory() as d:
        argv = [python, "-m", "agreeswarm.cli", "run", "--condition", condition, "--episodes",
                str(episodes), "--quiet", "--out", f"{d}/r", "--listen",
                f"tcp/127.0.0.1:{free_port()}", "--name", f"ab{os.getpid()}",
                "--checkpoint-every", "0", *more]
        t = time.perf_counter()
        p = subprocess.run(argv, capture_output=True, text=True, start_new_session=True,
                           timeout=3600)
        if p.returncode:
            raise SystemExit(f"{' '.join(argv)} failed:\n{p.stderr[-2000:]}")
        s = json.loads(Path(f"{d}/r/summary.json").read_text())
    s["command_s"] = time.perf_counter() - t
    return s


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--build", type=build, action="append", required=True,
                    help="NAME=PYTHON[:OPTIONS], twice or more")
    ap.add_argument("--condition", default="dgaps")
    ap.add_argument("--episodes", type=int, default=60)
    ap.add_argument("--pairs", type=int, default=3)
    a = ap.parse_args()
    print(f"{a.condition}, {a.episodes} episodes a run; 20M-iteration Python loop "
          f"{python_loop_s():.2f} s", flush=True)
    got: dict[str, list[tuple]] = {name: [] for name, _, _ in a.build}
    for turn in range(a.pairs):
        plain = fan_floor(15, BY_NAME["plain"])
        print(f"turn {turn + 1}: plain floor {plain:.3f} ms", flush=True)
        for name, python, more in a.build:
            s = run(python, more, a.condition, a.episodes)
            step, rnd = s["mean_step_ms"], s.get("mean_round_ms") or 0.0
            got[name].append((step / plain, rnd / plain, s["episodes_per_second"]))
            print(f"  {name:12s} step {step:.3f} ms ({step / plain:.2f}x plain)"
                  + (f", round {rnd:.3f} ms ({rnd / plain:.2f}x plain)" if rnd else "")
                  + f", {s['episodes_per_second']:.2f} ep/s, command {s['command_s']:.1f} s",
                  flush=True)
    print(f"\nmedian [range] over {a.pairs} turns (loop now {python_loop_s():.2f} s):")
    for name, rows in got.items():
        def m(k):
            v = [r[k] for r in rows]
            return f"{statistics.median(v):.2f} [{min(v):.2f}, {max(v):.2f}]"
        print(f"  {name:12s} step/plain {m(0)}" + (f", round/plain {m(1)}" if rows[0][1] else "")
              + f", episodes/s {m(2)}")


if __name__ == "__main__":
    main()
