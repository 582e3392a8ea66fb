"""The floors of a swarm timestep: one process sends a 40-byte message to each of N
processes and waits for their N replies, with no work (a timestep's observations and
actions), for each transport setting the swarm supports.

    python benchmarks/floors.py [--modules 15] [--pairs 3] [--rounds 500] [--cpu]

Settings (``SETTINGS``), each a Zenoh config, a runtime and a link:
- ``plain``: the plain floor. The sender's session is a router listening on TCP
  loopback; the N are peer sessions connected to it; one hop; Zenoh's default config
  and runtime; each reads a default (FIFO) subscriber on its main thread.
- the others change one thing at a time: ``lean`` the swarm's one-thread runtime,
  ``lowlatency`` Zenoh's low-latency transport (qos off on every session),
  ``unixsock`` a Unix socket for TCP, ``callback`` a callback that puts on a queue,
  ``two-hops`` a router in a process of its own between them (the swarm before one
  hop), ``clients`` the N as clients (a swarm's modules are: the floor to compare a
  swarm with, at 100 modules above all, where peers also link to each other).
- ``swarm``: the swarm's own settings (one hop; clients with the lean runtime; Bus's
  receive path, a Zenoh channel that a thread moves onto a queue; TCP), and the
  receive path before it: ``swarm-callback`` (a callback that puts on the queue, on
  the lean runtime's one thread) and ``swarm-callback-tx`` (the same, with a
  transmitting thread of its own); ``swarm-one-put``: the swarm's, but one put a
  timestep that all N receive (what one message of every observation would save the
  sender, were the access list to allow it).

Measured in turns (``benchmarks/harness.py``): every setting once, ``--pairs`` times,
each turn starting with the next setting; each median of ``--rounds`` timesteps is
printed beside the plain floor of the same turn, then each setting's median [min, max]
over the turns, in ms and as a ratio to the plain floor, with a 20-million-iteration
Python loop's time before and after. With ``--cpu``, each is every process's
CPU-microseconds a message pair instead (``fan_cpu_us``: runs of ``CPU_ROUNDS``
timesteps, told apart). A report, not a test: it asserts nothing.
"""
from __future__ import annotations

import argparse
import json
import os
import select
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import harness  # noqa: E402
from harness import free_port, start, stop  # noqa: E402

# a child: "router" (a router only), "echo" (answers each message), "ping" (the sender)
CHILD = r"""
import json, os, queue, statistics, sys, threading, time
import zenoh
role, ep, conf_json, n, rounds, recv, listen, fanout = sys.argv[1:9]
n, rounds = int(n), int(rounds)
conf = zenoh.Config()
for k, v in json.loads(conf_json).items():
    conf.insert_json5(k, json.dumps(v))
conf.insert_json5("scouting/multicast/enabled", "false")
if listen == "1":
    conf.insert_json5("mode", '"router"')
    conf.insert_json5("listen/endpoints", json.dumps([ep]))
else:
    conf.insert_json5("connect/endpoints", json.dumps([ep]))

def receiver(s, key):
    if recv == "callback":
        q = queue.SimpleQueue()
        sub = s.declare_subscriber(key, zenoh.handlers.Callback(q.put, indirect=False))
        return sub, q.get
    if recv == "channel":  # Bus's: a Zenoh channel, drained by a thread onto a queue
        q = queue.SimpleQueue()
        sub = s.declare_subscriber(key, zenoh.handlers.FifoChannel(1 << 16))
        def drain():
            for x in sub:
                q.put(x)
        threading.Thread(target=drain, daemon=True).start()
        return sub, q.get
    sub = s.declare_subscriber(key)
    return sub, sub.recv

with zenoh.open(conf) as s:
    if role == "router":
        print("ready", flush=True)
        sys.stdin.read()
    elif role == "echo":
        i = int(os.environ["ECHO_ID"])
        sub, get = receiver(s, "fl/m/all" if fanout == "one" else f"fl/m/{i}")
        pub = s.declare_publisher(f"fl/w/{i}")
        while not pub.matching_status.matching:  # the sender's subscriber is known here
            time.sleep(0.01)
        print("ready", flush=True)
        while True:
            x = get()
            if x.payload.to_bytes() == b"stop":
                break
            pub.put(x.payload)
    else:
        sub, get = receiver(s, "fl/w/*")
        pubs = [s.declare_publisher("fl/m/all")] if fanout == "one" else \
            [s.declare_publisher(f"fl/m/{i}") for i in range(n)]
        sys.stdin.readline()  # every echo is there
        while not all(p.matching_status.matching for p in pubs):
            time.sleep(0.01)
        time.sleep(0.2)
        msg = b"x" * 40
        out = []
        for r in range(rounds + 50):
            t0 = time.perf_counter()
            for p in pubs:
                p.put(msg)
            for _ in range(n):
                get()
            out.append(time.perf_counter() - t0)
        for p in pubs:
            p.put(b"stop")
        time.sleep(0.2)
        print(json.dumps(statistics.median(out[50:])), flush=True)
"""
LEAN = ("(app: (worker_threads: 1), acc: (handover: app), tx: (handover: app), "
        "rx: (handover: app), net: (handover: app))")
