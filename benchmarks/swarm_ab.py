"""Two or more swarm builds or settings, in turns with the plain floor: which is faster.

    python benchmarks/swarm_ab.py --build base=/tmp/base/.venv/bin/python \\
        --build new=.venv/bin/python [--condition agree-all] [--episodes 60] [--pairs 3]
    python benchmarks/swarm_ab.py --build tcp=.venv/bin/python \\
        --build lowlatency=.venv/bin/python:--zenoh-config=ll.json5

A build is NAME=PYTHON, the interpreter of a virtual environment where that build is
installed (a git worktree of another commit, say), and after a colon, more options of
`swarm run`, comma-separated. The option ``+watch`` is the benchmark's own: a watcher
(``swarm watch``'s session, without the drawing) follows the run from its start, so
that the world and the modules send what a watcher is sent:

    python benchmarks/swarm_ab.py --build before=/tmp/base/.venv/bin/python \\
        --build unwatched=.venv/bin/python --build watched=.venv/bin/python:+watch

Each turn measures the plain floor (``floors.py``), then runs `swarm run` once per
build (15 modules, closed as shipped), each turn starting with the next build. The
summary gives, per build, the median and range over the turns of its step and
agreement round as ratios to the plain floor of the same turn, its episodes per
second, and the world's arbitration time a step (which holds a watcher's frame). A
report, not a test: it asserts nothing.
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
    python = os.path.abspath(python) if os.sep in python else python  # runs with cwd /
    return name, python, [o for o in more.split(",") if o]


# +watch: swarm watch's session, taking every message until the world goes
WATCHER = r"""
import sys, time
from agreeswarm.bus import connect
from agreeswarm.watch.command import Watcher
ep, name, config = sys.argv[1:4]
with connect("observer", name, connect=ep, mode="client", user_config=config,
             retry_for=60) as bus:
    w = Watcher(bus, name, timeout=60)
    heard = 0
    while w.seen.world_alive:
        heard += w.pump(0.25)
    print(heard, flush=True)
"""


def run(python: str, more: list[str], condition: str, episodes: int) -> dict:
    watch = "+watch" in more
    with tempfile.TemporaryDirectory() as d:
        ep, name = f"tcp/127.0.0.1:{free_port()}", f"ab{os.getpid()}"
        argv = [python, "-m", "agreeswarm.cli", "run", "--condition", condition, "--episodes",
                str(episodes), "--quiet", "--out", f"{d}/r", "--listen", ep, "--name", name,
                "--checkpoint-every", "0", *(o for o in more if o != "+watch")]
        t = time.perf_counter()
        # cwd /: the build is the interpreter's, not a checkout that happens to be here
        p = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                             start_new_session=True, cwd="/")
        watcher = None
        if watch:  # it joins before the first episode: the world waits for the modules
            creds = Path(f"{d}/r/credentials/observer.json5")
            while not creds.exists() and p.poll() is None:
                time.sleep(0.02)
            watcher = subprocess.Popen([python, "-c", WATCHER, ep, name, str(creds)],
                                       stdout=subprocess.PIPE, text=True,
                                       start_new_session=True, cwd="/")
        try:
            _, err = p.communicate(timeout=3600)
            heard = watcher.communicate(timeout=60)[0].strip() if watcher else None
        finally:
            for q in (p, watcher):
                if q is not None and q.poll() is None:
                    os.killpg(q.pid, 9)
        if p.returncode:
            raise SystemExit(f"{' '.join(argv)} failed:\n{err[-2000:]}")
        s = json.loads(Path(f"{d}/r/summary.json").read_text())
    s["command_s"] = time.perf_counter() - t
    s["heard"] = heard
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
        k = turn % len(a.build)  # each turn starts with the next build: no build always first
        for name, python, more in a.build[k:] + a.build[:k]:
            s = run(python, more, a.condition, a.episodes)
            step, rnd = s["mean_step_ms"], s.get("mean_round_ms") or 0.0
            arb = s["step_phases_ms"]["arbitrate"]  # the world's own work, a frame's included
            got[name].append((step / plain, rnd / plain, s["episodes_per_second"], arb))
            print(f"  {name:12s} step {step:.3f} ms ({step / plain:.2f}x plain), arbitrate "
                  f"{1e3 * arb:.0f} us"
                  + (f", round {rnd:.3f} ms ({rnd / plain:.2f}x plain)" if rnd else "")
                  + f", {s['episodes_per_second']:.2f} ep/s, command {s['command_s']:.1f} s"
                  + (f", the watcher heard {s['heard']} messages" if s["heard"] else ""),
                  flush=True)
    print(f"\nmedian [range] over {a.pairs} turns (loop now {python_loop_s():.2f} s):")
    for name, rows in got.items():
        def m(k, scale=1.0, fmt=".2f"):
            v = [scale * r[k] for r in rows]
            return f"{statistics.median(v):{fmt}} [{min(v):{fmt}}, {max(v):{fmt}}]"
        print(f"  {name:12s} step/plain {m(0)}" + (f", round/plain {m(1)}" if rows[0][1] else "")
              + f", episodes/s {m(2)}, arbitrate us {m(3, 1e3, '.0f')}")


if __name__ == "__main__":
    main()
