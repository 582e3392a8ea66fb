"""A network bed for the swarm's tests: hosts in network namespaces of the test's own,
joined by veth pairs, with the loss, delay and outages of real links.

- The router host (the world, which is the router) and K module hosts. Module host k
  is 10.80.k.2; it reaches the router host at 10.80.k.1.
- Loss: nftables drops ``numgen random mod 100 < N`` of the packets leaving each end
  of every link.
- Delay and jitter: ``netproxy.py``, in the router host, in front of the router for
  each module host (this kernel has no netem).
- An outage: a link set down, then up.

Every namespace has a unique name and is removed in every outcome; every process the
bed starts is in a session of its own and is killed by its id.
"""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import uuid
from pathlib import Path

HERE = Path(__file__).parent


def ip(*args, check=True):
    r = subprocess.run(["ip", *args], capture_output=True, text=True, timeout=30)
    if check and r.returncode != 0:
        raise RuntimeError(f"ip {' '.join(args)}: {r.stderr.strip()}")
    return r


def nft(ns: str, *rules: str) -> None:
    for rule in rules:
        r = subprocess.run(["ip", "netns", "exec", ns, "nft", rule], capture_output=True,
                           text=True, timeout=30)
        if r.returncode != 0:
            raise RuntimeError(f"nft {rule}: {r.stderr.strip()}")


def tools_missing() -> str | None:
    for tool in ("ip", "nft"):
        if shutil.which(tool) is None:
            return f"no `{tool}` command (.ci/run installs iproute2 and nftables)"
    return None


class NetBed:
    def __init__(self, hosts: int):
        tag = uuid.uuid4().hex[:6]
        self.tag, self.k = tag, hosts
        self.router = f"nb{tag}r"
        self.hosts = [f"nb{tag}h{k}" for k in range(hosts)]
        self.links = [(f"nr{tag}{k}", f"nh{tag}{k}") for k in range(hosts)]  # (router, host)
        self.procs: list[subprocess.Popen] = []
        self.made: list[str] = []

    def __enter__(self) -> "NetBed":
        try:
            for ns in (self.router, *self.hosts):
                ip("netns", "add", ns)
                self.made.append(ns)
                ip("-n", ns, "link", "set", "lo", "up")
            for k, (a, b) in enumerate(self.links):
                ip("link", "add", a, "type", "veth", "peer", "name", b)
                ip("link", "set", a, "netns", self.router)
                ip("link", "set", b, "netns", self.hosts[k])
                ip("-n", self.router, "addr", "add", f"10.80.{k}.1/24", "dev", a)
                ip("-n", self.hosts[k], "addr", "add", f"10.80.{k}.2/24", "dev", b)
                ip("-n", self.router, "link", "set", a, "up")
                ip("-n", self.hosts[k], "link", "set", b, "up")
        except BaseException:
            self.__exit__()
            raise
        return self

    def __exit__(self, *exc) -> None:
        for p in self.procs:
            try:
                os.killpg(p.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
            p.wait()
        for ns in self.made:  # a namespace takes its end of every veth with it
            ip("netns", "del", ns, check=False)
        for a, _ in self.links:
            ip("link", "del", a, check=False)

    def router_ip(self, k: int) -> str:
        return f"10.80.{k}.1"

    def on(self, ns: str, argv: list[str]) -> list[str]:
        """``argv`` run in namespace ``ns``."""
        return ["ip", "netns", "exec", ns, *argv]

    def loss(self, percent: int) -> None:
        """Drop ``percent`` of the packets leaving either end of every link."""
        for k, (a, b) in enumerate(self.links):
            for ns, dev in ((self.router, a), (self.hosts[k], b)):
                nft(ns, "add table inet netbed",
                    "add chain inet netbed out { type filter hook output priority 0; }",
                    f'add rule inet netbed out oifname "{dev}" numgen random mod 100 < '
                    f'{percent} drop')

    def link(self, k: int, up: bool) -> None:
        """Cut module host k's link, or bring it back."""
        ip("-n", self.hosts[k], "link", "set", self.links[k][1], "up" if up else "down")

    def proxy(self, k: int, proto: str, port: int, to: str, delay: float, jitter: float):
        """A delaying proxy in the router host, on module host k's side, to ``to``."""
        p = subprocess.Popen(self.on(self.router, [
            sys.executable, str(HERE / "netproxy.py"), "--proto", proto, "--listen",
            f"{self.router_ip(k)}:{port}", "--to", to, "--delay", str(delay),
            "--jitter", str(jitter)]), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
            text=True, start_new_session=True)
        self.procs.append(p)
        if p.stdout.readline().strip() != "ready":
            raise RuntimeError(f"the proxy did not start: {p.stderr.read()}")
        return p

    def start(self, ns: str, argv: list[str], **kw) -> subprocess.Popen:
        """A process in namespace ``ns``, in a session of its own, ended with the bed."""
        kw.setdefault("stdin", subprocess.DEVNULL)
        p = subprocess.Popen(self.on(ns, argv), start_new_session=True, **kw)
        self.procs.append(p)
        return p
