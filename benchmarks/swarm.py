"""Speed of the swarm beside the floors of its messages, measured in turns in one run.

    python benchmarks/swarm.py [--sizes 15,20,40] [--episodes 30] [--pairs 3] [--quick]
    python benchmarks/swarm.py --sizes 100 --episodes 5 --schemes flood   # issue 29's run

Each turn measures, for each N, the floors and every run, each turn starting with the
next of them (``benchmarks/harness.py``); the summary gives the median of each figure
over the turns and its range, with a 20-million-iteration Python loop's time before and
after. Printed:
- the plain floor (``floors.py``): one process, a router on TCP loopback, sends a
  40-byte message to each of N peer sessions and waits for their N replies; Zenoh's
  default config and runtime, one hop;
- the swarm's fan-out floor: the same with the swarm's settings (one hop, the
  modules' one-thread runtime, Bus's callback and queue);
- the round floor: every module exchanges a message with each lattice neighbour of
  the start rectangle through the router (an agreement round with no work), with
  the swarm's settings;
- for each N, `dgaps` and `agree-all` with each scheme in the closed swarm (as
  shipped), and the open one at N = 15: episodes per second, the mean timestep as a
  ratio to the plain floor and to the swarm's floor, the mean agreement round as a
  ratio to the plain floor and to the round floor, the end of an episode (ms), the
  messages sent again (a clean loopback should need none), the restarts, and the
  agreement bytes sent per episode (every agree/relay payload, heard by the observer).
  T is 50, and 100 at N = 100 (10x10, as issue 29 measures it).

A report, not a test: it asserts nothing.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import harness  # noqa: E402
from floors import BY_NAME, fan_floor  # noqa: E402
from harness import free_port, start, stop  # noqa: E402

ECHO = r"""
import sys
from agreeswarm import bus
from agreeswarm.bus.session import open_session
ep, name, i, peers = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4]
peers = [int(p) for p in peers.split(",") if p]
bus.use_lean_runtime()
with open_session(bus.session_config("client", connect=[ep]), "connect") as s:
    b = bus.Bus(s, bus.Keys(name))
    b.subscribe(f"swarm/{name}/module/{i}/**")
    print("ready", flush=True)
    early = {}
    while True:
        item = b.next(None)
        kind = item.key.split("/")[4]
        if kind == "stop":
            break
        if kind == "obs":  # a timestep: answer the world
            b.put(f"swarm/{name}/world/act/{i}", item.payload)
        elif kind == "agree":  # a neighbour ahead of me
            early[item.payload[0]] = early.get(item.payload[0], 0) + 1
        elif kind == "go":  # K rounds: a message to each neighbour, one from each
            for r in range(item.payload[0]):
                msg = bytes([r]) + bytes(39)
                for j in peers:
                    b.put(f"swarm/{name}/module/{j}/agree/{i}", msg)
                while early.get(r, 0) < len(peers):
                    x = b.next(None)
                    early[x.payload[0]] = early.get(x.payload[0], 0) + 1
                early.pop(r)
            b.put(f"swarm/{name}/world/done/{i}", item.payload)
    b.close()
