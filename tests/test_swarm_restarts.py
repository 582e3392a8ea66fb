"""Faults survived: modules killed mid-episode and during agreement come back, the whole
swarm killed resumes, random kills leave the run as it would have been; bad resumes
are refused by name and touch nothing.

Each test compares with `swarm sim` of the same settings: the integer fields of the
traces identical, floats within 1e-9 (swarmutil.assert_same_run). The kills are timed
by the swarm's observer (a closed swarm, read-only credentials), and every process is
ended by its process group."""
import json
import os
import queue
import random
import signal
import subprocess
import threading
import time

import numpy as np
import pytest

from agreeswarm import bus
from agreeswarm.files.checkpoint import NAME, Checkpoint
from swarmutil import (SMALL, Group, assert_same_run, free_port, kill_session, module_pid,
                       observer_config, open_when_up, our_processes, sim, summary, swarm_cmd,
                       unique_name, wait_for)

pytestmark = pytest.mark.swarm  # every test here starts a swarm

T = 8  # SMALL's episode length


def sigkill(pid: int) -> None:
    os.kill(pid, signal.SIGKILL)


class Killer:
    """Listens on a swarm's keys as its observer; kills module ``who`` when
    ``when(kind, key, msg)`` first holds (from this thread, not from Zenoh's), or does
    ``action(pid)`` to it instead."""

    def __init__(self, out, name: str, plans, action=sigkill):
        self.out, self.name, self.plans, self.action = out, name, list(plans), action
        self.q: queue.SimpleQueue = queue.SimpleQueue()
        self.stop = threading.Event()
        self.killed: list[tuple[int, str]] = []
        self.threads = [threading.Thread(target=self._listen, daemon=True),
                        threading.Thread(target=self._kill, daemon=True)]

    def __enter__(self):
        for t in self.threads:
            t.start()
        return self

    def __exit__(self, *exc):
        self.stop.set()
        self.q.put(None)
        for t in self.threads:
            t.join(timeout=10)

    def _listen(self):
        session = open_when_up(observer_config(self.out), self.stop)
        if session is None:
            return
        with session:  # only the keys the plans watch: a listener that keeps up
            subs = [session.declare_subscriber(f"swarm/{self.name}/{k}", self.q.put)
                    for k in ("module/2/obs", "module/*/agree/4", "module/*/relay/4",
                              "module/*/counts/4", "world/done/4")]
            self.stop.wait()
            for sub in subs:
                sub.undeclare()

    def _kill(self):
        keys = bus.Keys(self.name)
        while self.plans:
            s = self.q.get()
            if s is None:
                return
            key = str(s.key_expr)
            try:
                kind, dst, src = keys.parse(key)
                msg = bus.decode(kind, s.payload.to_bytes())
            except bus.BadMessage:
                continue
            for plan in list(self.plans):
                who, when, label = plan
                if when(kind, key, msg):
                    pid = module_pid(self.out, who)
                    if pid:
                        self.action(pid)
                        self.killed.append((who, label))
                        self.plans.remove(plan)


def mid_episode(e):
    return lambda kind, key, m: kind == "obs" and m.e == e and m.t == T // 2


def in_agreement(e, module):
    def when(kind, key, m):
        if getattr(m, "e", None) != e or getattr(m, "src", None) != module:
            return False
        return kind in ("agree", "relay", "counts") or kind == "done"
    return when


# flood-mean is flood with unit weights: the same relays, so the same faults
CASES = [("dgaps", "neighbour-average"), ("agree-all", "neighbour-average"),
         ("agree-all", "pairwise"), ("agree-all", "flood"),
         ("centralized", "neighbour-average")]


