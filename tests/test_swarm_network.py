"""The swarm on a real network: hosts in network namespaces with their modules, links with
delay, jitter and loss, a link that goes down, a partition, an overloaded host, and a
host that drops a share of every packet it sends. Every case runs over both transports
(``--transport tcp`` and ``quic``; the delaying proxy carries UDP for QUIC), and each
run is compared with `swarm sim` of the same settings (tests/netbed.py builds the
network; each test stays under a minute)."""
import json
import os
import re
import signal
import subprocess
import time

import pytest

from agreeswarm.bus.transport import transport_of
from agreeswarm.files.checkpoint import NAME, Checkpoint
from netbed import NetBed, nft, tools_missing
from swarmutil import SMALL, Group, assert_same_run, free_port, sim, summary, swarm_cmd, \
    unique_name, wait_for
from swarmutil import run as run_cmd

pytestmark = pytest.mark.swarm  # every test here starts a swarm

ROUTER_PORT, PROXY_PORT = 7447, 7500
ROBOT = ["--modules", "15", "--shape", "5x3", "--steps", "10"]
TRANSPORTS = ("tcp", "quic")


@pytest.fixture(params=TRANSPORTS)
def transport(request) -> str:
    """Each case over TCP, and over QUIC (datagrams for the steps, a stream for the rest)."""
    return request.param


def assert_over(out, transport: str) -> None:
    """The run into ``out`` went over ``transport``: its router's endpoint is that one's."""
    endpoint = json.loads((out / "config.json").read_text())["endpoint"]
    assert transport_of(endpoint) == transport, endpoint


@pytest.fixture(autouse=True)
def _tools():
    missing = tools_missing()
    assert missing is None, missing  # .ci/run installs them: a missing one is a failure


