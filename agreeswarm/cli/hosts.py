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
import sys
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

from ..bus import security
from ..bus.transport import endpoint_for, host_port
from ..exits import UsageError
from ..swarm.launch_record import Launch, Process, module_launch, to_argv
from ..swarm.netbed import NetBed, check_machine
from ..swarm.swarm_settings import only

PREFIX = "sw"  # the bed's names: sw<tag>r, sw<tag>h<k>


def check(launch) -> None:
    """Refuse --hosts, in one line, where it cannot run: before anything is written."""
    check_machine()
    s, v = launch.swarm, launch.view
    if s.hosts > launch.run.modules:
        raise UsageError(f"--hosts {s.hosts}: more hosts than the run's {launch.run.modules} "
                         f"modules")
    for flag, on in (("--watch", v.watch), ("--web", v.web is not None)):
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


def plan(launch, b: NetBed) -> dict:
    """What swarm run starts on bed ``b``, and where: the fields of ``launcher.Plan``."""
    s, n, k, out, open_ = launch.swarm, launch.run.modules, b.k, launch.files.out, \
        launch.view.open
    port = host_port(s.listen)[1]
    tls = "tcp" if open_ else "tls"
    world = f"{tls}/0.0.0.0:{port}"
    up = [f"{tls}/{b.router_ip(h)}:{port}" for h in range(k)]
    local = f"tcp/127.0.0.1:{port}"  # in each host's namespace: its router
    creds = out / "credentials"
    if not open_:
        security.make_hosts(creds, s.name, n, k, ["127.0.0.1", "localhost",
                                                  *(b.router_ip(h) for h in range(k))],
                            endpoint_for(f"tls/127.0.0.1:{port}", s.transport), passwords=True)
    host = [security.host_of(i, n, k) for i in range(n)]
    routers = {f"router {h}": ([sys.executable, "-m", "agreeswarm.cli.router", *to_argv(
        _router(launch, h, local, up[h], host.count(h), creds))], b.hosts[h]) for h in range(k)}
    modules = {f"module {i}": module_launch(
        launch, i, local, "client", None if open_ else creds / f"module-{i}.json")
        for i in range(n)}
    layout = {**b.layout(), "module_hosts": host,
              "world": endpoint_for(world, s.transport),
              "host_routers": [endpoint_for(e, s.transport) for e in up],
              "modules_join": endpoint_for(local, s.transport)}
    (out / "hosts.json").write_text(json.dumps(layout, indent=2) + "\n")
    return dict(listen=world, modules=modules, hint=_hint(launch, b, creds),
                world_ns=b.router, credentials=None if open_ else creds / "world.json",
                routers=routers, netns={f"module {i}": b.hosts[host[i]] for i in range(n)})


def _router(launch, h: int, listen: str, up: str, modules: int, creds: Path) -> Launch:
    """Host h's router: its modules join it at ``listen``, it joins the world's at
    ``up``; on an open bus it is told how many modules join it, else its credentials."""
    s, p, open_ = launch.swarm, launch.process, launch.view.open
    return Launch("router", only(s, "router", listen=listen, connect=up),
                  Process(p.log_level, p.zenoh_config, parent=os.getpid(), id=h,
                          credentials=None if open_ else
                          creds / f"{security.role_of_router(h)}.json",
                          modules=modules if open_ else None))


def _hint(launch, b: NetBed, creds: Path) -> str:
    out, name = launch.files.out, launch.swarm.name
    where = (f"swarm run: {b.k} hosts on this machine: the world's router in network "
             f"namespace {b.router}, a router with its modules in each of {b.hosts[0]} .. "
             f"{b.hosts[-1]} (the layout: {out / 'hosts.json'})")
    if launch.view.open:
        return where + "; the bus is open"
    return (f"{where}; a closed swarm; credentials in {creds}; to watch it:\n  ip netns exec "
            f"{b.router} {security.observer_command(creds / 'observer.json5', name)}")
