"""The swarm's episode time against the delay and loss of its links, beside a model of it.

    python benchmarks/network.py [--delays 0,1,5,20] [--losses 0,1,5] [--episodes 3]
                                 [--pairs 3]

For each delay (ms, each way, on every module host's link) and loss (%, of the packets
leaving either end of every link), on the network bed of tests/netbed.py (root, network
namespaces, nftables): 15 modules on 3 hosts, `agree-all` with `flood`, T = 20; the
world is the router. It prints the mean episode time and the agreement rounds, and the
model: (T + rounds) x the expected slowest of N round trips, where the round trips are
measured on the same links by a probe (one process beside the router, one on a module
host, 200 round trips of 40 bytes) and the slowest of N is drawn from them. Each setting
runs in turns with a clean one (no delay, no loss): the ratio of their episode times is
what the machine's drift leaves alone.

A report, not a test: it asserts nothing. Give a 20-million-iteration Python loop's
time beside it: this machine's speed drifts.
"""
from __future__ import annotations

import argparse
import json
import random
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).parent
sys.path.insert(0, str(HERE.parent / "tests"))
from netbed import NetBed  # noqa: E402

PY = sys.executable
ROUTER, PROXY = 7447, 7500
N, HOSTS, T = 15, 3, 20
PROBE = r"""
import json, queue, sys, time, zenoh
role, ep, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
c = zenoh.Config()
for k, v in (("mode", "client"), ("scouting/multicast/enabled", False), ("connect/endpoints", [ep])):
    c.insert_json5(k, json.dumps(v))
with zenoh.open(c) as s:
    q = queue.SimpleQueue()
    if role == "echo":
        pub = s.declare_publisher("probe/back")
        s.declare_subscriber("probe/go", lambda x: pub.put(x.payload.to_bytes()))
        print("ready", flush=True)
        time.sleep(3600)
    pub = s.declare_publisher("probe/go")
    s.declare_subscriber("probe/back", lambda x: q.put(x.payload.to_bytes()))
    time.sleep(1.0)
    out = []
    for i in range(n):
        b = i.to_bytes(4, "big") + bytes(36)
        t0 = time.perf_counter()
        pub.put(b)
        while q.get(timeout=30) != b:
            pass
        out.append(time.perf_counter() - t0)
    print(json.dumps(out))
"""


def loop_time() -> float:
    t = time.perf_counter()
    for _ in range(20_000_000):
        pass
    return time.perf_counter() - t


def round_trips(bed: NetBed, port: int, n: int = 200) -> list[float]:
    """Round trips world side <-> module host 0, through its link (and proxy)."""
    router = bed.start(bed.router, [PY, "-c", "import json,time,zenoh\nc=zenoh.Config()\n"
                                    "c.insert_json5('mode','\"router\"')\n"
                                    "c.insert_json5('scouting/multicast/enabled','false')\n"
                                    f"c.insert_json5('listen/endpoints','[\"tcp/0.0.0.0:{ROUTER}\"]')\n"
                                    "s=zenoh.open(c)\nprint('ready',flush=True)\ntime.sleep(3600)"],
                       stdout=subprocess.PIPE, text=True)
    router.stdout.readline()
    echo = bed.start(bed.hosts[0], [PY, "-c", PROBE, "echo", f"tcp/{bed.router_ip(0)}:{port}",
                                    "0"], stdout=subprocess.PIPE, text=True)
    echo.stdout.readline()
    ping = bed.start(bed.router, [PY, "-c", PROBE, "ping", f"tcp/127.0.0.1:{ROUTER}", str(n)],
                     stdout=subprocess.PIPE, text=True)
    out = json.loads(ping.communicate(timeout=600)[0])
    for p in (router, echo):
        p.kill()
        p.wait()
    return out


def slowest_of(sample: list[float], n: int, draws: int = 5000) -> float:
    rng = random.Random(0)
    return statistics.fmean(max(rng.choices(sample, k=n)) for _ in range(draws))