class Swarm:
    """The world (the router) in the bed's router host; ``per_host`` modules on each module
    host, reaching the router through that host's link (and its proxy, with a delay)."""

    def __init__(self, bed: NetBed, tmp, args: list[str], transport: str, delay: float = 0.0,
                 jitter: float = 0.0, world_args=()):
        self.bed, self.tmp, self.args = bed, tmp, args
        self.name = unique_name("net")
        self.out = tmp / "swarm"
        self.transport = ["--transport", transport]  # a tcp/ endpoint becomes QUIC's
        n = int(args[args.index("--modules") + 1])
        self.hosts = [i * len(bed.hosts) // n for i in range(n)]  # module -> host
        for k in range(len(bed.hosts)):
            if delay or jitter:
                bed.proxy(k, "udp" if transport == "quic" else "tcp", PROXY_PORT,
                          f"127.0.0.1:{ROUTER_PORT}", delay, jitter)
        self.port = PROXY_PORT if (delay or jitter) else ROUTER_PORT
        self.world = self.world_process("--trace", *args, "--out", str(self.out), *world_args)
        self.logs = [tmp / f"module-{i}.err" for i in range(n)]
        self.modules = [self.module(i) for i in range(n)]

    def world_process(self, *args: str) -> subprocess.Popen:
        return self.bed.start(self.bed.router, swarm_cmd(
            "world", *args, "--quiet", "--listen", f"tcp/0.0.0.0:{ROUTER_PORT}", "--name",
            self.name, *self.transport), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
            text=True)

    def module(self, i: int) -> subprocess.Popen:
        k = self.hosts[i]
        with self.logs[i].open("a") as log:
            return self.bed.start(self.bed.hosts[k], swarm_cmd(
                "module", "--id", str(i), "--connect",
                f"tcp/{self.bed.router_ip(k)}:{self.port}", "--name", self.name,
                "--state", str(self.tmp / "states" / str(i)), "--timeout", "60",
                *self.transport),
                stdout=subprocess.DEVNULL, stderr=log)

    def finish(self, timeout: float = 120) -> tuple[int, str]:
        try:
            _, err = self.world.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            os.killpg(self.world.pid, signal.SIGKILL)
            _, err = self.world.communicate()
        said = "".join(f"module {i}: {f.read_text()}" for i, f in enumerate(self.logs))
        return self.world.returncode, err + said


@pytest.mark.parametrize("agreement", ["flood", "neighbour-average"])
def test_delay_jitter_and_loss_on_every_link_leave_the_run_as_the_engines(tmp_path, agreement,
                                                                          transport):
    """15 modules on 4 hosts; every link 10 +- 5 ms each way and 3% of its packets lost."""
    # a loose tolerance: neighbour-average's rounds wait on the delays, and fewer prove as much
    args = [*ROBOT, "--episodes", "2", "--condition", "agree-all", "--agreement", agreement,
            "--agree-tol", "1e-2", "--seed", "61"]
    sim(tmp_path / "sim", args)
    with NetBed(4) as bed:
        bed.loss(3)
        swarm = Swarm(bed, tmp_path, args, transport, delay=0.010, jitter=0.005)
        code, err = swarm.finish(timeout=170)
    assert code == 0, err
    assert_over(swarm.out, transport)
    assert_same_run(swarm.out, tmp_path / "sim")
    s = summary(swarm.out)
    assert s["status"] == "complete" and s["replays"] == [] and s["missed_actions"] == 0


def test_a_link_down_for_5_s_is_waited_for_and_the_run_goes_on_as_it_would_have(tmp_path,
                                                                                 transport):
    """Host 1's link goes down for 5 s in the middle of an episode: longer than a
    heartbeat, shorter than the rejoin timeout and the lease. The swarm waits, goes on
    within a second of the link's return, and the run is the engine's. 6 modules: the
    wait is the world's and the modules', whatever their number."""
    args = [*SMALL, "--episodes", "6", "--condition", "agree-all", "--seed", "62"]
    sim(tmp_path / "sim", args)
    with NetBed(2) as bed:
        swarm = Swarm(bed, tmp_path, args, transport, world_args=["--deadline", "30"])
        curve = swarm.out / "curve.csv"
        wait_for(lambda: curve.exists() and len(curve.read_text().splitlines()) > 2, 90,
                 "two episodes")
        bed.link(1, up=False)
        time.sleep(5.0)  # the outage itself
        rows = len(curve.read_text().splitlines())
        bed.link(1, up=True)
        back = time.monotonic()
        wait_for(lambda: len(curve.read_text().splitlines()) > rows, 30, "an episode after")
        went_on = time.monotonic() - back
        code, err = swarm.finish()
    assert code == 0, err
    assert_over(swarm.out, transport)
    assert_same_run(swarm.out, tmp_path / "sim")
    s = summary(swarm.out)
    assert s["restarts"] == [] and s["replays"] == [] and s["missed_actions"] == 0
    assert went_on < 1.0 + 10 * 0.05, went_on  # an episode is 50 ms here at most


def test_a_partition_longer_than_the_rejoin_timeout_fails_naming_the_modules(tmp_path,
                                                                              transport):
    """Host 1 is cut off for good: the world names the modules it lost, keeps its
    checkpoint, and --resume goes on once the link is back. 6 modules, not 15: the
    case is in the world's waits (the lease, the rejoin timeout), and its two starts of
    every module cost a second or more per module on 2 cores."""
    args = [*SMALL, "--episodes", "20", "--condition", "agree-all", "--seed", "63"]
    sim(tmp_path / "sim", args)
    with NetBed(2) as bed:
        swarm = Swarm(bed, tmp_path, args, transport, world_args=[
            "--rejoin-timeout", "3", "--timeout", "8", "--checkpoint-every", "2"])
        ck = swarm.out / NAME
        wait_for(lambda: ck.exists() and Checkpoint.load(ck).episode >= 4, 90, "a checkpoint")
        bed.link(1, up=False)
        code, err = swarm.finish()
        assert code == 1
        s = summary(swarm.out)
        assert s["status"].startswith("failed"), s["status"]
        # the modules of host 1, and no other: gone, or silent (their lease not yet out)
        named = re.search(r"modules? ([\d, ]+) did not come back", s["status"])
        named = {int(i) for i in named.group(1).split(", ")} if named else set()
        assert named == {i for i, k in enumerate(swarm.hosts) if k == 1}, (s["status"], err)
        at = Checkpoint.load(ck).episode
        assert 4 <= at < 20
        for p in swarm.modules:  # as swarm run --resume: every module from its state folder
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
        bed.link(1, up=True)
        swarm.world = swarm.world_process("--resume", str(swarm.out))
        swarm.modules = [swarm.module(i) for i in range(len(swarm.hosts))]
        code, err = swarm.finish()
    assert code == 0, err
    assert_over(swarm.out, transport)
    assert_same_run(swarm.out, tmp_path / "sim")


def test_an_overloaded_host_changes_nothing_and_waits_for_no_timeout(tmp_path, transport):
    """Beside twice as many busy loops as cores, a run does not differ from the engine and
    replays no episode (no message was lost for good). One run a transport: the two
    transports make the two runs that were one case's before."""
    args = [*ROBOT, "--episodes", "3", "--condition", "agree-all", "--agreement",
            "flood-mean", "--seed", "64"]
    sim(tmp_path / "sim", args)
    busy = [subprocess.Popen(["python3", "-c", "while True: pass"], start_new_session=True)
            for _ in range(2 * os.cpu_count())]
    try:
        out = tmp_path / "run"
        with Group() as g:
            code, _, err = run_cmd(g, swarm_cmd(
                "run", *args, "--trace", "--quiet", "--out", str(out), "--listen",
                f"tcp/127.0.0.1:{free_port()}", "--name", unique_name("busy"),
                "--timeout", "120", "--transport", transport), timeout=170)
        assert code == 0, err
        assert_over(out, transport)
        assert_same_run(out, tmp_path / "sim")
        s = summary(out)
        assert s["replays"] == [] and s["restarts"] == [], s
    finally:
        for p in busy:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()


def drop_everything(ns: str, percent: int) -> None:
    """Drop ``percent`` of every packet namespace ``ns`` sends, on loopback too."""
    nft(ns, "add table inet lossy",
        "add chain inet lossy out { type filter hook output priority 0; }",
        f"add rule inet lossy out numgen random mod 100 < {percent} drop")


@pytest.mark.parametrize("transport, loss", [("tcp", 3), ("tcp", 10), ("quic", 3),
                                                ("quic", 10)])
def test_a_host_that_drops_a_share_of_every_packet_leaves_the_run_as_the_engines(
        tmp_path, transport, loss):
    """6 modules and their world on one host that drops 3% (10%) of every packet it sends,
    loopback included: any message, or its answer, may be lost. The run completes, and is
    the engine's."""
    args = [*SMALL, "--episodes", "3", "--condition", "agree-all", "--seed", "65"]
    sim(tmp_path / "sim", args)
    out = tmp_path / "swarm"
    with NetBed(0) as bed:
        drop_everything(bed.router, loss)
        p = bed.start(bed.router, swarm_cmd(
            "run", *args, "--trace", "--quiet", "--out", str(out), "--listen",
            f"tcp/127.0.0.1:{ROUTER_PORT}", "--name", unique_name("lossy"), "--transport",
            transport, "--timeout", "60"), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
            text=True)
        try:
            _, err = p.communicate(timeout=170)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            _, err = p.communicate()
    assert p.returncode == 0, err
    assert_over(out, transport)
    assert_same_run(out, tmp_path / "sim")
    s = summary(out)
    assert s["status"] == "complete" and s["missed_actions"] == 0, s
