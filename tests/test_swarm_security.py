"""A closed swarm: every process proves who it is, and may speak only as itself.

swarm run makes a user and password for the world, each module and an observer, and
its router enforces an access list that denies by default (agreeswarm/bus/security.py).
A rogue without credentials cannot join; module 5's credentials cannot speak for
module 3; bad credentials and certificates fail at once, naming the process."""
import json
import subprocess
import threading
import time

import pytest
import zenoh

from agreeswarm import bus
from agreeswarm.bus import security
from swarmutil import (SMALL, Group, assert_same_run, free_port, listening, run, run_id_of, sim,
                       summary, swarm_cmd, unique_name, wait_for)

pytestmark = pytest.mark.swarm  # every test here starts a swarm
BOOKS = {"bad": {}, "late": 0, "resent": {}, "duplicates": {}, "slowest_ms": 0.0}


def rogue(ep, name, conf_path, stop, sent, refused):
    """A client that answers every observation of module 3 with 'stay', as module 3,
    and speaks for module 3 on every key module 3 sends on."""
    while not stop.is_set():
        try:
            if conf_path is None:
                conf = bus.session_config("client", connect=[ep])
            else:
                wait_for(conf_path.exists, 60, str(conf_path))
                auth = security.load(conf_path)
                conf = bus.session_config("client", connect=[ep], security=auth)
            session = zenoh.open(conf)
            break
        except Exception:
            refused[0] += 1
            time.sleep(0.2)
    else:
        return
    with session:
        run_id = run_id_of(session, name, stop)
        base = {"src": 3, "g": 0}
        while not stop.is_set():
            for e in range(0, 12):
                for kind, key, m in (
                        ("act", "world/act/3", {"e": e, "t": 0, "a": 0}),
                        ("done", "world/done/3", {"e": e, "R": 9.0, "rounds": 1}),
                        ("theta", "world/theta/3", {"theta": bytes(8 * 256 * 9),
                                                    "books": BOOKS}),
                        ("agree", "module/2/agree/3", {
                            "e": e, "stage": "end", "t": 8, "round": 1, "phase": 0,
                            "R": 9.0, "rows": b"", "vals": b"", "quiet": b""}),
                        ("relay", "module/4/relay/3", {
                            "e": e, "round": 1, "complete": True, "have": b"\0", "ids": [3],
                            "Rs": [9.0], "ws": [1.0], "cells": [b""], "tallies": [b""],
                            "sigs": [b""]})):
                    session.put(f"swarm/{name}/{key}", bus.encode(kind, run_id or "", **base,
                                                                   **m))
                    sent[0] += 1
            time.sleep(0.01)


def _with_rogue(tmp_path, creds_of):
    name, ep = unique_name("sec"), f"tcp/127.0.0.1:{free_port()}"
    args = [*SMALL, "--episodes", "60", "--condition", "agree-all", "--seed", "51"]
    sim(tmp_path / "sim", args)
    out = tmp_path / "swarm"
    conf = None if creds_of is None else out / "credentials" / f"{creds_of}.json"
    stop, sent, refused = threading.Event(), [0], [0]
    t = threading.Thread(target=rogue, args=(ep, name, conf, stop, sent, refused), daemon=True)
    t.start()
    try:
        with Group() as g:
            code, _, err = run(g, swarm_cmd("run", *args, "--trace", "--quiet", "--out",
                                            str(out), "--listen", ep, "--name", name),
                               timeout=240)
    finally:
        stop.set()
        t.join(timeout=10)
    assert code == 0, err
    assert_same_run(out, tmp_path / "sim")
    s = summary(out)
    assert s["bad_messages"]["total"] == 0 and s["missed_actions"] == 0
    return sent[0], refused[0]


def test_a_rogue_without_credentials_cannot_join(tmp_path):
    sent, refused = _with_rogue(tmp_path, None)
    assert sent == 0 and refused > 0  # it never had a session


def test_module_5_cannot_speak_for_module_3(tmp_path):
    """Module 5's own credentials, on module 3's keys: the router drops every message."""
    sent, refused = _with_rogue(tmp_path, "module-5")
    assert sent > 100  # it was in, and spoke


