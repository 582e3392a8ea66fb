"""A module node's own Python per module-step, with no Zenoh: for one or more builds in
turns.

    python benchmarks/module_python.py --build before=HEAD~3 --build now=.venv/bin/python \\
        [--episodes 60] [--pairs 5]

Each arm runs a module node (module 0 of 15, dgaps, T = 50) in a process of its own,
through a bus that hands it the world's messages at once, made before the clock starts
(an obs for each act, an end after the last step): decoding and checking, filing, the
phase machine, the choice of an action, encoding its answer, and each episode's saved
state. Its CPU-seconds from the end of episode 1 to the end of episode E - 1 (start-up,
the compile and the first episode left out), over those steps, is what the module's
Python costs a step. Beside `cpu.py`'s CPU per module-step of a whole swarm (every process:
Zenoh, the kernel, the router), it says how much of a step our Python is. A report, not a
test: it asserts nothing.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import harness  # noqa: E402

# what each arm runs (python -c), with E as its argument: one JSON line, us a step
CHILD = r'''
import json, sys, tempfile, time
from pathlib import Path
from agreeswarm.bus import Item, Keys, decode, encode
from agreeswarm.bus.resend import RELIABLE
from agreeswarm.module_node.node import ModuleNode
from agreeswarm.module_node.state import ModuleStates
from agreeswarm.rules.config import RunConfig

E, T, N, RUN = int(sys.argv[1]), 50, 15, "0123456789abcdef"
K = Keys("bench")
cfg = RunConfig(modules=N, shape=(5, 3), steps=T, episodes=E, condition="dgaps").resolved()
config = encode("config", RUN, config=cfg.to_dict(), deadline=5.0, timeout=60.0, keys=[],
                checkpoint_every=0)

def item(kind, dst=None, src=None, **fields):
    if src is not None:
        fields["src"] = src
    return Item(K.of(kind, dst=dst, src=src), encode(kind, RUN, **fields))

obs = {(e, t): item("obs", dst=0, e=e, g=0, t=t, o=(t % 5) * 17, dx=1 if t else 0,
                    missed=False, links=[]) for e in range(E) for t in range(T)}
ends = [item("end", dst=0, e=e, g=0, R=3.0, mean=None, dx=1, missed=False, links=[])
        for e in range(E)]
ACT, DONE, READY, THETA = (K.of(k, src=0) for k in ("act", "done", "ready", "theta"))
at = {"e": 0, "t": 0, "cpu": []}

class Bus:
    """The world and the 14 others, as module 0 hears them: every answer at once."""
    keys, traffic = K, {}
    def __init__(self):
        self.inbox = [Item(K.alive_world, None, alive=True), item("hello", e=0, g=0)] + \
            [item("ping", src=j, g=0) for j in range(1, N)]
    def timer(self, kind):
        return RELIABLE.timer()
    def query(self, key, timeout):
        return [config]
    ask = query
    def declare(self, keys):
        pass
    def watch(self, key):
        pass
    subscribe = token = serve = watch
    def watched(self, key):
        return False
    def close(self):
        pass
    def put(self, key, payload, tag=None):
        if key == ACT:
            at["t"] += 1
            self.inbox.append(obs[(at["e"], at["t"])] if at["t"] < T else ends[at["e"]])
        elif key == DONE:
            if at["e"] in (1, E - 1):
                at["cpu"].append(time.process_time())
            at["e"], at["t"] = at["e"] + 1, 0
            if at["e"] < E:
                self.inbox.append(obs[(at["e"], 0)])
        elif key == READY and not at.get("go") and len(decode("ready", payload).heard) == N - 1:
            at["go"] = True
            self.inbox.append(obs[(0, 0)])
        elif key == THETA:
            self.inbox.append(item("bye"))
    def next(self, timeout):
        return self.inbox.pop(0) if self.inbox else None

with tempfile.TemporaryDirectory() as d:
    ModuleNode(Bus(), 0, timeout=60.0, states=ModuleStates(Path(d) / "m0", 0)).run()
c0, c1 = at["cpu"]
print(json.dumps(1e6 * (c1 - c0) / ((E - 2) * T)))
'''


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--build", type=harness.named_build, action="append", metavar="NAME=BUILD",
                    help="once or more (default: now=this interpreter); BUILD: "
                         + harness.BUILD_HELP)
    ap.add_argument("--episodes", type=int, default=60, help="E, at least 4 (default 60)")
    ap.add_argument("--pairs", type=int, default=5, help="turns (default 5)")
    a = ap.parse_args()
    if a.episodes < 4:
        ap.error("--episodes must be at least 4")
    builds = [harness.build(name, spec) for name, spec in (a.build or [("now", sys.executable)])]
    for b in builds:
        b.check("agreeswarm.module_node")
    report = harness.Report(f"a module node's Python a step, no Zenoh (dgaps, T = 50, "
                            f"episodes 2..{a.episodes - 1} of {a.episodes}), {a.pairs} turns")
    for turn, order in harness.turns(builds, a.pairs):
        got = {b.name: b.json(CHILD, str(a.episodes)) for b in order}
        print(f"turn {turn + 1}: " + ", ".join(f"{b.name} {got[b.name]:.1f}" for b in builds)
              + " CPU us a module-step", flush=True)
        for b in builds:
            report.add(b.name, "CPU us/step", got[b.name], ".1f")
            if b is not builds[0]:
                report.add(b.name, f"/ {builds[0].name}", got[b.name] / got[builds[0].name])
    report.end()


if __name__ == "__main__":
    main()
