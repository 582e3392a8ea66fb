"""The tests' network bed: agreeswarm/swarm/netbed.py (namespaces, veth pairs, loss, outages),
with the delay and jitter of real links: ``netproxy.py``, in the router host, in front
of the router for each module host (this kernel has no netem)."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from agreeswarm.swarm import netbed
from agreeswarm.swarm.netbed import ip, nft, tools_missing

HERE = Path(__file__).parent
__all__ = ["NetBed", "ip", "nft", "tools_missing"]


class NetBed(netbed.NetBed):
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
