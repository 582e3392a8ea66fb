"""The swarm's episode time against the delay and loss of its links, by transport, beside a
model of it.

    python benchmarks/network.py [--transports tcp,quic] [--delays 10] [--losses 0,1,3]
                                 [--episodes 3] [--pairs 3]

For each transport (`--transport tcp` or `quic`; `quic:2` is `quic --copies 2`), delay
(ms, each way, on every module host's link) and loss (%, of the packets leaving either
end of every link), on the network bed of tests/netbed.py (root, network namespaces,
nftables): 15 modules on 3
hosts, `agree-all` with `flood`, T = 20, an open swarm; the world is the router, and the
delaying proxy carries TCP or UDP (QUIC) as the transport needs. It prints the mean
episode time, the step and the agreement rounds, and the model: (T + rounds) x the
expected slowest of N round trips, where the round trips are measured on the same links
by a probe (one process beside the router, one on a module host, 200 round trips of 40
bytes over the same transport) and the slowest of N is drawn from them. For each delay,
each turn runs every transport and loss once, each turn starting with the next
(``benchmarks/harness.py``); the ratios are taken within a turn, where the machine's
drift leaves them alone: a run's episode time over the loss-free run of its transport
and delay (``/loss-free``), QUIC's over TCP's of the same delay and loss
(``quic/tcp``), and ``quic:2``'s over one copy's (``/x1``). Each figure is the median
[min, max] over the turns, with a 20-million-iteration Python loop's time before and
after.

A report, not a test: it asserts nothing.
"""
from __future__ import annotations

import argparse
import json
import random
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests"))
sys.path.insert(0, str(HERE))
import harness  # noqa: E402
from netbed import NetBed  # noqa: E402

from agreeswarm.bus.transport import endpoint_for  # noqa: E402

PY = sys.executable
ROUTER, PROXY = 7447, 7500
N, HOSTS, T = 15, 3, 20
# the probe: "router" (the world's place), "echo" (on a module host), "ping" (beside the
# router: n round trips through the echo, printed)
PROBE = r"""
import json, queue, sys, time, zenoh
role, ep, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
c = zenoh.Config()
keys = {"mode": "router", "listen/endpoints": [ep]} if role == "router" else \
    {"mode": "client", "connect/endpoints": [ep]}
for k, v in {**keys, "scouting/multicast/enabled": False}.items():
    c.insert_json5(k, json.dumps(v))
with zenoh.open(c) as s:
    if role == "router":
        print("ready", flush=True)
        time.sleep(3600)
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


def round_trips(bed: NetBed, transport: str, port: int, n: int = 200) -> list[float]:
    """Round trips world side <-> module host 0, through its link (and proxy)."""
    def ep(where):
        return endpoint_for(f"tcp/{where}", transport)
    router = bed.start(bed.router, [PY, "-c", PROBE, "router", ep(f"0.0.0.0:{ROUTER}"), "0"],
                       stdout=subprocess.PIPE, text=True)
    router.stdout.readline()
    echo = bed.start(bed.hosts[0], [PY, "-c", PROBE, "echo", ep(f"{bed.router_ip(0)}:{port}"),
                                    "0"], stdout=subprocess.PIPE, text=True)
    echo.stdout.readline()
    ping = bed.start(bed.router, [PY, "-c", PROBE, "ping", ep(f"127.0.0.1:{ROUTER}"), str(n)],
                     stdout=subprocess.PIPE, text=True)
    try:
        return json.loads(ping.communicate(timeout=600)[0])
    finally:
        harness.stop(router, echo, ping)


def slowest_of(sample: list[float], n: int, draws: int = 5000) -> float:
    rng = random.Random(0)
    return statistics.fmean(max(rng.choices(sample, k=n)) for _ in range(draws))


def parts(arm: str) -> tuple[str, int]:
    """TRANSPORT[:COPIES] as (transport, copies)."""
    transport, _, copies = arm.partition(":")
    return transport, int(copies or 1)


def name(arm: str) -> str:
    """How a report names an arm: ``quic x2`` for ``quic:2``, ``quic`` for ``quic:1``."""
    transport, copies = parts(arm)
    return transport + (f" x{copies}" if copies > 1 else "")


def swarm(bed: NetBed, arm: str, port: int, episodes: int, tmp: Path) -> dict:
    sw = [PY, "-m", "agreeswarm.cli"]
    transport, copies = parts(arm)
    args = ["--modules", str(N), "--shape", "5x3", "--steps", str(T), "--episodes",
            str(episodes), "--condition", "agree-all", "--agreement", "flood", "--seed", "1",
            "--transport", transport, "--copies", str(copies)]
    out = tmp / "run"
    world = bed.start(bed.router, [*sw, "world", *args, "--quiet", "--listen",
                                   f"tcp/0.0.0.0:{ROUTER}", "--name", "bench", "--out",
                                   str(out), "--force", "--timeout", "120"],
                      stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    for i in range(N):
        k = i * HOSTS // N
        bed.start(bed.hosts[k], [*sw, "module", "--id", str(i), "--connect",
                                 f"tcp/{bed.router_ip(k)}:{port}", "--name", "bench",
                                 "--state", str(tmp / "states" / str(i)),
                                 "--transport", transport],
                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    _, err = world.communicate(timeout=1800)
    if world.returncode != 0:
        raise RuntimeError(f"the swarm failed: {err[-500:]}")
    s = json.loads((out / "summary.json").read_text())
    curve = (out / "curve.csv").read_text().splitlines()[1:]
    rounds = statistics.fmean(float(r.split(",")[-1]) for r in curve)
    return {"episode_ms": 1e3 * s["wall_time_s"] / s["episodes"], "rounds": rounds,
            "step_ms": s["mean_step_ms"], "recovered": s["recovered"]}


def measure(arm: str, delay: float, loss: int, episodes: int) -> tuple[dict, list]:
    """One swarm run over ``arm`` (TRANSPORT[:COPIES]) on a fresh bed with this delay (ms)
    and loss (%), and the round trips of its links."""
    transport = parts(arm)[0]
    with NetBed(HOSTS) as bed, tempfile.TemporaryDirectory() as tmp:
        if loss:
            bed.loss(loss)
        port = ROUTER
        if delay:
            for k in range(HOSTS):
                bed.proxy(k, "udp" if transport == "quic" else "tcp", PROXY,
                          f"127.0.0.1:{ROUTER}", delay / 1e3, 0.0)
            port = PROXY
        rtt = round_trips(bed, transport, port)
        return swarm(bed, arm, port, episodes, Path(tmp)), rtt


def figures(report: harness.Report, row: str, r: dict, rtt: list[float]) -> dict:
    """One run's figures, in ``report``'s ``row``: its times, and the model's."""
    slow = slowest_of(rtt, N)
    model = (T + r["rounds"]) * slow * 1e3
    resent = sum(r["recovered"]["world"]["resent"].values()) + \
        sum(r["recovered"]["modules"]["resent"].values())
    for column, value, fmt in (("episode ms", r["episode_ms"], ".1f"),
                               ("rounds", r["rounds"], ".1f"), ("step ms", r["step_ms"], ".2f"),
                               ("slowest of N ms", 1e3 * slow, ".2f"),
                               ("model ms", model, ".1f"),
                               ("/model", r["episode_ms"] / model, ".2f"),
                               ("resent", resent, ".0f")):
        report.add(row, column, value, fmt)
    return {"model": model, "resent": resent}


