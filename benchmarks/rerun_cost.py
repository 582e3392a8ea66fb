"""What a Rerun recording and the web viewer cost: the engine with ``--rerun`` beside the
engine without; the swarm unwatched beside the swarm recording or watched over the web.

    python benchmarks/rerun_cost.py [--episodes 3000] [--pairs 5]
    python benchmarks/rerun_cost.py --swarm [--condition dgaps] [--episodes 150] \\
        [--pairs 3] [--browser]

The engine: each turn runs ``simulate()`` (the path of ``swarm sim``, with an output
folder) once without run.rrd and once with it (``--rerun 100``: the curve, and the
lattice step by step every 100 episodes), each turn starting with the other
(``benchmarks/harness.py``), for dgaps (the fastest condition: the largest share for
the recording) and agree-all with flood. Printed: episodes per second of each, and per
condition the median [min, max] over the turns of both speeds and of the speed with the
recording as a fraction of the speed without; and the same fraction of the episodes a
second of CPU time (the process's, every thread's, the whole call's: Rerun encodes and
writes on threads of its own), which the other work on a shared machine moves less.

The swarm (``--swarm``): each turn runs `swarm run` (15 modules, closed as shipped) as
``unwatched``; as ``rerun`` (``--rerun 100``: the world writes run.rrd, and the modules
send it their books each episode); as ``web``, followed by ``swarm watch RUN --web`` from
its start, with a viewer that draws nothing (``rerun URL --save FILE``, Rerun's own
client) reading the whole stream, so that the frames and the books are sent, recorded
and served; and with ``--browser`` as ``browser``, the viewer in headless Chromium
(tests/browser.py), drawing on the same two cores with its CPU renderer. In every arm a
listener of the episodes alone (one message an episode) gives each episode's mean step;
the figure is the mean over the episodes after the first third (by then each viewer is
connected: the run waits for it), as a ratio to the unwatched run's of the same turn.
The world alone (``--world``): the world server of 15 modules over ``tests/scripted.py``'s
bus, whose modules answer at once (as ``benchmarks/world_alone.py`` runs it), for dgaps,
without and with ``--rerun 100``, each in an interpreter of its own, in turns: the
world's CPU time a step (its process's, every thread's, the whole run's, the imports
aside: rerun-sdk's takes a second or so, once, while a swarm assembles) and its
arbitration a step. What the recording costs the world, apart from the
machine's other work and from the messages the modules send it.

Each way a 20-million-iteration Python loop's time is printed before and after. A
report, not a test: it asserts nothing.
"""
from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from urllib.parse import unquote

from agreeswarm import RunConfig, simulate

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent / "tests"))  # the headless browser
import harness  # noqa: E402

CONDITIONS = (("dgaps", "neighbour-average"), ("agree-all", "flood"))
EVERY = 100  # --rerun's K


def speed(cfg: RunConfig, rerun: int | None) -> tuple[float, float]:
    """(episodes a second of the run's wall time, as summary.json has it; episodes a
    second of this process's CPU time, every thread's, over the whole call: what the
    recording costs, whatever else runs on the machine)."""
    with tempfile.TemporaryDirectory() as d:
        cpu = time.process_time()
        s = simulate(cfg, Path(d) / "run", rerun=rerun, plot=False).summary
        cpu = time.process_time() - cpu
    return cfg.episodes / s["wall_time_s"], cfg.episodes / cpu


def engine(episodes: int, pairs: int) -> None:
    cfgs = [RunConfig(condition=c, agreement=s, episodes=episodes, seed=1)
            for c, s in CONDITIONS]
    for cfg in cfgs:  # compiled, and rerun-sdk imported, before the turns
        speed(RunConfig(condition=cfg.condition, agreement=cfg.agreement, episodes=64), EVERY)
    report = harness.Report(f"15 modules, T = 50, {episodes} episodes a run, {pairs} turns")
    for turn, order in harness.turns((None, EVERY), pairs):
        for cfg in cfgs:
            got = {k: speed(cfg, k) for k in order}
            (wall0, cpu0), (wall1, cpu1) = got[None], got[EVERY]
            report.add(cfg.condition, "without ep/s", wall0, ".0f")
            report.add(cfg.condition, "with ep/s", wall1, ".0f")
            report.add(cfg.condition, "with / without", wall1 / wall0, ".3f")
            report.add(cfg.condition, "CPU: with / without", cpu1 / cpu0, ".3f")
            print(f"turn {turn + 1}: {cfg.condition:9s} without {wall0:7.0f} ep/s, with "
                  f"{wall1:7.0f} ep/s: {wall1 / wall0:.3f}; a CPU second: {cpu0:6.0f} and "
                  f"{cpu1:6.0f} episodes: {cpu1 / cpu0:.3f}", flush=True)
    report.end()