def test_credentials_are_private_and_the_observer_config_is_whole(tmp_path):
    d = tmp_path / "creds"
    security.make_passwords(d, "lab", 3, "tcp/127.0.0.1:7447")
    assert oct(d.stat().st_mode & 0o777) == "0o700"
    for p in d.iterdir():
        assert oct(p.stat().st_mode & 0o777) == "0o600", p
    obs = json.loads((d / "observer.json5").read_text())
    assert obs["mode"] == "client" and obs["connect"]["endpoints"] == ["tcp/127.0.0.1:7447"]
    assert obs["transport"]["auth"]["usrpwd"]["user"] == "observer"
    assert security.load(d / "module-2.json", "module-2")["transport"]["auth"]["usrpwd"]
    try:
        security.load(d / "module-2.json", "module-1")
        raise AssertionError("another module's credentials were taken")
    except security.SecurityError as e:
        assert "credentials of module 2, not of module 1" in str(e)
    acl = security.access_list("lab", 3)
    assert acl["default_permission"] == "deny"
    (m1,) = [r for r in acl["rules"] if r["id"] == "module-1-ingress-0"]
    assert "swarm/lab/world/act/1" in m1["key_exprs"]
    assert not any("/act/2" in k for k in m1["key_exprs"])


def _module_alone(tmp_path, ep, name, creds, i=3):
    r = subprocess.run(swarm_cmd("module", "--id", str(i), "--connect", ep, "--name", name,
                                 "--credentials", str(creds), "--timeout", "30", "--state",
                                 str(tmp_path / "state")),
                       capture_output=True, text=True, timeout=60)
    return r


def test_bad_credentials_fail_at_once_naming_the_process(tmp_path):
    name, ep = unique_name("bad"), f"tcp/127.0.0.1:{free_port()}"
    out = tmp_path / "swarm"
    with Group() as g:
        g.start(swarm_cmd("run", *SMALL, "--episodes", "100000", "--quiet", "--out", str(out),
                          "--listen", ep, "--name", name),
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        wait_for((out / "credentials" / "module-3.json").exists, 60, "the credentials")
        creds = json.loads((out / "credentials" / "module-3.json").read_text())
        creds["transport"]["auth"]["usrpwd"]["password"] = "not it"
        wrong = tmp_path / "wrong.json"
        wrong.write_text(json.dumps(creds))
        t0 = time.monotonic()
        r = _module_alone(tmp_path, ep, name, wrong)
        assert r.returncode == 1 and time.monotonic() - t0 < 20
        assert "module 3" in r.stderr and "refused" in r.stderr, r.stderr
        assert "Traceback" not in r.stderr
        r = _module_alone(tmp_path, ep, name, out / "credentials" / "module-5.json")
        assert r.returncode == 1 and "credentials of module 5, not of module 3" in r.stderr


def test_a_certificate_of_another_authority_fails_at_once(tmp_path):
    name = unique_name("tls")
    port = free_port()
    mine, theirs = tmp_path / "keys", tmp_path / "other"
    for d in (mine, theirs):
        r = subprocess.run(swarm_cmd("keys", str(d), "--modules", "6", "--name", name),
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == 0, r.stderr
    with Group() as g:
        world = g.start(swarm_cmd("world", *SMALL, "--episodes", "2", "--quiet", "--listen",
                                  f"tls/127.0.0.1:{port}", "--name", name, "--credentials",
                                  str(mine / "world.json"), "--out", str(tmp_path / "w"),
                                  "--timeout", "30"),
                        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        wait_for(lambda: listening(f"tls/127.0.0.1:{port}"), 60, "the world to listen")
        t0 = time.monotonic()
        r = _module_alone(tmp_path, f"tls/127.0.0.1:{port}", name, theirs / "module-3.json")
        assert r.returncode == 1 and time.monotonic() - t0 < 20, r.stderr
        assert "module 3" in r.stderr and "refused" in r.stderr and "Traceback" not in r.stderr
        assert world.poll() is None  # the world goes on waiting for its own modules


def test_a_zenoh_config_of_the_users_is_merged_and_collisions_named(tmp_path):
    name, ep = unique_name("zc"), f"tcp/127.0.0.1:{free_port()}"
    conf = tmp_path / "mine.json5"
    conf.write_text('{ mode: "peer", transport: { unicast: { max_links: 2 } } }')
    with Group() as g:
        code, _, err = run(g, swarm_cmd("run", *SMALL, "--episodes", "2", "--quiet", "--out",
                                        str(tmp_path / "swarm"), "--listen", ep, "--name", name,
                                        "--zenoh-config", str(conf)), timeout=180)
    assert code == 0, err
    assert "--zenoh-config sets mode, which the swarm sets itself" in err
    assert "max_links" not in err  # a key of the user's own, taken as it is
    bad = tmp_path / "bad.json5"
    bad.write_text("{ not json5")
    r = subprocess.run(swarm_cmd("module", "--id", "0", "--zenoh-config", str(bad),
                                 "--connect", ep, "--state", str(tmp_path / "s")),
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "--zenoh-config" in r.stderr and "Traceback" not in r.stderr
    # refused before anything is written: no credentials in a run folder
    r = subprocess.run(swarm_cmd("run", *SMALL, "--zenoh-config", str(bad), "--listen", ep,
                                 "--out", str(tmp_path / "refused")),
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "--zenoh-config" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "refused").exists()
