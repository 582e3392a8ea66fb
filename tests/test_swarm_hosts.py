"""A swarm across hosts: the modules live in network namespaces of their own, joined
to the world server's namespace by veth pairs, and learn exactly as `swarm sim` does:
each a client of the world's router, or (swarm run --hosts, swarm router) of a router
of its host's own, the routers joined to the world's.

The namespaces get unique names and are removed in every outcome. The first test is
skipped, with the reason, only where network namespaces cannot be made; swarm run
--hosts needs root and `ip`, which CI has (.ci/run).
"""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from agreeswarm.swarm.netbed import NetBed, ip, tools_missing
from swarmutil import (SMALL, Group, assert_same_run, assert_same_traffic, our_processes, run,
                       sim, summary, swarm_cmd, unique_name, wait_for)

pytestmark = pytest.mark.swarm  # every test here starts a swarm

PORT = 7447  # each namespace has its own ports
HERE = Path(__file__).parent


@pytest.fixture
def hosts():
    """The network bed's router host and two hosts (agreeswarm/swarm/netbed.py): host k is
    10.80.k.2, and reaches the router host at 10.80.k.1."""
    missing = tools_missing(("ip",))
    if missing:
        pytest.skip(missing)
    bed = NetBed(2, "as")
    try:
        bed.__enter__()
    except RuntimeError as e:
        pytest.skip(f"cannot make network namespaces here: {e}")
    try:
        yield bed
    finally:
        bed.__exit__()
        left = ip("netns", "list", check=False).stdout
        assert bed.tag not in left, f"namespaces left behind: {left}"