@pytest.mark.parametrize("condition,agreement", CASES, ids=[f"{c}-{a}" for c, a in CASES])
def test_modules_killed_mid_episode_and_in_agreement_come_back(tmp_path, condition, agreement):
    name, ep = unique_name("kill"), f"tcp/127.0.0.1:{free_port()}"
    args = [*SMALL, "--episodes", "10", "--condition", condition, "--agreement", agreement,
            "--seed", "41"]
    sim(tmp_path / "sim", args)
    out = tmp_path / "swarm"
    # dgaps agrees on nothing: its second module dies as it reports the end of episode 6
    plans = [(2, mid_episode(3), "mid-episode"), (4, in_agreement(6, 4), "in agreement")]
    with Group() as g, Killer(out, name, plans) as k:
        p = g.start(swarm_cmd("run", *args, "--trace", "--quiet", "--out", str(out),
                              "--listen", ep, "--name", name),
                    stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        _, err = p.communicate(timeout=240)
        assert p.returncode == 0, err
        wait_for(lambda: not our_processes(name), 10, "no process left")
    assert [w for w, _ in k.killed] == [2, 4], (k.killed, err)
    assert_same_run(out, tmp_path / "sim")
    s = summary(out)
    assert s["status"] == "complete"
    restarts = s["restarts"]
    # on a loaded machine a kill may land an episode or so after the message that set it
    assert [r["module"] for r in restarts] == [2, 4]
    assert 3 <= restarts[0]["episode"] <= restarts[1]["episode"]
    assert all("killed by SIGKILL" in r["cause"] for r in restarts)
    assert "module 2" in err and "starting it again" in err


def test_an_episode_that_stalls_runs_again_as_it_would_have_been(tmp_path):
    """Module 4 hangs (SIGSTOP) in the agreement of episode 5 for longer than the world's
    --timeout, but not so long that Zenoh drops its session: nobody left, yet the episode
    cannot end, as when a message is lost. The world runs the episode again.
    neighbour-average: its 65 rounds there leave the stop time to land in the agreement."""
    name, ep = unique_name("stall"), f"tcp/127.0.0.1:{free_port()}"
    args = [*SMALL, "--episodes", "10", "--condition", "agree-all", "--agreement",
            "neighbour-average", "--seed", "45"]
    sim(tmp_path / "sim", args)
    out = tmp_path / "swarm"
    timers: list[threading.Timer] = []

    def hang(pid: int) -> None:
        os.kill(pid, signal.SIGSTOP)
        timers.append(threading.Timer(7.0, os.kill, (pid, signal.SIGCONT)))
        timers[-1].start()

    with Group() as g, Killer(out, name, [(4, in_agreement(5, 4), "hung")], hang) as k:
        p = g.start(swarm_cmd("run", *args, "--trace", "--quiet", "--out", str(out),
                              "--listen", ep, "--name", name, "--timeout", "5"),
                    stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            _, err = p.communicate(timeout=240)
        finally:
            for t in timers:
                t.join()
        assert p.returncode == 0, err
        wait_for(lambda: not our_processes(name), 10, "no process left")
    assert k.killed == [(4, "hung")]
    assert_same_run(out, tmp_path / "sim")
    s = summary(out)
    assert s["status"] == "complete" and s["restarts"] == []
    [replay] = s["replays"]
    assert replay["episode"] >= 5 and "did not finish" in replay["cause"]
    assert "runs again" in err


def test_chaos_random_kills_leave_the_run_as_it_would_have_been(tmp_path):
    name, ep = unique_name("chaos"), f"tcp/127.0.0.1:{free_port()}"
    args = [*SMALL, "--episodes", "150", "--condition", "agree-all", "--agreement", "flood",
            "--seed", "43"]
    sim(tmp_path / "sim", args)
    out = tmp_path / "swarm"
    rng = random.Random(7)
    kills = 0
    with Group() as g:
        p = g.start(swarm_cmd("run", *args, "--trace", "--quiet", "--out", str(out),
                              "--listen", ep, "--name", name, "--restarts", "5"),
                    stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        wait_for(lambda: (out / "curve.csv").exists() and
                 len((out / "curve.csv").read_text().splitlines()) > 2, 120, "episodes")
        while kills < 5 and p.poll() is None:
            time.sleep(rng.uniform(0.2, 1.0))
            pid = module_pid(out, rng.randrange(6))
            if pid and p.poll() is None:
                os.kill(pid, signal.SIGKILL)
                kills += 1
        _, err = p.communicate(timeout=300)
        assert p.returncode == 0, err
        wait_for(lambda: not our_processes(name), 10, "no process left")
    assert kills >= 3
    assert_same_run(out, tmp_path / "sim")
    assert summary(out)["status"] == "complete"


def test_a_killed_swarm_resumes_as_the_same_run(tmp_path):
    name, ep = unique_name("resume"), f"tcp/127.0.0.1:{free_port()}"
    args = [*SMALL, "--episodes", "40", "--condition", "agree-all", "--agreement",
            "neighbour-average", "--seed", "44"]
    sim(tmp_path / "sim", args)
    out = tmp_path / "swarm"
    with Group() as g:
        p = g.start(swarm_cmd("run", *args, "--trace", "--quiet", "--out", str(out),
                              "--listen", ep, "--name", name, "--checkpoint-every", "5"),
                    stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        wait_for(lambda: (out / NAME).exists() and Checkpoint.load(out / NAME).episode >= 10,
                 180, "a checkpoint at episode 10")
        kill_session(p.pid)  # the launcher, the world and every module, all at once
        p.wait()
        wait_for(lambda: not our_processes(name), 10, "the killed swarm gone")
    at = Checkpoint.load(out / NAME).episode
    assert 10 <= at < 40
    with Group() as g:
        p = g.start(swarm_cmd("run", "--resume", str(out), "--quiet", "--listen", ep,
                              "--name", name), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                    text=True)
        _, err = p.communicate(timeout=240)
        assert p.returncode == 0, err
    assert_same_run(out, tmp_path / "sim")


def _files(d):
    return {str(p.relative_to(d)): p.read_bytes() for p in d.rglob("*") if p.is_file()}


def test_bad_resumes_are_refused_by_name_and_touch_nothing(tmp_path):
    name, ep = unique_name("badres"), f"tcp/127.0.0.1:{free_port()}"
    out, other = tmp_path / "swarm", tmp_path / "other"
    for d, seed in ((out, "45"), (other, "46")):
        with Group() as g:
            p = g.start(swarm_cmd("run", *SMALL, "--episodes", "4", "--seed", seed, "--quiet",
                                  "--out", str(d), "--listen", ep, "--name", name),
                        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            _, err = p.communicate(timeout=180)
            assert p.returncode == 0, err
    before = _files(out)

    def refused(*extra, why):
        r = subprocess.run(swarm_cmd("run", "--resume", str(out), "--episodes", "8", *extra,
                                     "--listen", ep, "--name", name),
                           capture_output=True, text=True, timeout=120)
        assert r.returncode == 2 and why in r.stderr, r.stderr
        assert len(r.stderr.strip().splitlines()) == 1, r.stderr
        assert _files(out) == before

    refused("--seed", "9", why="seed (45 in the run, 9 given)")
    # module 3's state taken from another run
    mine = out / "modules" / "3"
    saved = {p.name: p.read_bytes() for p in mine.iterdir()}
    for p in mine.iterdir():
        p.unlink()
    for p in (other / "modules" / "3").iterdir():
        (mine / p.name).write_bytes(p.read_bytes())
    before = _files(out)
    refused(why="module 3: the state in")
    for p in mine.iterdir():
        p.unlink()
    for n, b in saved.items():
        (mine / n).write_bytes(b)
    data = bytearray((out / NAME).read_bytes())
    data[len(data) // 3] ^= 0x55
    (out / NAME).write_bytes(bytes(data))
    before = _files(out)
    refused(why="is damaged")
    assert json.loads((out / "summary.json").read_text())["episodes"] == 4
    assert np.isfinite(np.load(out / "policies.npz")["theta"]).all()
