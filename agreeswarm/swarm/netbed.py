"""A network bed: hosts in network namespaces of their own, joined by veth pairs, on one
machine (root only). ``swarm run --hosts K`` runs a swarm on one; the tests add loss,
delay and outages to its links (tests/netbed.py).

- The router host (where the world's router is) and K hosts. Host k is 10.80.k.2 on
  its link, and reaches the router host at 10.80.k.1 (``router_ip``). Each namespace
  has its own loopback and ports.
- Loss: nftables drops ``numgen random mod 100 < N`` of the packets leaving each end
  of every link (``loss``).
- An outage: a link set down, then up (``link``).

Every namespace has a unique name and is removed on leaving the ``with`` block, in
every outcome; every process the bed starts (``start``) is in a session of its own and
is killed by its id. A namespace left by a process that was killed with SIGKILL is
removed with ``ip netns del NAME`` (``ip netns list`` shows them).
"""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import uuid

from ..exits import UsageError, signals_held

CLONE_NEWNET = 0x40000000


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


def tools_missing(tools=("ip", "nft")) -> str | None:
    for tool in tools:
        if shutil.which(tool) is None:
            return f"no `{tool}` command (.ci/run installs iproute2 and nftables)"
    return None


def check_machine() -> None:
    """Refuse ``swarm run --hosts``, in one line, on a machine where a bed cannot make
    its namespaces (before the run's settings are read, or anything written)."""
    if os.geteuid() != 0:
        raise UsageError("--hosts makes network namespaces: run it as root")
    if shutil.which("ip") is None:
        raise UsageError("--hosts needs the `ip` command (iproute2) to make network namespaces")


def netns_path(ns: str) -> str:
    """The file of namespace ``ns`` (``ip netns add`` makes it), for ``enter``."""
    return f"/run/netns/{ns}"


def enter(path: str) -> None:
    """Move this thread, and the threads it starts after, into the network namespace at
    ``path`` (a forked child before it opens any socket). OSError if it cannot."""
    import ctypes
    libc = ctypes.CDLL(None, use_errno=True)
    fd = os.open(path, os.O_RDONLY)
    try:
        if libc.setns(fd, CLONE_NEWNET) != 0:
            e = ctypes.get_errno()
            raise OSError(e, os.strerror(e), path)
    finally:
        os.close(fd)


class NetBed:
    """The router host and ``hosts`` hosts; ``prefix`` starts every name (namespaces
    ``<prefix><tag>r`` and ``<prefix><tag>h<k>``, links ``<p>r<tag><k>`` in the router
    host and ``<p>h<tag><k>`` in host k, p the prefix's first letter)."""

    def __init__(self, hosts: int, prefix: str = "nb"):
        tag = uuid.uuid4().hex[:6]
        self.tag, self.k = tag, hosts
        self.router = f"{prefix}{tag}r"
        self.hosts = [f"{prefix}{tag}h{k}" for k in range(hosts)]
        p = prefix[0]
        self.links = [(f"{p}r{tag}{k}", f"{p}h{tag}{k}") for k in range(hosts)]  # (router, host)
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
                ip("-n", self.router, "addr", "add", f"{self.router_ip(k)}/24", "dev", a)
                ip("-n", self.hosts[k], "addr", "add", f"{self.host_ip(k)}/24", "dev", b)
                ip("-n", self.router, "link", "set", a, "up")
                ip("-n", self.hosts[k], "link", "set", b, "up")
        except BaseException:
            self.__exit__()
            raise
        return self

    def __exit__(self, *exc) -> None:
        with signals_held():  # a Ctrl-C now comes once the bed is gone, not half of it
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
        """The router host's address on host k's link."""
        return f"10.80.{k}.1"

    def host_ip(self, k: int) -> str:
        return f"10.80.{k}.2"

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
        """Cut host k's link, or bring it back."""
        ip("-n", self.hosts[k], "link", "set", self.links[k][1], "up" if up else "down")

    def start(self, ns: str, argv: list[str], **kw) -> subprocess.Popen:
        """A process in namespace ``ns``, in a session of its own, ended with the bed."""
        kw.setdefault("stdin", subprocess.DEVNULL)
        p = subprocess.Popen(self.on(ns, argv), start_new_session=True, **kw)
        self.procs.append(p)
        return p

    def layout(self) -> dict:
        """The bed as JSON: its namespaces, links and addresses (swarm run writes it)."""
        return {"router": self.router, "hosts": self.hosts,
                "links": [list(pair) for pair in self.links],
                "router_ips": [self.router_ip(k) for k in range(self.k)],
                "host_ips": [self.host_ip(k) for k in range(self.k)]}
