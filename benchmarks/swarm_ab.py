"""Two or more swarm builds or settings, in turns with the plain floor: which is faster.

    python benchmarks/swarm_ab.py --build base=/tmp/base/.venv/bin/python \\
        --build new=.venv/bin/python [--condition agree-all] [--episodes 60] [--pairs 3]
    python benchmarks/swarm_ab.py --build tcp=.venv/bin/python \\
        --build lowlatency=.venv/bin/python:--zenoh-config=ll.json5

A build is NAME=BUILD: the interpreter of a virtual environment where that build is
installed (a git worktree of another commit, say), or a commit (``base=HEAD~1``: a
worktree with a venv of its own, made for the run and removed after); and after a
colon, more options of `swarm run`, comma-separated. The option ``+watch`` is the
benchmark's own: a watcher (``swarm watch``'s session, without the drawing) follows
the run from its start, so that the world and the modules send what a watcher is sent:

    python benchmarks/swarm_ab.py --build before=/tmp/base/.venv/bin/python \\
        --build unwatched=.venv/bin/python --build watched=.venv/bin/python:+watch

Each turn measures the plain floor (``floors.py``) and runs `swarm run` once per
build (15 modules, closed as shipped), each turn starting with the next of them
(``benchmarks/harness.py``). The summary gives, per build, the median [min, max] over
the turns of its step and agreement round as ratios to the plain floor of the same
turn, its episodes per second, the world's arbitration time a step (which holds a
watcher's frame), the end of an episode (ms) and its rounds, and the CPU-seconds of
every process of the run, with a 20-million-iteration Python loop's time before and after. A
report, not a test: it asserts nothing.
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import harness  # noqa: E402
from floors import BY_NAME, fan_floor  # noqa: E402


def build(text: str) -> tuple[str, str, list[str]]:
    """NAME=BUILD[:OPTIONS] as (name, build, options)."""
    name, _, rest = text.partition("=")
    spec, _, more = rest.partition(":")
    if not name or not spec:
        raise argparse.ArgumentTypeError(f"--build must be NAME=BUILD[:OPTIONS], got {text!r}")
    return name, harness.build_spec(spec), [o for o in more.split(",") if o]


# +watch: swarm watch's session, taking every message until the world goes
WATCHER = r"""
import sys, time
from agreeswarm.bus import connect
try:
    from agreeswarm.cli.watch.command import Watcher
except ImportError:  # a build from before the layers (issue 38)
    from agreeswarm.watch.command import Watcher
try:
    from agreeswarm.bus import observer
except ImportError:  # a build from before the launch record (issue 38)
    observer = None
ep, name, config = sys.argv[1:4]
session = connect("observer", observer(name, ep, config, 60)) if observer else \
    connect("observer", name, connect=ep, mode="client", user_config=config, retry_for=60)
with session as bus:
    w = Watcher(bus, name, timeout=60)
    heard = 0
    while w.seen.world_alive:
        heard += w.pump(0.25)
    print(heard, flush=True)
"""


def watcher(b: harness.Build, run: harness.Swarm) -> subprocess.Popen:
    """+watch: it joins before the first episode (the world waits for the modules)."""
    creds = run.out / "credentials" / "observer.json5"
    while not creds.exists() and run.proc.poll() is None:
        time.sleep(0.02)
    return b.popen(["-c", WATCHER, run.endpoint, run.name, str(creds)],
                   stdout=subprocess.PIPE, text=True)


def run(b: harness.Build, more: list[str], condition: str, episodes: int) -> dict:
    options = ["--condition", condition, "--episodes", str(episodes),
               *(o for o in more if o != "+watch")]
    with harness.Swarm(b, options) as swarm:
        w = watcher(b, swarm) if "+watch" in more else None
        try:
            s = swarm.summary()
            s["heard"] = w.communicate(timeout=60)[0].strip() if w else None
        finally:
            harness.stop(w)
    return s


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--build", type=build, action="append", required=True,
                    help="NAME=BUILD[:OPTIONS], twice or more; BUILD: " + harness.BUILD_HELP)
    ap.add_argument("--condition", default="dgaps")
    ap.add_argument("--episodes", type=int, default=60)
    ap.add_argument("--pairs", type=int, default=3)
    a = ap.parse_args()
    builds = [(harness.build(name, spec), more) for name, spec, more in a.build]
    for b, _ in builds:
        b.check("agreeswarm.world_server", "agreeswarm.module_node")
    report = harness.Report(f"{a.condition}, {a.episodes} episodes a run, {a.pairs} turns")
    for turn, order in harness.turns(["plain", *builds], a.pairs):
        got = {}
        for arm in order:
            if arm == "plain":
                got["plain"] = fan_floor(15, BY_NAME["plain"])
            else:
                got[arm[0].name] = run(*arm, a.condition, a.episodes)
        plain = got["plain"]
        print(f"turn {turn + 1}: plain floor {plain:.3f} ms", flush=True)
        for b, _ in builds:
            one_build(report, b.name, got[b.name], plain)
    report.end()


def one_build(report: harness.Report, name: str, s: dict, plain: float) -> None:
    """A turn's figures of build ``name``: its summary ``s`` beside the plain floor."""
    step, rnd = s["mean_step_ms"], s.get("mean_round_ms") or 0.0
    arb = s["step_phases_ms"]["arbitrate"]  # the world's own work, a frame's included
    report.add(name, "step/plain", step / plain)
    if rnd:
        report.add(name, "round/plain", rnd / plain)
    report.add(name, "episodes/s", s["episodes_per_second"])
    report.add(name, "arbitrate us", 1e3 * arb, ".0f")
    if s.get("mean_end_ms"):
        report.add(name, "end ms", s["mean_end_ms"], ".0f")
        report.add(name, "rounds", s["agreement_rounds_mean"], ".1f")
    report.add(name, "CPU s", s["cpu_s"], ".1f")
    print(f"  {name:12s} step {step:.3f} ms ({step / plain:.2f}x plain), arbitrate "
          f"{1e3 * arb:.0f} us"
          + (f", round {rnd:.3f} ms ({rnd / plain:.2f}x plain), end {s['mean_end_ms']:.0f} ms"
             f" ({s['agreement_rounds_mean']:.1f} rounds)" if rnd else "")
          + f", {s['cpu_s']:.1f} CPU-s"
          + f", {s['episodes_per_second']:.2f} ep/s, command {s['command_s']:.1f} s"
          + (f", the watcher heard {s['heard']} messages" if s["heard"] else ""),
          flush=True)


if __name__ == "__main__":
    main()
