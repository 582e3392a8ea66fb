"""A swarm across hosts: the modules live in network namespaces of their own, joined
to the world server's namespace by veth pairs, and learn exactly as `swarm sim` does.

The namespaces get unique names and are removed in every outcome. The test is
skipped, with the reason, only where network namespaces cannot be made.
"""
import shutil
import subprocess
import uuid

import pytest

from swarmutil import SMALL, Group, assert_same_run, run, sim, swarm_cmd, summary, unique_name

pytestmark = pytest.mark.swarm  # every test here starts a swarm

PORT = 7447  # each namespace has its own ports


def ip(*args, check=True):
    r = subprocess.run(["ip", *args], capture_output=True, text=True, timeout=30)
    if check and r.returncode != 0:
        raise RuntimeError(f"ip {' '.join(args)}: {r.stderr.strip()}")
    return r


@pytest.fixture
def hosts():
    """A 'world' namespace and two 'module' namespaces, each linked to the world's by a
    veth pair: module host k is 10.77.k.2, and reaches the world at 10.77.k.1."""
    if shutil.which("ip") is None:
        pytest.skip("no `ip` command (iproute2) to make network namespaces")
    tag = uuid.uuid4().hex[:6]
    world, mods = f"asw{tag}w", [f"asw{tag}m{k}" for k in range(2)]
    made, veths = [], []
    try:
        try:
            ip("netns", "add", world)
        except RuntimeError as e:
            pytest.skip(f"cannot make network namespaces here: {e}")
        made.append(world)
        ip("-n", world, "link", "set", "lo", "up")
        for k, ns in enumerate(mods):
            ip("netns", "add", ns)
            made.append(ns)
            ip("-n", ns, "link", "set", "lo", "up")
            a, b = f"aw{tag}{k}", f"am{tag}{k}"
            ip("link", "add", a, "type", "veth", "peer", "name", b)
            veths.append(a)
            ip("link", "set", a, "netns", world)
            ip("link", "set", b, "netns", ns)
            ip("-n", world, "addr", "add", f"10.77.{k}.1/24", "dev", a)
            ip("-n", ns, "addr", "add", f"10.77.{k}.2/24", "dev", b)
            ip("-n", world, "link", "set", a, "up")
            ip("-n", ns, "link", "set", b, "up")
        yield world, mods
    finally:
        for ns in made:  # a namespace takes its end of every veth with it
            ip("netns", "del", ns, check=False)
        for a in veths:  # in case one was never moved out of this namespace
            ip("link", "del", a, check=False)
        left = ip("netns", "list", check=False).stdout
        assert tag not in left, f"namespaces left behind: {left}"


def test_modules_in_other_namespaces_learn_as_the_engine(tmp_path, hosts):
    """A closed swarm across hosts: mutual TLS with certificates from swarm keys, each
    module proving its id; the world, the router, enforces the access list."""
    world_ns, mods = hosts
    args = [*SMALL, "--episodes", "4", "--condition", "agree-all", "--seed", "21"]
    sim(tmp_path / "sim", args)
    name = unique_name("hosts")
    keys = tmp_path / "keys"
    r = subprocess.run(swarm_cmd("keys", str(keys), "--modules", "6", "--name", name,
                                 "--host", "10.77.0.1", "--host", "10.77.1.1"),
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    logs = [tmp_path / f"module-{i}.err" for i in range(6)]
    with Group() as g:
        for i in range(6):  # modules 0-2 on one host, 3-5 on the other
            k = i // 3
            with logs[i].open("w") as log:  # the module writes to its own copy
                g.start(["ip", "netns", "exec", mods[k], *swarm_cmd(
                    "module", "--id", str(i), "--connect", f"tls/10.77.{k}.1:{PORT}",
                    "--credentials", str(keys / f"module-{i}.json"),
                    "--state", str(tmp_path / f"host{k}" / str(i)),
                    "--name", name, "--timeout", "60")],
                    stdout=subprocess.DEVNULL, stderr=log)
        code, out, err = run(g, ["ip", "netns", "exec", world_ns, *swarm_cmd(
            "world", *args, "--trace", "--quiet", "--listen", f"tls/0.0.0.0:{PORT}",
            "--credentials", str(keys / "world.json"), "--name", name,
            "--out", str(tmp_path / "swarm"))], timeout=120)
        said = "".join(f"module {i}: {f.read_text()}" for i, f in enumerate(logs))
        assert code == 0, err + said
        for p in g.procs[:-1]:
            assert p.wait(timeout=30) == 0, said
    assert "4 episodes" in out
    assert_same_run(tmp_path / "swarm", tmp_path / "sim")
    assert summary(tmp_path / "swarm")["bad_messages"]["total"] == 0
