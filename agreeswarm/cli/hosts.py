"""``swarm run --hosts K``: the whole swarm on a network bed of K hosts on this machine
(``netbed.py``, root only), laid out as a swarm of many machines is: the world's router
in the router host's namespace, and in each host's namespace a router of its own
(``swarm router``) with that host's modules as its clients (module i on host
``i * K // N``), joined to the world's router over the host's link.

- The routers' links are mutual TLS (``tls/``; ``quic/`` with ``--transport quic``)
  with certificates swarm run makes for the run: the world's router knows each host's
  router by its certificate and lets its link carry only what that host's modules may
  say and hear; each host's router knows the world's by its certificate. The modules
  prove who they are to their host's router with a user and password, and it lets
  each speak only as itself (``security.make_hosts``, ``hosts_access_lists``).
- Every process is in swarm run's process group, as without hosts: one zygote forks
  every module, each into its host's namespace.
- ``<out>/hosts.json`` holds the bed's layout (namespaces, links, addresses, the host
  of each module, the endpoints), to run a process in a host, or to cut its link.
- The namespaces go when swarm run ends, however it ends (but by SIGKILL: then
  ``ip netns del`` each of them).
"""
from __future__ import annotations

import json
import os
import shutil
import sys
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

from ..bus import security
from ..bus.transport import endpoint_for, host_port
from ..exits import UsageError
from ..swarm.netbed import NetBed

PREFIX = "sw"  # the bed's names: sw<tag>r, sw<tag>h<k>


def check_machine() -> None:
    """Refuse --hosts, in one line, on a machine where it cannot make its namespaces."""
    if os.geteuid() != 0:
        raise UsageError("--hosts makes network namespaces: run it as root")
    if shutil.which("ip") is None:
        raise UsageError("--hosts needs the `ip` command (iproute2) to make network namespaces")


def check(args, s, n: int) -> None:
    """Refuse --hosts, in one line, where it cannot run (``n`` modules): before anything
    is written."""
    check_machine()
    if s.hosts > n:
        raise UsageError(f"--hosts {s.hosts}: more hosts than the run's {n} modules")
    web = getattr(args, "web", None) is not None
    for flag, on in (("--watch", args.watch), ("--web", web)):
        if on:
            raise UsageError(f"{flag} cannot reach the world's router in its namespace; "
                             f"swarm run --hosts prints how to watch from there")
    if s.mode == "peer":
        raise UsageError("--hosts: the modules join their host's router as its clients: "
                         "--mode peer cannot be used")


@contextmanager
def bed(k: int) -> Iterator[NetBed]:
    with NetBed(k, PREFIX) as b:
        yield b


def plan(args, s, cfg, out: Path, b: NetBed) -> dict:
    """What swarm run starts on bed ``b``, and where: the fields of ``launcher.Plan``."""
    n, k = cfg.modules, b.k
    port = host_port(s.listen)[1]
    tls = "tcp" if args.open else "tls"
    world = f"{tls}/0.0.0.0:{port}"
    up = [f"{tls}/{b.router_ip(h)}:{port}" for h in range(k)]
    local = f"tcp/127.0.0.1:{port}"  # in each host's namespace: its router
    creds = out / "credentials"
    if not args.open:
        security.make_hosts(creds, s.name, n, k, ["127.0.0.1", "localhost",
                                                  *(b.router_ip(h) for h in range(k))],
                            endpoint_for(f"tls/127.0.0.1:{port}", s.transport), passwords=True)
    s.mode = "client"
    host = [security.host_of(i, n, k) for i in range(n)]
    routers = {}
    for h in range(k):
        argv = [sys.executable, "-m", "agreeswarm.cli.router", "--id", str(h), "--listen", local,
                "--connect", up[h], "--name", s.name, "--transport", s.transport,
                "--log-level", args.log_level, "--parent", str(os.getpid())]
        argv += ["--zenoh-config", args.zenoh_config] if args.zenoh_config else []
        argv += ["--modules", str(host.count(h))] if args.open else \
            ["--credentials", str(creds / f"{security.role_of_router(h)}.json")]
        routers[f"router {h}"] = (argv, b.hosts[h])
    modules = {f"module {i}": [
        "--id", str(i), "--connect", local, "--mode", "client",
        "--state", str(out / "modules" / str(i)),
        *([] if args.open else ["--credentials", str(creds / f"module-{i}.json")])]
        for i in range(n)}
    layout = {**b.layout(), "module_hosts": host,
              "world": endpoint_for(world, s.transport),
              "host_routers": [endpoint_for(e, s.transport) for e in up],
              "modules_join": endpoint_for(local, s.transport)}
    (out / "hosts.json").write_text(json.dumps(layout, indent=2) + "\n")
    return dict(listen=world, modules=modules, hint=_hint(args, s, b, out, creds),
                world_ns=b.router, credentials=None if args.open else creds / "world.json",
                routers=routers, netns={f"module {i}": b.hosts[host[i]] for i in range(n)})


def _hint(args, s, b: NetBed, out: Path, creds: Path) -> str:
    where = (f"swarm run: {b.k} hosts on this machine: the world's router in network "
             f"namespace {b.router}, a router with its modules in each of {b.hosts[0]} .. "
             f"{b.hosts[-1]} (the layout: {out / 'hosts.json'})")
    if args.open:
        return where + "; the bus is open"
    return (f"{where}; a closed swarm; credentials in {creds}; to watch it:\n  ip netns exec "
            f"{b.router} {security.observer_command(creds / 'observer.json5', s.name)}")
