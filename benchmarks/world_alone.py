"""The world server's own work a timestep, with no Zenoh and no modules: this build
against an earlier one, in turns, and this build with a watcher.

    python benchmarks/world_alone.py --baseline /tmp/base/.venv/bin/python [--pairs 3]

Each run is the world of 15 modules over ``tests/scripted.py``'s bus, whose modules
answer at once (``tests/test_world_server.py``'s), for ``--episodes`` episodes of
dgaps. Each build runs in its own interpreter (a virtual environment where it is
installed), from its own ``tests``. Printed, from each run's summary.json: the world's
arbitration a step (the moves; with a watcher, the frame built and handed to the bus
too) and its observing and sending a step. ``watched`` is this build with the bus
saying someone subscribes to every watch/ key. A report, not a test: it asserts
nothing.
"""
from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from floors import python_loop_s  # noqa: E402

CHILD = r"""
import json, sys, tempfile
from pathlib import Path
import agreeswarm
sys.path.insert(0, str(Path(agreeswarm.__file__).resolve().parent.parent / "tests"))
import test_world_server as T
from scripted import ScriptedBus, alive
from agreeswarm.bus import Keys
from agreeswarm.config import RunConfig
from agreeswarm.world_server.server import WorldServer
episodes, watched = int(sys.argv[1]), sys.argv[2] == "1"
T.N, T.E = 15, episodes
keys = Keys("alone")
bus = ScriptedBus(keys, respond=T.Modules(keys))
bus.watchers = watched
bus.inbox = [alive(keys, i) for i in range(15)]
cfg = RunConfig(modules=15, shape=(5, 3), steps=50, episodes=episodes, condition="dgaps")
with tempfile.TemporaryDirectory() as d:
    s = WorldServer(bus, cfg, Path(d), progress=False, timeout=30).run()
print(json.dumps({k: 1e3 * v for k, v in s["step_phases_ms"].items()}))
"""


def run(python: str, episodes: int, watched: bool) -> dict:
    r = subprocess.run([python, "-c", CHILD, str(episodes), "1" if watched else "0"],
                       capture_output=True, text=True, cwd="/")
    if r.returncode:
        sys.exit(f"{python} failed:\n{r.stderr[-2000:]}")
    return json.loads(r.stdout.strip().splitlines()[-1])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--baseline", required=True, metavar="PYTHON",
                   help="the interpreter of a virtual environment with the earlier build")
    p.add_argument("--python", default=sys.executable,
                   help="this build's interpreter (default: the one running this)")
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--pairs", type=int, default=3)
    a = p.parse_args()
    runs = [("before", a.baseline, False), ("unwatched", a.python, False),
            ("watched", a.python, True)]
    print(f"15 modules, T = 50, {a.episodes} episodes of dgaps a run, {a.pairs} turns; "
          f"20M-iteration Python loop {python_loop_s():.2f} s", flush=True)
    got: dict[str, list[dict]] = {name: [] for name, _, _ in runs}
    for turn in range(a.pairs):
        k = turn % len(runs)  # each turn starts with the next run
        for name, python, watched in runs[k:] + runs[:k]:
            got[name].append(run(python, a.episodes, watched))
            r = got[name][-1]
            print(f"turn {turn + 1}: {name:9s} arbitrate {r['arbitrate']:6.1f} us, observe "
                  f"and send {r['observe_and_send']:6.1f} us a step", flush=True)
    print(f"\nmedian [range] over {a.pairs} turns (loop now {python_loop_s():.2f} s):")
    for name, rows in got.items():
        def m(key):
            v = [r[key] for r in rows]
            return f"{statistics.median(v):.1f} [{min(v):.1f}, {max(v):.1f}]"
        print(f"  {name:9s} arbitrate {m('arbitrate')} us, observe and send "
              f"{m('observe_and_send')} us")
    for name in ("unwatched", "watched"):
        d = [r["arbitrate"] - b["arbitrate"] for r, b in zip(got[name], got[
            "before" if name == "unwatched" else "unwatched"])]
        print(f"  {name} - {'before' if name == 'unwatched' else 'unwatched'}, turn by turn: "
              f"arbitrate {statistics.median(d):+.1f} us [{min(d):+.1f}, {max(d):+.1f}]")


if __name__ == "__main__":
    main()
