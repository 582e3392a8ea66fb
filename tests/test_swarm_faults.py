"""Faults: junk on the swarm's keys, a killed module, modules that never come.

Junk is dropped, counted and logged, and the run's results stay exactly the clean
run's. A module that dies with no restarts left (``--restarts 0``) ends the run
cleanly, names the module, and leaves no process (tests/test_swarm_restarts.py has the
modules that come back)."""
import os
import queue
import random
import re
import signal
import subprocess
import threading
import time

import msgpack
import numpy as np
import pytest

from agreeswarm import bus, exits
from agreeswarm.files.outputs import read_curve, read_trace
from swarmutil import (SMALL, Group, assert_same_run, free_port, in_session, kill_session,
                       module_pid, open_when_up, our_processes, run, run_id_of, sim, summary,
                       swarm_cmd, unique_name, wait_for)

pytestmark = pytest.mark.swarm  # every test here starts a swarm


def pack(kind: str, run_id: str, **fields) -> bytes:
    """A payload as the wire lays it out (an array in the schema's order), with whatever
    fields are given: leave some out, or give a wrong one, to make junk."""
    values = [bus.PROTOCOL, run_id]
    for name in (f.name for f in bus.kinds.kind(kind).fields):
        if name not in fields:
            break
        values.append(fields[name])
    return msgpack.packb(values)


def junk_payloads(run_id: str, rng: random.Random):
    """Payloads that are not ours, each with the reason it must be refused."""
    yield "world/act/1", rng.randbytes(rng.randint(0, 40))  # not msgpack, or not an array
    yield "module/2/obs", rng.randbytes(rng.randint(1, 40))
    yield "module/3/agree/2", rng.randbytes(rng.randint(1, 40))
    yield "module/*/hello", msgpack.packb({"v": bus.PROTOCOL})  # a msgpack map
    yield "world/done/4", msgpack.packb([99, run_id])  # another protocol
    yield "world/act/2", pack("act", run_id, src=2, e=0)  # missing fields
    yield "world/act/3", pack("act", run_id, src=3, e=0, g=0, t="x", a=1)  # a type
    for a in (9, -1, 100):  # actions outside 0..8
        yield "world/act/4", pack("act", run_id, src=4, e=0, g=0, t=0, a=a)
    yield "world/act/5", pack("act", run_id, src=1, e=0, g=0, t=0, a=1)  # wrong sender
    yield "world/act/0", pack("act", run_id, src=0, e=10 ** 6, g=0, t=3, a=1)  # no such step
    yield "module/1/obs", pack("obs", run_id, e=10 ** 6, g=0, t=0, o=3, dx=0, missed=False,
                               links=[])
    yield "module/1/agree/0", pack("agree", run_id, src=0, e=10 ** 6, g=0, stage="end", t=8,
                                   round=5, phase=0, R=1.0, rows=b"", vals=b"",
                                   quiet=b"")  # a round of no episode under way
    yield "module/1/relay/0", pack("relay", run_id, src=0, e=10 ** 6, g=0, round=2,
                                   complete=False, have=b"\0", ids=[0], Rs=[1.0], ws=[2.0],
                                   cells=[b""], tallies=[b""], sigs=[b""])  # likewise
    yield "module/2/relay/1", pack("relay", run_id, src=1, e=0, g=0, round=1, complete=False,
                                   have=b"\0", ids=[0, 1], Rs=[1.0], ws=[2.0], cells=[b""],
                                   tallies=[b""], sigs=[b""])  # lengths
    yield "module/5/end", pack("end", run_id, e=0)
    yield "world/bogus/1", b"hello"  # not one of our keys
    yield "module/x/obs", b"hello"
    yield "world/act/2", pack("act", "someone-else", src=2, e=0, g=0, t=0, a=1)  # another run