def swarm(bed: NetBed, port: int, episodes: int, tmp: Path) -> dict:
    sw = [PY, "-m", "agreeswarm.cli"]
    args = ["--modules", str(N), "--shape", "5x3", "--steps", str(T), "--episodes",
            str(episodes), "--condition", "agree-all", "--agreement", "flood", "--seed", "1"]
    out = tmp / "run"
    world = bed.start(bed.router, [*sw, "world", *args, "--quiet", "--listen",
                                   f"tcp/0.0.0.0:{ROUTER}", "--name", "bench", "--out",
                                   str(out), "--force", "--timeout", "120"],
                      stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    for i in range(N):
        k = i * HOSTS // N
        bed.start(bed.hosts[k], [*sw, "module", "--id", str(i), "--connect",
                                 f"tcp/{bed.router_ip(k)}:{port}", "--name", "bench",
                                 "--state", str(tmp / "states" / str(i))],
                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    _, err = world.communicate(timeout=1800)
    if world.returncode != 0:
        raise RuntimeError(f"the swarm failed: {err[-500:]}")
    s = json.loads((out / "summary.json").read_text())
    curve = (out / "curve.csv").read_text().splitlines()[1:]
    rounds = statistics.fmean(float(r.split(",")[-1]) for r in curve)
    return {"episode_ms": 1e3 * s["wall_time_s"] / s["episodes"], "rounds": rounds,
            "step_ms": s["mean_step_ms"], "recovered": s["recovered"]}


def measure(delay: float, loss: int, episodes: int) -> tuple[dict, list[float]]:
    """One swarm run on a fresh bed with this delay (ms) and loss (%), and the round trips
    of its links."""
    with NetBed(HOSTS) as bed, tempfile.TemporaryDirectory() as tmp:
        if loss:
            bed.loss(loss)
        port = ROUTER
        if delay:
            for k in range(HOSTS):
                bed.proxy(k, "tcp", PROXY, f"127.0.0.1:{ROUTER}", delay / 1e3, 0.0)
            port = PROXY
        rtt = round_trips(bed, port)
        return swarm(bed, port, episodes, Path(tmp)), rtt


def main() -> None:
    p = argparse.ArgumentParser(description="episode time against delay and loss, and its "
                                            "model; each setting in turns with a clean run")
    p.add_argument("--delays", default="0,1,5,20", help="ms each way, comma-separated")
    p.add_argument("--losses", default="0,1,5", help="percent, comma-separated")
    p.add_argument("--episodes", type=int, default=3)
    p.add_argument("--pairs", type=int, default=3,
                   help="clean run, run with the setting: this many pairs per setting")
    a = p.parse_args()
    print(f"20M-iteration Python loop: {loop_time():.2f} s")
    print(f"{N} modules on {HOSTS} hosts, agree-all flood, T = {T}; ratio: episode time "
          f"over the clean run's just before it, median [range] of {a.pairs} pairs")
    print(f"{'delay ms':>8} {'loss %':>6} {'episode ms':>10} {'rounds':>6} {'step ms':>8} "
          f"{'slowest of N':>12} {'model ms':>9} {'/model':>6} {'/clean':>18} {'resent':>6}")
    for delay in (float(x) for x in a.delays.split(",")):
        for loss in (int(x) for x in a.losses.split(",")):
            if not delay and not loss:
                continue
            ratios, runs = [], []
            for _ in range(a.pairs):
                clean, _ = measure(0.0, 0, a.episodes)
                r, rtt = measure(delay, loss, a.episodes)
                ratios.append(r["episode_ms"] / clean["episode_ms"])
                runs.append((r, rtt))
            r, rtt = runs[len(runs) // 2]
            slow = slowest_of(rtt, N)
            model = (T + r["rounds"]) * slow * 1e3
            resent = sum(r["recovered"]["world"]["resent"].values()) + \
                sum(r["recovered"]["modules"]["resent"].values())
            ratio = f"{statistics.median(ratios):.2f} [{min(ratios):.2f}, {max(ratios):.2f}]"
            print(f"{delay:8g} {loss:6d} {r['episode_ms']:10.1f} {r['rounds']:6.1f} "
                  f"{r['step_ms']:8.2f} {1e3 * slow:12.2f} {model:9.1f} "
                  f"{r['episode_ms'] / model:6.2f} {ratio:>18} {resent:6d}", flush=True)
    print(f"20M-iteration Python loop: {loop_time():.2f} s")


if __name__ == "__main__":
    main()