def test_modules_in_other_namespaces_learn_as_the_engine(tmp_path, hosts):
    """A closed swarm across hosts: mutual TLS with certificates from swarm keys, each
    module proving its id; the world, the router, enforces the access list."""
    bed = hosts
    args = [*SMALL, "--episodes", "4", "--condition", "agree-all", "--seed", "21"]
    sim(tmp_path / "sim", args)
    name = unique_name("hosts")
    keys = tmp_path / "keys"
    r = subprocess.run(swarm_cmd("keys", str(keys), "--modules", "6", "--name", name,
                                 "--host", bed.router_ip(0), "--host", bed.router_ip(1)),
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    logs = [tmp_path / f"module-{i}.err" for i in range(6)]
    with Group() as g:
        for i in range(6):  # modules 0-2 on one host, 3-5 on the other
            k = i // 3
            with logs[i].open("w") as log:  # the module writes to its own copy
                g.start(bed.on(bed.hosts[k], swarm_cmd(
                    "module", "--id", str(i), "--connect", f"tls/{bed.router_ip(k)}:{PORT}",
                    "--credentials", str(keys / f"module-{i}.json"),
                    "--state", str(tmp_path / f"host{k}" / str(i)),
                    "--name", name, "--timeout", "60")),
                    stdout=subprocess.DEVNULL, stderr=log)
        code, out, err = run(g, bed.on(bed.router, swarm_cmd(
            "world", *args, "--trace", "--quiet", "--listen", f"tls/0.0.0.0:{PORT}",
            "--credentials", str(keys / "world.json"), "--name", name,
            "--out", str(tmp_path / "swarm"))), timeout=120)
        said = "".join(f"module {i}: {f.read_text()}" for i, f in enumerate(logs))
        assert code == 0, err + said
        for p in g.procs[:-1]:
            assert p.wait(timeout=30) == 0, said
    assert "4 episodes" in out
    assert_same_run(tmp_path / "swarm", tmp_path / "sim")
    assert summary(tmp_path / "swarm")["bad_messages"]["total"] == 0


def test_a_router_per_host_with_swarm_keys_learns_as_the_engine_and_names_a_forger(tmp_path):
    """docs/swarm.md's many hosts, on two namespaces: swarm keys --routers 2 makes
    certificates for everyone; the world listens in its host, each host runs swarm
    router (its modules' TLS listener, on loopback) and its modules, each a client of
    its host's router, proving its id with its certificate. Module 1, on host 0, relays
    a forged record of module 4, on host 1, in every flood (tests/dishonest.py): its
    router lets it relay, and the signature catches the lie and names module 1; the
    run is the engine's."""
    args = [*SMALL, "--episodes", "4", "--condition", "agree-all", "--agreement", "flood",
            "--seed", "23"]
    sim(tmp_path / "sim", args)
    name, keys = unique_name("keys"), tmp_path / "keys"
    with NetBed(2, "kr") as bed:
        r = subprocess.run(swarm_cmd("keys", str(keys), "--modules", "6", "--routers", "2",
                                     "--name", name, *(f"--host={bed.router_ip(k)}"
                                                       for k in range(2))),
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == 0, r.stderr
        assert "swarm router --id K" in r.stdout
        logs = [tmp_path / f"{who}.err" for who in ("router-0", "router-1")]
        for k in range(2):
            with logs[k].open("w") as log:
                bed.start(bed.hosts[k], swarm_cmd(
                    "router", "--id", str(k), "--listen", f"tls/127.0.0.1:{PORT + 1}",
                    "--connect", f"tls/{bed.router_ip(k)}:{PORT}", "--name", name,
                    "--credentials", str(keys / f"router-{k}.json")),
                    stdout=subprocess.DEVNULL, stderr=log)
        for i in range(6):  # host i * 2 // 6: modules 0-2 on host 0, 3-5 on host 1
            logs.append(tmp_path / f"module-{i}.err")
            with logs[-1].open("w") as log:
                argv = swarm_cmd(
                    "module", "--id", str(i), "--connect", f"tls/127.0.0.1:{PORT + 1}",
                    "--credentials", str(keys / f"module-{i}.json"), "--name", name,
                    "--state", str(tmp_path / "states" / str(i)), "--timeout", "60")
                if i == 1:
                    argv = [sys.executable, str(HERE / "dishonest.py"), "--victim", "4",
                            "--how", "forge", *argv[argv.index("module") + 1:]]
                bed.start(bed.hosts[i * 2 // 6], argv, stdout=subprocess.DEVNULL, stderr=log)
        world = bed.start(bed.router, swarm_cmd(
            "world", *args, "--trace", "--quiet", "--listen", f"tls/0.0.0.0:{PORT}",
            "--credentials", str(keys / "world.json"), "--name", name, "--out",
            str(tmp_path / "swarm")), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
            text=True)
        out, err = world.communicate(timeout=120)
        said = "".join(f"{f.stem}: {f.read_text()}" for f in logs)
        assert world.returncode == 0, err + said
    assert "4 episodes" in out
    assert_same_run(tmp_path / "swarm", tmp_path / "sim", rounds=False)  # more around a liar
    s = summary(tmp_path / "swarm")
    assert s["forgeries"] and all(f["forger"] == 1 and f["origin"] == 4
                                  for f in s["forgeries"]), s["forgeries"]
    assert "module 1 sent a record of module 4 that module 4 did not sign" in err + said


# --- a router per host: swarm run --hosts K ------------------------------------------------


def rows(curve: Path) -> int:
    """Episodes in curve.csv so far."""
    return max(len(curve.read_text().splitlines()) - 1, 0) if curve.exists() else 0


def layout_of(out: Path, p: subprocess.Popen) -> dict:
    """The bed of swarm run --hosts into ``out``, once it has written it."""
    path = out / "hosts.json"
    wait_for(lambda: path.exists() or p.poll() is not None, 120, "hosts.json")
    assert path.exists(), f"swarm run exited with {p.poll()} before making its hosts"
    return json.loads(path.read_text())


def namespaces_left(layout: dict) -> list[str]:
    listed = ip("netns", "list", check=False).stdout
    return [ns for ns in (layout["router"], *layout["hosts"]) if ns in listed]


def titled(name: str) -> list[int]:
    """Pids of the processes of swarm ``name``: by their titles, or their arguments."""
    return [pid for pid in our_processes(name)] + [
        int(d.name) for d in Path("/proc").iterdir() if d.name.isdigit()
        and f"[{name}]".encode() in _cmdline(d)]


def _cmdline(d: Path) -> bytes:
    try:
        return (d / "cmdline").read_bytes()
    except OSError:
        return b""


BIG = ["--modules", "100", "--shape", "10x10", "--steps", "100", "--episodes", "3",
       "--condition", "agree-all", "--seed", "71"]


def test_a_hundred_modules_on_8_hosts_learn_as_the_engine_through_a_5_s_outage(tmp_path):
    """swarm run --hosts 8: a router per host with its modules as its clients, the routers
    joined to the world's; each module's rules at its host's router. Host 3's link goes
    down for 5 s in the second episode: the run is the engine's, nobody restarted, no
    episode replayed, no action missed (--deadline 30), and the namespaces are gone."""
    sim(tmp_path / "sim", BIG)
    out, name = tmp_path / "swarm", unique_name("h8")
    with Group() as g, (tmp_path / "err").open("w") as err:
        p = g.start(swarm_cmd("run", *BIG, "--hosts", "8", "--trace", "--quiet", "--out",
                              str(out), "--name", name, "--deadline", "30"),
                    stdout=subprocess.DEVNULL, stderr=err)
        layout = layout_of(out, p)
        curve = out / "curve.csv"
        wait_for(lambda: rows(curve) >= 1 or p.poll() is not None, 300, "an episode")
        ns, dev = layout["hosts"][3], layout["links"][3][1]
        ip("-n", ns, "link", "set", dev, "down")
        time.sleep(5.0)  # the outage
        during = rows(curve)
        ip("-n", ns, "link", "set", dev, "up")
        code = p.wait(timeout=300)
    said = (tmp_path / "err").read_text()
    assert code == 0, said
    assert 1 <= during < 3, during  # the link was down while the run went on
    assert_same_run(out, tmp_path / "sim")
    assert_same_traffic(out, tmp_path / "sim")  # first sends, as the engine predicts them
    s = summary(out)
    assert s["restarts"] == [] and s["replays"] == [] and s["missed_actions"] == 0, s
    assert s["bad_messages"]["total"] == 0
    assert layout["module_hosts"][37] == 37 * 8 // 100
    assert namespaces_left(layout) == [] and titled(name) == []


def test_a_module_of_host_3_cannot_speak_as_a_module_of_host_5(tmp_path):
    """16 modules on 8 hosts: modules 6 and 7 on host 3, 10 and 11 on host 5. On host 3,
    an impostor with module 6's credentials, through its host's router, and another
    with router 3's certificate, straight to the world's router, speak as module 10 on
    every key it speaks on, to modules 7 and 11. The observer (at the world's router)
    hears their controls (module 6's and 7's books, which each may send), and neither
    it nor a listener with module 7's credentials on host 3 (whom host 3's router alone
    would let it reach) hears one of their messages as module 10; the run is the
    engine's and its receivers count no bad message."""
    args = ["--modules", "16", "--shape", "4x4", "--steps", "10", "--episodes", "120",
            "--condition", "agree-all", "--seed", "72"]
    sim(tmp_path / "sim", args)
    out, name = tmp_path / "swarm", unique_name("h5")
    creds = out / "credentials"
    py = [sys.executable, str(HERE / "impostor.py")]
    with Group() as g, (tmp_path / "err").open("w") as err:
        p = g.start(swarm_cmd("run", *args, "--hosts", "8", "--trace", "--quiet", "--out",
                              str(out), "--name", name), stdout=subprocess.DEVNULL, stderr=err)
        layout = layout_of(out, p)
        wait_for((creds / "observer.json5").exists, 60, "the credentials")
        seen = g.start(["ip", "netns", "exec", layout["router"], *py, "watch", "--config",
                        str(creds / "observer.json5"), "--name", name, "world/act/10",
                        "world/done/10", "module/*/agree/10", "module/*/relay/10",
                        "watch/module/*"], stdout=subprocess.PIPE, text=True)
        near = g.start(["ip", "netns", "exec", layout["hosts"][3], *py, "watch", "--connect",
                        layout["modules_join"], "--credentials", str(creds / "module-7.json"),
                        "--name", name, "module/7/**"], stdout=subprocess.PIPE, text=True)
        for w in (seen, near):
            assert w.stdout.readline().strip() == "ready"
        host3 = ["ip", "netns", "exec", layout["hosts"][3], *py, "speak", "--name", name,
                 "--as", "10", "--to", "7", "--to", "11"]
        impostors = [
            g.start([*host3, "--own", "6", "--connect", layout["modules_join"],
                     "--credentials", str(creds / "module-6.json")], stdout=subprocess.PIPE,
                    text=True),
            g.start([*host3, "--own", "7", "--connect", layout["host_routers"][3],
                     "--credentials", str(creds / "router-3.json"), "--tls-only"],
                    stdout=subprocess.PIPE, text=True)]
        for imp in impostors:
            assert imp.stdout.readline().strip() == "sending"
        heard = []
        controls = {f"swarm/{name}/watch/module/6", f"swarm/{name}/watch/module/7"}
        while not controls <= {k for k, tag in heard if tag == "impostor-ok"}:
            heard.append(json.loads(seen.stdout.readline()))
        time.sleep(3.0)  # the impostors go on, as the run does
        assert p.poll() is None, "the run ended before the impostors had spoken"
        for imp in impostors:
            os.killpg(imp.pid, signal.SIGKILL)
        code = p.wait(timeout=240)
        for w in (seen, near):
            os.killpg(w.pid, signal.SIGKILL)
            heard += [json.loads(line) for line in w.stdout.read().splitlines()]
    assert code == 0, (tmp_path / "err").read_text()
    assert [k for k, tag in heard if tag == "impostor"] == []  # not one as module 10
    assert_same_run(out, tmp_path / "sim")
    s = summary(out)
    assert s["bad_messages"]["total"] == 0 and s["missed_actions"] == 0, s
    assert namespaces_left(layout) == []


def test_an_interrupted_or_failed_run_on_hosts_leaves_no_namespace_and_no_process(tmp_path):
    """Ctrl-C, and a world killed mid-run: each time the swarm stops, says so, and its
    namespaces go with it."""
    args = [*SMALL, "--episodes", "100000", "--quiet", "--hosts", "2"]
    for how in ("interrupt", "world killed"):
        out, name = tmp_path / how.replace(" ", "-"), unique_name("hx")
        with Group() as g:
            p = g.start(swarm_cmd("run", *args, "--out", str(out), "--name", name),
                        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
            layout = layout_of(out, p)
            wait_for(lambda: rows(out / "curve.csv") >= 1, 120, "an episode")
            if how == "interrupt":
                p.send_signal(signal.SIGINT)
            else:
                world, = [pid for pid in titled(name)
                          if b"swarm world" in _cmdline(Path(f"/proc/{pid}"))]
                os.kill(world, signal.SIGKILL)
            _, err = p.communicate(timeout=60)
        assert p.returncode == (130 if how == "interrupt" else 1), err
        assert ("interrupted" if how == "interrupt" else "was killed by SIGKILL") in err
        assert namespaces_left(layout) == [] and titled(name) == [], how