@pytest.mark.parametrize("agreement", ["neighbour-average", "flood"])  # flood-mean: flood's relays
def test_junk_and_duplicates_on_the_keys_change_nothing(tmp_path, agreement):
    """An open bus (--open: junk must get in to be refused): a client with no part in the
    run sprays junk on every kind of key, and sends every agreement message it sees a
    second time. The junk is bad, the copies are duplicates; the run is unchanged."""
    name, port = unique_name("junk"), free_port()
    ep = f"tcp/127.0.0.1:{port}"
    args = [*SMALL, "--episodes", "40", "--condition", "agree-all", "--agreement", agreement,
            "--seed", "11"]
    sim(tmp_path / "sim", args)
    sent = [0]
    dupes: list = []
    stop = threading.Event()

    def spam():
        rng = random.Random(5)
        session = open_when_up(bus.session_config("client", connect=[ep]), stop)
        if session is None:
            return
        with session:
            run_id = run_id_of(session, name, stop)
            seen: queue.SimpleQueue = queue.SimpleQueue()
            copied: set = set()
            subs = [session.declare_subscriber(f"swarm/{name}/module/*/{kind}/*", seen.put)
                    for kind in ("agree", "relay")]
            while not stop.is_set():
                for key, payload in junk_payloads(run_id or "", rng):
                    session.put(f"swarm/{name}/{key}", payload)
                    sent[0] += 1
                while not seen.empty():  # a second copy of a real message, once
                    s = seen.get()
                    key, payload = str(s.key_expr), s.payload.to_bytes()
                    if (key, payload) not in copied:  # our own copies come back to us
                        copied.add((key, payload))
                        session.put(key, payload)
                        dupes.append(key)
                time.sleep(0.01)
            for sub in subs:
                sub.undeclare()

    t = threading.Thread(target=spam, daemon=True)
    t.start()
    try:
        with Group() as g:
            code, out, err = run(g, swarm_cmd(
                "run", *args, "--trace", "--quiet", "--out", str(tmp_path / "swarm"),
                "--listen", ep, "--name", name, "--open"), timeout=180)
    finally:
        stop.set()
        t.join(timeout=10)
    assert code == 0, err
    assert sent[0] > 100 and len(dupes) > 50
    assert_same_run(tmp_path / "swarm", tmp_path / "sim")
    s = summary(tmp_path / "swarm")
    bad = s["bad_messages"]
    assert bad["total"] > 0 and bad["world"] and bad["modules"]
    assert "dropped a message on swarm/" in err  # logged with its key and the reason
    reasons = " ".join(bad["world"]) + " ".join(r for m in bad["modules"].values() for r in m)
    for why in ("not msgpack", "outside 0..8", "does not match the key", "missing field",
                "unknown key", "another run", "lists of one length"):
        assert why in reasons, why
    # the second copies of real messages: duplicates, dropped and counted as such, not bad
    kind = "agree" if agreement == "neighbour-average" else "relay"
    assert s["recovered"]["modules"]["duplicates"].get(kind, 0) > 50, s["recovered"]
    assert "a second message" not in reasons
    assert s["missed_actions"] == 0


