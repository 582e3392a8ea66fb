"""A router per host, without starting a swarm: the access lists of each link, the
credentials of every process, and swarm run --hosts refused where it cannot run.
(tests/test_swarm_hosts.py runs swarms on hosts.)"""
import json
import os

import pytest

from agreeswarm.cli import hosts
from agreeswarm.bus import security
from agreeswarm.cli import main
from agreeswarm.exits import UsageError
from agreeswarm.rules.config import RunConfig
from agreeswarm.swarm import netbed
from agreeswarm.swarm.launch_record import Launch, View
from agreeswarm.swarm.swarm_settings import defaults

S = "swarm/lab"


def rules(acl: dict) -> dict:
    return {r["id"]: r for r in acl["rules"]}


def puts(acl: dict, role: str, flow: str) -> set:
    return {k for r in acl["rules"] if r["id"].startswith(f"{role}-{flow}-")
            and "put" in r["messages"] for k in r["key_exprs"]}


def test_modules_split_over_hosts_as_evenly_as_their_ids_allow():
    split = [security.host_of(i, 100, 8) for i in range(100)]
    assert split == sorted(split) and set(split) == set(range(8))
    assert {split.count(h) for h in range(8)} == {12, 13}
    assert [security.host_of(i, 16, 8) for i in (6, 7, 10, 11)] == [3, 3, 5, 5]


def test_each_host_router_link_carries_only_what_its_modules_may_say_and_hear():
    """16 modules on 8 hosts: host 3 has modules 6 and 7, host 5 modules 10 and 11."""
    world, routers = security.hosts_access_lists("lab", 16, 8)
    subjects = {s["id"]: s for s in world["subjects"]}
    assert subjects["router-3"] == {"id": "router-3", "cert_common_names": ["router-3"]}
    assert set(subjects) == {f"router-{h}" for h in range(8)} | {"observer"}  # no module
    sent = puts(world, "router-3", "ingress")  # what router 3's link may bring
    assert f"{S}/world/act/6" in sent and f"{S}/module/*/relay/7" in sent
    assert not any(k.endswith(("/10", "/11", "/5")) for k in sent), sent
    heard = puts(world, "router-3", "egress")  # what the world's router sends down it
    assert f"{S}/module/6/obs" in heard and f"{S}/module/7/agree/*" in heard
    assert f"{S}/module/*/hello" in heard and not any("/module/10/" in k for k in heard)
    # host router 3: its own modules, by user name, and the world's router, by certificate
    r3 = routers[3]
    subjects = {s["id"]: s for s in r3["subjects"]}
    assert subjects == {"module-6": {"id": "module-6", "usernames": ["module-6"]},
                        "module-7": {"id": "module-7", "usernames": ["module-7"]},
                        "world": {"id": "world", "cert_common_names": ["world"]}}
    assert puts(r3, "module-6", "ingress") == puts(security.access_list("lab", 16),
                                                   "module-6", "ingress")
    assert puts(r3, "world", "egress") == sent and puts(r3, "world", "ingress") == heard
    assert r3["default_permission"] == "deny"


def test_the_credentials_of_a_swarm_on_hosts(tmp_path):
    d = tmp_path / "creds"
    security.make_hosts(d, "lab", 16, 8, ["10.80.0.1"], "tls/10.80.0.1:7447", passwords=True)
    names = {p.name for p in d.iterdir()}
    assert {"ca.pem", "world.json", "world.pem", "observer.json5", "router-3.json",
            "users-router-3.txt", "module-6.json"} <= names and "ca.key" not in names
    for p in d.iterdir():
        assert oct(p.stat().st_mode & 0o777) == "0o600", p
    r3 = security.load(d / "router-3.json", "router-3")
    assert security.read(d / "router-3.json", "router-3").modules == (6, 7)
    users = (d / "users-router-3.txt").read_text().splitlines()
    assert [u.split(":")[0] for u in users] == ["module-6", "module-7"]
    assert r3["transport"]["auth"]["usrpwd"]["dictionary_file"].endswith("users-router-3.txt")
    tls = r3["transport"]["link"]["tls"]
    assert tls["connect_certificate"].endswith("router-3.pem") and tls["verify_name_on_connect"]
    world = security.load(d / "world.json", "world")
    assert "usrpwd" not in world["transport"].get("auth", {})  # only certificates reach it
    assert world["transport"]["link"]["tls"]["enable_mtls"]
    assert len(security.read(d / "world.json", "world").verify_keys) == 16
    assert security.read(d / "module-6.json", "module-6").signing_key
    keys = tmp_path / "keys"  # across machines: certificates for every process
    security.make_hosts(keys, "lab", 16, 8, ["10.0.0.1"], "tls/10.0.0.1:7447", passwords=False)
    r3 = security.load(keys / "router-3.json", "router-3")
    assert "auth" not in r3["transport"] and r3["transport"]["link"]["tls"]["listen_certificate"]
    subjects = {s["id"]: s for s in r3["access_control"]["subjects"]}
    assert subjects["module-6"] == {"id": "module-6", "cert_common_names": ["module-6"]}
    m6 = json.loads((keys / "module-6.json").read_text())
    assert m6["transport"]["link"]["tls"]["connect_certificate"].endswith("module-6.pem")
    assert (keys / "ca.key").exists()


def run(modules=100, **view) -> Launch:
    """swarm run --hosts 8's launch, of ``modules`` modules."""
    return Launch("run", defaults("run", hosts=8), run=RunConfig(modules=modules),
                  view=View(**view))


def test_swarm_run_hosts_is_refused_in_one_line_where_it_cannot_run(monkeypatch, capsys):
    hosts.check(run())  # root, with ip: fine
    with pytest.raises(UsageError, match="more hosts than the run's 6 modules"):
        hosts.check(run(6))
    with pytest.raises(UsageError, match="--watch cannot reach the world's router"):
        hosts.check(run(watch=True))
    with pytest.raises(UsageError, match="--web cannot reach the world's router"):
        hosts.check(run(web=9090))
    monkeypatch.setattr(netbed.shutil, "which", lambda tool: None)
    with pytest.raises(UsageError, match=r"needs the `ip` command \(iproute2\)"):
        hosts.check(run())
    monkeypatch.setattr(netbed.os, "geteuid", lambda: 1000)
    assert main(["run", "--hosts", "2", "--modules", "6", "--shape", "3x2", "--out",
                 "/nonexistent/never"]) == 2
    err = capsys.readouterr().err
    assert err.strip() == "swarm run: error: --hosts makes network namespaces: run it as root"
    assert not os.path.exists("/nonexistent/never")


def test_a_ctrl_c_while_the_bed_is_removed_comes_after_it_is_gone(monkeypatch):
    """A Ctrl-C in the middle of removing the namespaces and links (swarm run --hosts
    stopping) waits until every one is gone; it does not leave half of them behind."""
    import signal
    import time

    bed = netbed.NetBed(2)
    bed.made = [bed.router, *bed.hosts]  # as __enter__ leaves them
    calls = []

    def ip(*args, check=True):  # no namespace is made: each removal is recorded
        if not calls:
            os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.01)  # a KeyboardInterrupt now would cut the removal short
        calls.append(args)
    monkeypatch.setattr(netbed, "ip", ip)
    old = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with pytest.raises(KeyboardInterrupt):
            bed.__exit__(None, None, None)
    finally:
        signal.signal(signal.SIGINT, old)
    assert calls == [("netns", "del", ns) for ns in bed.made] + \
        [("link", "del", a) for a, _ in bed.links]
