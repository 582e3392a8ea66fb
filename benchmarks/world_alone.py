"""The world server's own work a timestep, with no Zenoh and no modules: this build
against an earlier one, in turns, and this build with a watcher.

    python benchmarks/world_alone.py --baseline BUILD [--pairs 3]

BUILD is the interpreter of a virtual environment where the earlier build is installed
(``/tmp/base/.venv/bin/python``), or a commit (a worktree with a venv of its own, made
for the run and removed after); ``--python`` names this build the same way.

Each run is the world of 15 modules over ``tests/scripted.py``'s bus, whose modules
answer at once (``tests/test_world_server.py``'s), for ``--episodes`` episodes of
dgaps. Each build runs in its own interpreter, from its own ``tests``, in turns, each
turn starting with the next run (``benchmarks/harness.py``). Printed, from each run's
summary.json: the world's arbitration a step (the moves; with a watcher, the frame
built and handed to the bus too) and its observing and sending a step; then their
median [min, max] over the turns, and the differences turn by turn, with a
20-million-iteration Python loop's time before and after. ``watched`` is this build
with the bus saying someone subscribes to every watch/ key. A report, not a test: it
asserts nothing.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import harness  # noqa: E402

CHILD = r"""
import json, sys, tempfile
from pathlib import Path
import agreeswarm
sys.path.insert(0, str(Path(agreeswarm.__file__).resolve().parent.parent / "tests"))
import test_world_server as T
from scripted import ScriptedBus, alive
from agreeswarm.bus import Keys
from agreeswarm import RunConfig
try:
    from agreeswarm.files.run_files import Files
    from agreeswarm.swarm.swarm_settings import defaults
except ImportError:  # a build from before the launch record (issue 38): keywords
    Files = None
from agreeswarm.world_server.server import WorldServer
episodes, watched = int(sys.argv[1]), sys.argv[2] == "1"
T.N, T.E = 15, episodes
keys = Keys("alone")
bus = ScriptedBus(keys, respond=T.Modules(keys))
bus.watchers = watched
bus.inbox = [alive(keys, i) for i in range(15)]
cfg = RunConfig(modules=15, shape=(5, 3), steps=50, episodes=episodes, condition="dgaps")
with tempfile.TemporaryDirectory() as d:
    s = WorldServer(bus, cfg, Files(Path(d), quiet=True), defaults("world", timeout=30)).run() \
        if Files else WorldServer(bus, cfg, Path(d), progress=False, timeout=30).run()
print(json.dumps({k: 1e3 * v for k, v in s["step_phases_ms"].items()}))
"""


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--baseline", type=harness.build_spec, required=True, metavar="BUILD",
                   help="the earlier build: " + harness.BUILD_HELP)
    p.add_argument("--python", type=harness.build_spec, default=sys.executable,
                   metavar="BUILD", help="this build (default: the interpreter running this)")
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--pairs", type=int, default=3)
    a = p.parse_args()
    before, this = harness.build("before", a.baseline), harness.build("this", a.python)
    for b in (before, this):
        b.check("agreeswarm.world_server")
    runs = [("before", before, False), ("unwatched", this, False), ("watched", this, True)]
    report = harness.Report(f"15 modules, T = 50, {a.episodes} episodes of dgaps a run, "
                            f"{a.pairs} turns")
    for turn, order in harness.turns(runs, a.pairs):
        got = {name: b.json(CHILD, str(a.episodes), "1" if watched else "0")
               for name, b, watched in order}
        for name, _, _ in runs:
            r = got[name]
            report.add(name, "arbitrate us", r["arbitrate"], ".1f")
            report.add(name, "observe and send us", r["observe_and_send"], ".1f")
            print(f"turn {turn + 1}: {name:9s} arbitrate {r['arbitrate']:6.1f} us, observe "
                  f"and send {r['observe_and_send']:6.1f} us a step", flush=True)
        for name, than in (("unwatched", "before"), ("watched", "unwatched")):
            report.add(f"{name} - {than}, turn by turn", "arbitrate us",
                       got[name]["arbitrate"] - got[than]["arbitrate"], "+.1f")
    report.end()


if __name__ == "__main__":
    main()