# the lean runtime, but for a transmitting thread of its own (keep-alives go out while
# the one thread that receives waits for Python)
LEAN_TX = ("(app: (worker_threads: 1), acc: (handover: app), tx: (worker_threads: 1), "
           "rx: (handover: app), net: (handover: app))")
LOWLATENCY = {"transport/unicast/lowlatency": True, "transport/unicast/qos/enabled": False}


@dataclass(frozen=True)
class Setting:
    name: str
    config: dict = field(default_factory=dict)  # Zenoh keys on every session
    runtime: str | None = None  # ZENOH_RUNTIME of the N and the sender (None: Zenoh's)
    link: str = "tcp"  # tcp or unixsock
    recv: str = "fifo"  # fifo (a default subscriber, read on the main thread), callback
    # (a callback that puts on a queue) or channel (a channel a thread moves to a queue)
    hops: int = 1  # 1: the sender is the router; 2: a router of its own between
    mode: str = "peer"  # how the N join the one-hop sender's router: peer or client
    fanout: str = "each"  # each: a put to each of the N; one: one put that all N receive


SETTINGS = [
    Setting("plain"),
    Setting("lean", runtime=LEAN),
    Setting("lowlatency", config=LOWLATENCY),
    Setting("lowlatency-lean", config=LOWLATENCY, runtime=LEAN),
    Setting("unixsock", link="unixsock"),
    Setting("callback", recv="callback"),
    Setting("two-hops", hops=2),
    # the N as clients, as a swarm's modules are (peers also link to each other: at 100
    # modules a peer floor took 103 ms, a client floor 16.6 ms): the floor of a swarm
    Setting("clients", mode="client"),
    # what swarm run does: one hop (the world is the router), the modules' clients with
    # the lean runtime and Bus's channel and queue, TCP, Zenoh's default transport
    Setting("swarm", runtime=LEAN, recv="channel", mode="client"),
    # the receive path of Bus before: a callback that puts on the queue (a Zenoh thread
    # that waits for the GIL), and the same with a transmitting thread of its own
    Setting("swarm-callback", runtime=LEAN, recv="callback", mode="client"),
    Setting("swarm-callback-tx", runtime=LEAN_TX, recv="callback", mode="client"),
    # the swarm's, with one put a timestep to a key every one of the N subscribes to (as
    # one message of every module's observation would be, which the swarm's access list
    # does not allow: a module hears only its own): what the sender's N puts cost
    Setting("swarm-one-put", runtime=LEAN, recv="channel", mode="client", fanout="one"),
]
BY_NAME = {s.name: s for s in SETTINGS}


