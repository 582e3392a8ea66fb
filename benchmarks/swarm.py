"""Speed of the swarm: 15 module processes, T = 50, over Zenoh on this machine.

    python benchmarks/swarm.py [--episodes-dgaps 40] [--episodes-agree 8] [--modules 15]

Prints, for `dgaps` and `agree-all`: episodes per second (after the swarm has
assembled), the mean time of one timestep and of one agreement round (both as the
world server measures them); the Zenoh round-trip floor between two plain
processes (via a router, and peer to peer), measured in the same run; and what
serialising one message costs, to show where the time goes. Issue 3's goal is a
mean timestep within 3 times the router round trip. This is a report, not a test.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ECHO = r"""
import sys, queue, zenoh
from agreeswarm import bus
ep, mode = sys.argv[1], sys.argv[2]
listen = bus.peer_listen(ep) if mode == "peer" else []
with zenoh.open(bus.session_config(mode, connect=[ep], listen=listen)) as s:
    q = queue.SimpleQueue()
    sub = s.declare_subscriber("bench/ping", q.put)
    pub = s.declare_publisher("bench/pong", congestion_control=zenoh.CongestionControl.BLOCK)
    print("ready", flush=True)
    while True:
        x = q.get().payload.to_bytes()
        if x == b"stop":
            break
        pub.put(x)
"""

PING = r"""
import sys, queue, time, statistics, zenoh
from agreeswarm import bus
ep, mode, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
listen = bus.peer_listen(ep) if mode == "peer" else []
with zenoh.open(bus.session_config(mode, connect=[ep], listen=listen)) as s:
    q = queue.SimpleQueue()
    sub = s.declare_subscriber("bench/pong", q.put)
    pub = s.declare_publisher("bench/ping", congestion_control=zenoh.CongestionControl.BLOCK)
    time.sleep(1.0)  # let the declarations reach each other
    rtts = []
    for i in range(n + 100):
        t0 = time.perf_counter()
        pub.put(b"x" * 48)
        q.get(timeout=5)
        rtts.append(time.perf_counter() - t0)
    pub.put(b"stop")
    time.sleep(0.2)
    print(statistics.median(rtts[100:]) * 1e3, flush=True)
"""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start(argv, **kw) -> subprocess.Popen:
    return subprocess.Popen(argv, start_new_session=True, stdin=subprocess.DEVNULL, **kw)


def stop(*procs) -> None:
    for p in procs:
        try:
            os.killpg(p.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        p.wait()


def round_trip(mode: str, n: int = 2000) -> float:
    """Median ms of a 48-byte ping-pong between two plain processes (via a router)."""
    import zenoh
    from agreeswarm import bus
    ep = f"tcp/127.0.0.1:{free_port()}"
    with zenoh.open(bus.session_config("router", listen=[ep])):
        echo = start([sys.executable, "-c", ECHO, ep, mode], stdout=subprocess.PIPE, text=True)
        try:
            echo.stdout.readline()
            ping = start([sys.executable, "-c", PING, ep, mode, str(n)], stdout=subprocess.PIPE,
                         text=True)
            try:
                out, _ = ping.communicate(timeout=120)
                return float(out.strip())
            finally:
                stop(ping)
        finally:
            stop(echo)


def swarm(condition: str, episodes: int, modules: int) -> dict:
    """summary.json of a `swarm run` (its own process group, always stopped), with the CPU
    time all its processes used (``cpu_s``) and the wall time of the whole command."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run"
        p = start([sys.executable, "-m", "agreeswarm.cli", "run", "--modules", str(modules),
                   "--episodes", str(episodes), "--condition", condition, "--quiet", "--out",
                   str(out), "--listen", f"tcp/127.0.0.1:{free_port()}", "--name",
                   f"bench{os.getpid()}"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                  text=True)
        try:
            _, err = p.communicate(timeout=3600)
        finally:
            stop(p)
        if p.returncode != 0:
            raise SystemExit(f"swarm run {condition} failed:\n{err}")
        s = json.loads((out / "summary.json").read_text())
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    s["cpu_s"] = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    s["command_s"] = time.perf_counter() - t0
    return s


def serialisation() -> dict[str, float]:
    """Microseconds to encode and check one message of each busy kind (one core)."""
    import numpy as np
    from agreeswarm.bus import decode, encode
    from agreeswarm.module_node.learner import Values
    rng = np.random.default_rng(0)
    C = np.zeros((256, 9))
    N = np.zeros(256)
    for o in rng.choice(256, 40, replace=False):  # a typical end of episode: ~40 rows seen
        C[o, rng.integers(9)] += 3
        N[o] = C[o].sum()
    rows, vals = Values.of_counts(1.0, C, N).wire()
    run = "0123456789abcdef"
    kinds = {
        "obs": ("obs", dict(e=1, t=2, o=17, dx=1, missed=False, nbrs=[2, 6, 8], partners=[]), None),
        "act": ("act", dict(src=3, e=1, t=2, a=5), 3),
        "agree (reward)": ("agree", dict(src=3, e=1, stage="end", t=50, round=7, phase=0, R=0.5,
                                         rows=b"", vals=b""), 3),
        "agree (40 rows of counts)": ("agree", dict(src=3, e=1, stage="end", t=50, round=7,
                                                    phase=0, R=0.5, rows=rows, vals=vals), 3),
    }
    out = {}
    for label, (kind, fields, src) in kinds.items():
        n = 20000
        t0 = time.perf_counter()
        for _ in range(n):
            decode(kind, encode(kind, run, **fields), run, 15, src)
        out[label] = (time.perf_counter() - t0) / n * 1e6
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--episodes-dgaps", type=int, default=40)
    ap.add_argument("--episodes-agree", type=int, default=8)
    ap.add_argument("--modules", type=int, default=15, choices=(15, 20))
    a = ap.parse_args()
    print(f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f} at start")
    rtt = {m: round_trip(m) for m in ("client", "peer")}
    print(f"Zenoh round trip, two plain processes: {rtt['client']:.3f} ms via the router, "
          f"{rtt['peer']:.3f} ms peer to peer (median of 2,000)")
    for cond, eps in (("dgaps", a.episodes_dgaps), ("agree-all", a.episodes_agree)):
        s = swarm(cond, eps, a.modules)
        line = (f"{cond:10s} {a.modules} modules: {s['episodes_per_second']:6.2f} episodes/s, "
                f"timestep {s['mean_step_ms']:.2f} ms "
                f"({s['mean_step_ms'] / rtt['client']:.1f} x the router round trip)")
        if s.get("mean_round_ms"):
            line += (f", agreement round {s['mean_round_ms']:.2f} ms "
                     f"({s['agreement_rounds_mean']:.0f} rounds an episode)")
        print(line)
        print(f"{'':10s} CPU: the swarm's processes used {s['cpu_s']:.1f} core-seconds in "
              f"{s['command_s']:.1f} s ({s['cpu_s'] / s['command_s']:.2f} cores, start-up "
              f"included)")
    ser = serialisation()
    print("serialising (encode + decode with every check), per message: " +
          ", ".join(f"{k} {v:.1f} us" for k, v in ser.items()))
    print(f"per timestep the world server encodes {a.modules} observations and decodes "
          f"{a.modules} actions: {a.modules * (ser['obs'] + ser['act']) / 1e3:.2f} ms of its "
          f"time; the rest is waiting on the modules and on Zenoh")
    print(f"load average {os.getloadavg()[0]:.1f} at the end")


if __name__ == "__main__":
    main()