"""
ROUNDS_PER_GO = 20


def neighbours(w: int, h: int) -> dict[int, list[int]]:
    out = {}
    for i in range(w * h):
        x, y = i % w, i // w
        out[i] = [j for j, ok in ((i - 1, x > 0), (i + 1, x < w - 1), (i - w, y > 0),
                                  (i + w, y < h - 1)) if ok]
    return out


PINGER = r"""
import json, statistics, sys, time
from agreeswarm import bus
from agreeswarm.bus.session import open_session
ep, name = sys.argv[1:3]
n, rounds, k = map(int, sys.argv[3:6])
with bus.session.router_runtime(n), \
        open_session(bus.session_config("router", listen=[ep]), "listen") as s:
    b = bus.Bus(s, bus.Keys(name))
    b.subscribe(f"swarm/{name}/world/**")
    print("listening", flush=True)
    sys.stdin.readline()  # every echo is there
    time.sleep(1.0)
    msg = b"x" * 40
    def fan(kind, payload):
        t0 = time.perf_counter()
        for i in range(n):
            s.put(f"swarm/{name}/module/{i}/{kind}", payload)  # go: not a kind of Bus's
        for _ in range(n):
            b.next(30.0)
        return time.perf_counter() - t0
    out = [fan("obs", msg) for _ in range(rounds + 50)][50:]
    go = [fan("go", bytes([k])) for _ in range(rounds // 10 + 5)][5:]
    for i in range(n):
        s.put(f"swarm/{name}/module/{i}/stop", b"")
    b.close()
print(json.dumps([statistics.median(out), statistics.median(go)]))
"""


THIS = harness.Build("this", sys.executable)
SHAPES = {15: ((5, 3), 50), 20: ((5, 4), 50), 40: ((8, 5), 50), 100: ((10, 10), 100)}


def floors(n: int, shape: tuple[int, int], rounds: int = 400) -> tuple[float, float]:
    """(fan-out floor ms, round floor ms), medians, with the swarm's settings: the sender
    is the router (as the world is), the N are clients with the swarm's Bus."""
    name, ep = f"floor{os.getpid()}", f"tcp/127.0.0.1:{free_port()}"
    nb = neighbours(*shape)
    ping = start([sys.executable, "-c", PINGER, ep, name, str(n), str(rounds),
                  str(ROUNDS_PER_GO)], stdout=subprocess.PIPE, stdin=subprocess.PIPE, text=True)
    echoes = []
    try:
        ping.stdout.readline()
        echoes = [start([sys.executable, "-c", ECHO, ep, name, str(i),
                         ",".join(map(str, nb[i]))], stdout=subprocess.PIPE, text=True)
                  for i in range(n)]
        for p in echoes:
            p.stdout.readline()
        out, _ = ping.communicate("go\n", timeout=600)
        fan, go = json.loads(out)
    finally:
        stop(ping, *echoes)
    return fan * 1e3, (go - fan) * 1e3 / ROUNDS_PER_GO


def agreement_bytes(out: Path, name: str, ep: str, closed: bool, stop_ev, total: list) -> None:
    """Sum the payloads of the agreement messages, as the observer hears them."""
    import zenoh

    from agreeswarm import bus
    path = out / "credentials" / "observer.json5"
    deadline = time.monotonic() + 120
    while closed and not path.exists() and time.monotonic() < deadline:
        time.sleep(0.1)
    conf = zenoh.Config.from_file(str(path)) if closed else \
        bus.session_config("client", connect=[ep])
    while True:  # the router comes up with the launcher
        try:
            session = zenoh.open(conf)
            break
        except zenoh.ZError:
            if stop_ev.is_set():
                return
            time.sleep(0.1)
    with session as s:
        def count(sample):
            total[0] += len(sample.payload.to_bytes())
        subs = [s.declare_subscriber(f"swarm/{name}/module/*/{k}/*", count)
                for k in ("agree", "relay", "counts")]
        stop_ev.wait()
        for x in subs:
            x.undeclare()


def swarm(n: int, condition: str, agreement: str, episodes: int, closed: bool) -> dict:
    """summary.json of a `swarm run`, the command's wall time, and the agreement bytes."""
    shape, steps = SHAPES[n]
    options = ["--modules", str(n), "--shape", f"{shape[0]}x{shape[1]}", "--steps", str(steps),
               "--episodes",
               str(episodes), "--condition", condition, "--agreement", agreement]
    with harness.Swarm(THIS, options + ([] if closed else ["--open", "--mode", "client"])) as run:
        stop_ev, total = threading.Event(), [0]
        t = threading.Thread(target=agreement_bytes, daemon=True,
                             args=(run.out, run.name, run.endpoint, closed, stop_ev, total))
        t.start()
        try:
            s = run.summary()
        finally:
            stop_ev.set()
            t.join(timeout=10)
    s["agreement_bytes_per_episode"] = total[0] / episodes
    return s


def runs(n: int, schemes: list[str], episodes: int) -> list[tuple[str, str, str, int, bool]]:
    """(label, condition, scheme, episodes, closed) of each run at N = ``n``: dgaps and
    agree-all with each scheme, closed; at 15 also both open. A scheme of a round a
    message (neighbour-average, pairwise) runs a fifth of the episodes."""
    out = [("dgaps", "neighbour-average", True), *(("agree-all", sch, True) for sch in schemes)]
    if n == 15:
        out += [("dgaps", "neighbour-average", False), ("agree-all", "flood", False)]
    rows = []
    for cond, sch, closed in out:
        slow = cond != "dgaps" and sch in ("neighbour-average", "pairwise")
        label = cond + ("" if cond == "dgaps" else f" {sch}") + ("" if closed else " (open)")
        rows.append((label, cond, sch, max(4, episodes // 5) if slow else episodes, closed))
    return rows


def one_size(report: harness.Report, turn: int, n: int, schemes: list[str],
             episodes: int) -> None:
    """Turn ``turn`` at N = ``n``: the floors and every run, from the turn's first arm."""
    arms = ["plain", "floors", *runs(n, schemes, episodes)]
    got = {}
    for arm in harness.rotated(arms, turn):
        if arm == "plain":
            got[arm] = fan_floor(n, BY_NAME["plain"])
        elif arm == "floors":
            got[arm] = floors(n, SHAPES[n][0])
        else:
            got[arm] = swarm(n, *arm[1:])
    plain, (fan, rnd) = got["plain"], got["floors"]
    for row, value in ((f"{n:3d} plain floor", plain), (f"{n:3d} swarm floor", fan),
                       (f"{n:3d} round floor", rnd)):
        report.add(row, "ms", value, ".3f")
    report.add(f"{n:3d} swarm floor", "step/plain", fan / plain)
    report.add(f"{n:3d} round floor", "round/plain", rnd / plain)
    print(f"\nturn {turn + 1}, {n} modules: plain floor {plain:.3f} ms, swarm floor "
          f"{fan:.3f} ms ({fan / plain:.2f}x plain), round floor {rnd:.3f} ms "
          f"({rnd / plain:.2f}x plain)", flush=True)
    for arm in arms[2:]:
        label, s = arm[0], got[arm]
        row = f"{n:3d} {label}"
        step = s["mean_step_ms"]
        report.add(row, "episodes/s", s["episodes_per_second"])
        report.add(row, "step/plain", step / plain)
        report.add(row, "step/swarm floor", step / fan)
        resent = sum(sum(s["recovered"][who]["resent"].values()) for who in ("world", "modules"))
        report.add(row, "end ms", s["mean_end_ms"], ".0f")
        report.add(row, "sent again", resent, ".0f")
        report.add(row, "restarts", len(s["restarts"]), ".0f")
        report.add(row, "start+stop s", s["command_s"] - s["wall_time_s"], ".1f")
        line = (f"  {label:30s} {s['episodes_per_second']:6.2f} ep/s; step "
                f"{step:.2f} ms ({step / plain:.2f}x plain, {step / fan:.2f}x swarm floor)")
        if s.get("mean_round_ms"):
            r = s["mean_round_ms"]
            report.add(row, "round/plain", r / plain)
            report.add(row, "round/round floor", r / rnd)
            line += (f"; round {r:.2f} ms ({r / plain:.2f}x plain, {r / rnd:.2f}x "
                     f"round floor), {s['agreement_rounds_mean']:.1f} rounds, "
                     f"{s['agreement_bytes_per_episode'] / 1e3:.1f} kB an episode")
        print(line + f"; command {s['command_s']:.1f} s", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", default="15,20,40")
    ap.add_argument("--episodes", type=int, default=30)
    ap.add_argument("--pairs", type=int, default=3, help="turns of floors and runs")
    ap.add_argument("--quick", action="store_true", help="15 modules, fewer schemes")
    ap.add_argument("--schemes", default="neighbour-average,pairwise,flood,flood-mean",
                    help="agree-all's schemes (dgaps always runs)")
    a = ap.parse_args()
    sizes = [15] if a.quick else [int(x) for x in a.sizes.split(",")]
    if any(n not in SHAPES for n in sizes):
        ap.error(f"--sizes: each of {', '.join(map(str, SHAPES))}")
    schemes = ["flood"] if a.quick else a.schemes.split(",")
    report = harness.Report(
        f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f} at start, "
        f"{a.pairs} turns; ZENOH_RUNTIME="
        f"{os.environ.get('ZENOH_RUNTIME', '(the swarm default)')}")
    for turn in range(a.pairs):
        for n in sizes:
            one_size(report, turn, n, schemes, a.episodes)
    report.end(f", load average {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