def fan_floor(n: int, setting: Setting = SETTINGS[0], rounds: int = 500) -> float:
    """The median of ``rounds`` timesteps of ``setting``, in ms."""
    with tempfile.TemporaryDirectory() as tmp:
        ep = f"unixsock-stream/{tmp}/r.sock" if setting.link == "unixsock" else \
            f"tcp/127.0.0.1:{free_port()}"
        zenohs = {k: v for k, v in os.environ.items() if k != "ZENOH_RUNTIME"}  # a router's
        env = {**zenohs, **({"ZENOH_RUNTIME": setting.runtime} if setting.runtime else {})}
        conf = json.dumps(setting.config)
        procs = []
        try:
            if setting.hops == 2:  # a router alone; Zenoh's default runtime, as a router has
                procs.append(start([sys.executable, "-c", CHILD, "router", ep, conf, "0", "0",
                                    setting.recv, "1", setting.fanout], env=zenohs,
                                   stdout=subprocess.PIPE, stdin=subprocess.PIPE, text=True))
                procs[-1].stdout.readline()
            # the sender: the router of a one-hop setting (Zenoh's runtime: a router's rx
            # threads carry every link), else a client of the router
            ping = start([sys.executable, "-c", CHILD, "ping", ep, conf, str(n), str(rounds),
                          setting.recv, "1" if setting.hops == 1 else "0", setting.fanout],
                         env=env if setting.hops == 2 else zenohs,
                          stdout=subprocess.PIPE, stdin=subprocess.PIPE, text=True)
            procs.append(ping)
            time.sleep(0.5 if setting.hops == 1 else 0)
            mode = {**setting.config, "mode": setting.mode if setting.hops == 1 else "client"}
            for i in range(n):
                procs.append(start([sys.executable, "-c", CHILD, "echo", ep, json.dumps(mode),
                                    str(n), "0", setting.recv, "0", setting.fanout],
                                   env={**env, "ECHO_ID": str(i)}, stdout=subprocess.PIPE,
                                   text=True))
            limit = time.monotonic() + 60
            for p in procs[-n:]:  # each says ready; one that cannot within a minute: nan
                if not select.select([p.stdout], [], [], max(0, limit - time.monotonic()))[0]:
                    return float("nan")
                p.stdout.readline()
            try:
                out, _ = ping.communicate("go\n", timeout=30 + rounds * 0.1)
            except subprocess.TimeoutExpired:
                return float("nan")  # a setting that hangs (printed as nan)
            return json.loads(out.strip().splitlines()[-1]) * 1e3
        finally:
            stop(*procs)


# the two runs a CPU figure tells apart, in timesteps
CPU_ROUNDS = (200, 800)


def fan_cpu_us(n: int, setting: Setting = SETTINGS[0],
               rounds: tuple[int, int] = CPU_ROUNDS) -> float:
    """CPU-microseconds a message pair of ``setting``, every process's (the sender, the N,
    a router): runs of rounds[0] and rounds[1] timesteps, their children's CPU told apart
    (their start and stop cancel); nan if a run hung."""
    cpu = []
    for r in rounds:
        c0 = harness.children_cpu_s()
        ms = fan_floor(n, setting, r)
        if ms != ms:  # it hung: its CPU is not a timestep's
            return float("nan")
        cpu.append(harness.children_cpu_s() - c0)
    return 1e6 * (cpu[1] - cpu[0]) / ((rounds[1] - rounds[0]) * n)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--modules", type=int, default=15)
    ap.add_argument("--pairs", type=int, default=3, help="turns of every setting")
    ap.add_argument("--rounds", type=int, default=500)
    ap.add_argument("--settings", default=",".join(s.name for s in SETTINGS),
                    help="comma-separated, from: " + ", ".join(BY_NAME))
    ap.add_argument("--cpu", action="store_true",
                    help="CPU a message pair instead of time a timestep: every process's "
                         "CPU-microseconds, from runs of %d and %d timesteps" % CPU_ROUNDS)
    a = ap.parse_args()
    names = list(dict.fromkeys(["plain", *a.settings.split(",")]))  # plain, first or not
    if unknown := [x for x in names if x not in BY_NAME]:
        ap.error(f"--settings: no setting {', '.join(unknown)}")
    chosen = [BY_NAME[x] for x in names]
    measure = ("CPU from runs of %d and %d timesteps" % CPU_ROUNDS if a.cpu
               else f"{a.rounds} timesteps a measure")
    report = harness.Report(f"{a.modules} modules, {measure}, {a.pairs} turns")
    unit = "CPU us/pair" if a.cpu else "ms"
    for turn, order in harness.turns(chosen, a.pairs):
        got = {s.name: fan_cpu_us(a.modules, s) if a.cpu else fan_floor(a.modules, s, a.rounds)
               for s in order}
        plain = report.add("plain", unit, got["plain"], ".3f")
        print(f"turn {turn + 1}: plain {plain:.3f} {unit}", flush=True)
        for name in names[1:]:
            report.add(name, unit, got[name], ".3f")
            ratio = report.add(name, "x plain", got[name] / plain)  # nan: it hung
            print(f"  {name:16s} " + (f"{got[name]:.3f} {unit} = {ratio:.2f}x plain"
                                       if ratio == ratio else "hung: no result within its time"),
                  flush=True)
    report.end()


if __name__ == "__main__":
    main()