# each episode's mean step, as the world tells watchers: a listener of the episodes alone
EPISODES = r"""
import sys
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
    w.unfollow("frame")
    w.unfollow("status")
    steps = {}
    while w.seen.world_alive:
        w.pump(0.25)
        if w.seen.last is not None:
            steps[w.seen.last.e] = w.seen.last.step_ms
    print(" ".join(f"{steps[e]!r}" for e in sorted(steps)), flush=True)
"""


def credentials(run: harness.Swarm) -> Path:
    creds = run.out / "credentials" / "observer.json5"
    while not creds.exists() and run.proc.poll() is None:
        time.sleep(0.02)
    return creds


def viewer(b: harness.Build, run: harness.Swarm, kind: str, tmp: Path):
    """``swarm watch RUN --web`` and its viewer (``rerun --save``, or Chromium): the
    processes to stop, and the browser to close."""
    from agreeswarm.cli.watch.web import viewers
    credentials(run)
    web = b.popen(["-m", "agreeswarm.cli", "watch", str(run.out), "--web",
                   str(harness.free_port())], stdout=subprocess.PIPE, text=True)
    line = web.stdout.readline()
    if "open http" not in line:
        sys.exit(f"swarm watch --web said no URL: {line!r}")
    url = line.split("open ", 1)[1].strip()
    grpc = unquote(url.split("?url=", 1)[1])
    port = int(grpc.rsplit(":", 1)[1].split("/")[0])
    if kind == "web":
        rerun = shutil.which("rerun") or str(Path(sys.executable).with_name("rerun"))
        procs = [web, harness.start([rerun, grpc, "--save", str(tmp / "seen.rrd")],
                                    stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
        browser = None
    else:
        from browser import Browser
        procs, browser = [web], Browser()
        browser.open(url)
    while not viewers(port) and run.proc.poll() is None:
        time.sleep(0.1)
    return procs, browser


def one_run(b: harness.Build, arm: str, condition: str, episodes: int) -> list[float]:
    """Each episode's mean step (ms) of one `swarm run` as ``arm``."""
    options = ["--condition", condition, "--episodes", str(episodes)]
    options += ["--rerun", str(EVERY)] if arm == "rerun" else []
    procs, browser = [], None
    with tempfile.TemporaryDirectory() as d, harness.Swarm(b, options) as run:
        try:
            listener = b.popen(["-c", EPISODES, run.endpoint, run.name, str(credentials(run))],
                               stdout=subprocess.PIPE, text=True)
            procs.append(listener)
            if arm in ("web", "browser"):
                more, browser = viewer(b, run, arm, Path(d))
                procs += more
            run.summary()
            steps = [float(v) for v in listener.communicate(timeout=120)[0].split()]
        finally:
            if browser is not None:
                browser.close()
            harness.stop(*procs)
    return steps


def swarm(condition: str, episodes: int, pairs: int, browser: bool) -> None:
    b = harness.build("this", sys.executable)
    b.check("agreeswarm.world_server", "agreeswarm.module_node")
    arms = ["unwatched", "rerun", "web", *(["browser"] if browser else [])]
    report = harness.Report(f"{condition}, 15 modules, {episodes} episodes a run (the step "
                            f"from episode {episodes // 3} on), {pairs} turns")
    for turn, order in harness.turns(arms, pairs):
        got = {arm: one_run(b, arm, condition, episodes) for arm in order}
        mean = {arm: sum(v[episodes // 3:]) / len(v[episodes // 3:]) for arm, v in got.items()}
        print(f"turn {turn + 1}: " + ", ".join(
            f"{arm} {mean[arm]:.3f} ms ({mean[arm] / mean['unwatched']:.3f}x)" for arm in arms),
            flush=True)
        for arm in arms:
            report.add(arm, "step ms", mean[arm], ".3f")
            report.add(arm, "/ unwatched", mean[arm] / mean["unwatched"], ".3f")
    report.end()


WORLD = r"""
import json, resource, sys, tempfile, time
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
episodes, rerun = int(sys.argv[1]), None if sys.argv[2] == "none" else int(sys.argv[2])
T.N, T.E = 15, episodes
keys = Keys("alone")
bus = ScriptedBus(keys, respond=T.Modules(keys))
bus.inbox = [alive(keys, i) for i in range(15)]
cfg = RunConfig(modules=15, shape=(5, 3), steps=50, episodes=episodes, condition="dgaps")
def cpu():
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime
if rerun is not None:  # a second or so, once, while a swarm assembles: not a step's
    import importlib
    for m in ("pyarrow", "rerun", "rerun.blueprint"):
        importlib.import_module(m)
with tempfile.TemporaryDirectory() as d:
    c0 = cpu()
    s = WorldServer(bus, cfg, Files(Path(d), quiet=True, rerun=rerun),
                    defaults("world", timeout=30)).run() if Files else \
        WorldServer(bus, cfg, Path(d), progress=False, timeout=30, rerun=rerun).run()
    c = cpu() - c0
print(json.dumps({"cpu_step_us": 1e6 * c / (episodes * 50),
                  "arbitrate_us": 1e3 * s["step_phases_ms"]["arbitrate"]}))
"""


def world(episodes: int, pairs: int) -> None:
    import json
    report = harness.Report(f"the world alone, 15 modules, dgaps, {episodes} episodes a run, "
                            f"{pairs} turns")
    for turn, order in harness.turns(("none", str(EVERY)), pairs):
        got = {}
        for arm in order:
            r = subprocess.run([sys.executable, "-c", WORLD, str(episodes), arm],
                               capture_output=True, text=True, timeout=3600)
            if r.returncode:
                sys.exit(f"the world alone ({arm}) failed:\n{r.stderr[-2000:]}")
            got[arm] = json.loads(r.stdout.strip().splitlines()[-1])
        off, on = got["none"], got[str(EVERY)]
        for name, v in (("without", off), ("with", on)):
            report.add(name, "CPU a step us", v["cpu_step_us"], ".0f")
            report.add(name, "arbitrate us", v["arbitrate_us"], ".1f")
        report.add("with / without", "CPU a step us", on["cpu_step_us"] / off["cpu_step_us"],
                   ".3f")
        print(f"turn {turn + 1}: CPU a step {off['cpu_step_us']:.0f} us without, "
              f"{on['cpu_step_us']:.0f} us with ({on['cpu_step_us'] / off['cpu_step_us']:.3f}x)"
              f"; arbitrate {off['arbitrate_us']:.1f} and {on['arbitrate_us']:.1f} us",
              flush=True)
    report.end()


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--episodes", type=int, default=None,
                   help="a run's episodes (default 3000; with --swarm 150)")
    p.add_argument("--pairs", type=int, default=None, help="turns (default 5; --swarm 3)")
    p.add_argument("--swarm", action="store_true", help="the swarm's arms instead")
    p.add_argument("--world", action="store_true", help="the world alone, over a scripted bus")
    p.add_argument("--condition", default="dgaps", help="--swarm's condition (default dgaps)")
    p.add_argument("--browser", action="store_true",
                   help="--swarm: also the viewer in headless Chromium, on the same cores")
    a = p.parse_args()
    if a.world:
        world(a.episodes or 300, a.pairs or 5)
    elif a.swarm:
        swarm(a.condition, a.episodes or 150, a.pairs or 3, a.browser)
    else:
        engine(a.episodes or 3000, a.pairs or 5)


if __name__ == "__main__":
    main()