def main() -> None:
    p = argparse.ArgumentParser(description="episode time against delay and loss, by "
                                            "transport, and its model; in turns")
    p.add_argument("--transports", default="tcp,quic", help="comma-separated; quic:2 is "
                                                            "quic with --copies 2")
    p.add_argument("--delays", default="10", help="ms each way, comma-separated")
    p.add_argument("--losses", default="0,1,3", help="percent, comma-separated (0 is the "
                                                      "baseline of each ratio, run anyway)")
    p.add_argument("--episodes", type=int, default=3)
    p.add_argument("--pairs", type=int, default=3, help="turns of every setting")
    a = p.parse_args()
    transports = a.transports.split(",")
    losses = sorted({0, *(int(x) for x in a.losses.split(","))})
    report = harness.Report(f"{N} modules on {HOSTS} hosts, agree-all flood, T = {T}, "
                            f"{a.episodes} episodes; {a.pairs} turns of every setting")
    for delay in (float(x) for x in a.delays.split(",")):
        arms = [(t, delay, loss) for t in transports for loss in losses]
        for turn, order in harness.turns(arms, a.pairs):
            got = {arm: measure(*arm, a.episodes) for arm in order}
            for arm in arms:
                (r, rtt), (t, _, loss) = got[arm], arm
                row = f"{name(t)}, delay {delay:g} ms, loss {loss}%"
                f = figures(report, row, r, rtt)
                text = f"{row}, turn {turn + 1}: episode {r['episode_ms']:.1f} ms, " \
                       f"{r['rounds']:.1f} rounds, step {r['step_ms']:.2f} ms, model " \
                       f"{f['model']:.1f} ms, resent {f['resent']}"
                clean = got[(t, delay, 0)][0]
                if loss:
                    ratio = report.add(row, "/loss-free", r["episode_ms"] / clean["episode_ms"])
                    text += f", {ratio:.2f}x loss-free"
                if t != "tcp" and ("tcp", delay, loss) in got:
                    ratio = report.add(row, "quic/tcp", r["episode_ms"] /
                                       got[("tcp", delay, loss)][0]["episode_ms"])
                    text += f", {ratio:.2f}x tcp"
                if parts(t)[1] > 1 and (parts(t)[0], delay, loss) in got:
                    ratio = report.add(row, "/x1", r["episode_ms"] /
                                       got[(parts(t)[0], delay, loss)][0]["episode_ms"])
                    text += f", {ratio:.2f}x one copy"
                print(text, flush=True)
    report.end()


if __name__ == "__main__":
    main()