def test_a_module_that_does_not_come_back_ends_the_run_cleanly(tmp_path):
    """Killed again after its one restart, the module is gone: the world waits its rejoin
    timeout, names the module, stops the others (which are not started again), and
    leaves every other module's theta and its last checkpoint."""
    name = unique_name("kill")
    out = tmp_path / "swarm"
    with Group() as g:
        p = g.start(swarm_cmd("run", *SMALL, "--episodes", "100000", "--condition", "agree-all",
                              "--quiet", "--out", str(out), "--listen",
                              f"tcp/127.0.0.1:{free_port()}", "--name", name, "--restarts",
                              "1", "--rejoin-timeout", "3"),
                    stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        wait_for(lambda: (out / "curve.csv").exists() and
                 len((out / "curve.csv").read_text().splitlines()) > 3, 90, "episodes")
        victim = module_pid(out, 3)
        assert victim is not None
        os.kill(victim, signal.SIGKILL)
        wait_for(lambda: module_pid(out, 3) not in (None, victim), 30, "module 3 back")
        os.kill(module_pid(out, 3), signal.SIGKILL)
        _, err = p.communicate(timeout=60)
        assert p.returncode == 1, err
        assert "module 3" in err and "SIGKILL" in err and "no restarts left" in err, err
        assert err.count("starting it again") == 1, err  # only module 3, once
        assert "go on with: swarm run --resume" in err
        wait_for(lambda: not our_processes(name), 10, "no process left")
    s = summary(out)
    assert s["status"].startswith("failed") and "module 3 did not come back" in s["status"]
    curve = read_curve(out / "curve.csv")
    assert len(curve["episode"]) == s["episodes"] >= 3
    theta = np.load(out / "policies.npz")["theta"]
    assert np.isnan(theta[3]).all() and np.isfinite(np.delete(theta, 3, axis=0)).all()
    from agreeswarm.files.checkpoint import NAME, Checkpoint
    assert Checkpoint.load(out / NAME).episode == s["episodes"]


def test_world_names_the_modules_that_never_came(tmp_path):
    name, ep = unique_name("late"), f"tcp/127.0.0.1:{free_port()}"
    with Group() as g:
        # the modules wait for a world to answer; it waits 6 s for all six of them
        mods = [g.start(swarm_cmd("module", "--id", str(i), "--connect", ep, "--name", name,
                                  "--state", str(tmp_path / "states" / str(i)),
                                  "--timeout", "30"),
                        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
                for i in (0, 2, 3, 5)]
        wait_for(lambda: all((tmp_path / "states" / str(i) / "pid").exists()
                             for i in (0, 2, 3, 5)), 60, "the modules to start")
        world = g.start(swarm_cmd("world", *SMALL, "--episodes", "2", "--quiet", "--listen", ep,
                                  "--name", name, "--timeout", "6", "--out", str(tmp_path / "w")),
                        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        _, err = world.communicate(timeout=60)
        assert world.returncode == 1
        assert "modules 1, 4 did not appear within 6 s" in err, err
        for m in mods:  # told by the world, they stop too
            _, merr = m.communicate(timeout=30)
            assert m.returncode == exits.STOPPED and "stopped the run" in merr, merr


def test_a_module_that_misses_the_deadline_stays_put(tmp_path):
    """A frozen module misses steps: it stays where it is, is told, and the run goes on."""
    name = unique_name("slow")
    out = tmp_path / "swarm"
    with Group() as g:
        p = g.start(swarm_cmd("run", *SMALL, "--episodes", "400", "--condition", "dgaps",
                              "--deadline", "0.2", "--trace", "--quiet", "--out", str(out),
                              "--listen", f"tcp/127.0.0.1:{free_port()}", "--name", name),
                    stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        wait_for(lambda: (out / "curve.csv").exists() and
                 len((out / "curve.csv").read_text().splitlines()) > 2, 90, "episodes")
        victim = module_pid(out, 2)
        assert victim is not None and p.poll() is None
        # A freeze that starts after the module's last action of an episode finds the
        # world waiting for its update, not for an action (that wait has no deadline);
        # three freezes make a run with no missed step vanishingly unlikely.
        for _ in range(3):
            os.kill(victim, signal.SIGSTOP)  # shorter than the liveliness lease
            time.sleep(1.0)
            os.kill(victim, signal.SIGCONT)
            time.sleep(0.3)
        _, err = p.communicate(timeout=120)
        assert p.returncode == 0, err
    assert "module 2 missed the action deadline" in err
    s = summary(out)
    assert s["status"] == "complete"
    steps = [r for r in read_trace(out / "trace.jsonl") if "t" in r]
    # on a loaded host another module may miss the 0.2 s deadline too: every miss counts,
    # and every module that missed stays put
    missed = [(r, i) for r in steps for i, a in enumerate(r["actions"]) if a == -1]
    assert len(missed) == s["missed_actions"]
    assert all(not r["moved"][i] for r, i in missed)
    assert sum(1 for r, i in missed if i == 2) >= 3


def test_ctrl_c_stops_every_process(tmp_path):
    """Ctrl-C to swarm run: one line says so (the launcher's; its children are quiet), the
    world's progress into a pipe is plain lines, exit 130, and no process is left."""
    name = unique_name("intr")
    out = tmp_path / "swarm"
    with Group() as g:
        p = g.start(swarm_cmd("run", *SMALL, "--episodes", "100000", "--out", str(out),
                              "--listen", f"tcp/127.0.0.1:{free_port()}", "--name", name),
                    stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            wait_for(lambda: (out / "curve.csv").exists() and
                     len((out / "curve.csv").read_text().splitlines()) > 2, 90, "episodes")
            os.kill(p.pid, signal.SIGINT)
            _, err = p.communicate(timeout=60)
            assert p.returncode == 130, err
            said = [line for line in err.splitlines() if "interrupted" in line]
            assert len(said) == 1 and said[0].startswith("swarm run: interrupted;"), err
            assert "\r" not in err and re.search(r"^agree-all \d+/100000 episodes  .* ep/s  "
                                                 r"CoM\(last \d+\)=.*  left ", err, re.M), err
            wait_for(lambda: not our_processes(name) and in_session(p.pid) == [], 10,
                     "no process left")
        finally:
            kill_session(p.pid)
    s = summary(out)
    assert s["status"] == "interrupted"
    assert len(read_curve(out / "curve.csv")["episode"]) == s["episodes"] >= 2


@pytest.mark.parametrize("delay", [0.0, 0.6, 1.5])
def test_sigterm_while_the_children_start_says_interrupted_once_and_no_traceback(
        tmp_path, delay):
    """SIGTERM to swarm run while its world and modules are still starting (reading their
    arguments, loading the compiled rules): the one line of the launcher, exit 130, and
    no child's traceback (a KeyboardInterrupt raised inside Numba's callbacks was printed
    as one, and lost)."""
    out = tmp_path / "swarm"
    with Group() as g:
        p = g.start(swarm_cmd("run", *SMALL, "--episodes", "100000", "--out", str(out),
                              "--listen", f"tcp/127.0.0.1:{free_port()}", "--quiet",
                              "--name", unique_name("term")),
                    stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:  # the credentials are written just before the children start
            wait_for((out / "credentials" / "world.json").exists, 90, "the children start")
            time.sleep(delay)
            os.kill(p.pid, signal.SIGTERM)
            _, err = p.communicate(timeout=60)
        finally:
            kill_session(p.pid)
    assert p.returncode == 130, err
    assert "Traceback" not in err, err
    said = [line for line in err.splitlines() if "interrupted" in line]
    assert len(said) == 1 and said[0].startswith("swarm run: interrupted;"), err
