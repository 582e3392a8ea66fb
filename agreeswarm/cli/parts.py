"""The swarm's parts, started one at a time (``swarm run``, in run.py, starts them all):
for swarms that span machines, ``swarm world``, ``swarm module``, ``swarm router`` (a
host's router, for a swarm with a router per host) and ``swarm keys``.

``python -m agreeswarm.cli.world``, ``agreeswarm.cli.module`` and ``agreeswarm.cli.router``
are the same commands as ``swarm world``, ``swarm module`` and ``swarm router``.
"""
from __future__ import annotations

import argparse
import importlib
import logging
import os
import signal
import sys
import time
from pathlib import Path
from typing import Callable

from .. import exits
from ..bus import DEFAULT_NAME, ConnectError, Join, connect, credentials, security
from ..exits import StartError, UsageError, signals_held
from ..files.outputs import result_line
from ..swarm.launch_record import Launch, Process
from ..swarm.swarm_settings import add_options
from ..swarm.zygote import die_with_parent, set_title
from .options import add_run_options, from_args


def _interrupted(signum, frame):
    """Stop as Ctrl-C does, once: a second signal while the process stops (swarm run's
    SIGTERM to its group, then the one a child gets as its parent goes) would be raised
    in the middle of handling the first, as a traceback."""
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    raise KeyboardInterrupt


def interrupted() -> bool:
    """Has a signal stopped this process since ``sigterm_is_interrupt``? (``_interrupted``
    leaves both ignored.)"""
    return signal.getsignal(signal.SIGTERM) is signal.SIG_IGN


def sigterm_is_interrupt() -> dict:
    """SIGTERM and SIGINT stop the process as Ctrl-C does, even where SIGINT came in
    ignored (a job started in the background by a script inherits that). Returns the
    handlers before, for ``exits.restore_signals``."""
    return {s: signal.signal(s, _interrupted) for s in (signal.SIGTERM, signal.SIGINT)}


def _started(args, command: str, warm_up: str | None) -> Launch:
    """What every process of a swarm does first: its launch, read; it ends with its parent
    (--parent), takes SIGTERM as Ctrl-C, logs at --log-level, says who it is in ps, and
    loads its compiled rules (the ``warm_up`` of module ``warm_up``) before its session
    opens, not while it is asked. Its arguments are checked first: a bad one is told
    without loading Numba and the process's code."""
    launch = from_args(args, command)
    from ..bus.endpoint import setup_logging
    p = launch.process
    die_with_parent(p.parent)
    sigterm_is_interrupt()
    setup_logging(p.log_level)
    set_title(f"swarm {command}{'' if p.id is None else f' {p.id}'} [{launch.swarm.name}]")
    with signals_held():  # then stop as Ctrl-C does (sigterm_is_interrupt)
        if warm_up:
            importlib.import_module(warm_up).warm_up()
    return launch


def _join(launch: Launch, keys: dict, **more) -> Join:
    """How this process joins the swarm: its settings and ``keys``."""
    s, p = launch.swarm, launch.process
    return Join(s.name, listen=s.listen, connect=s.connect, mode=s.mode, keys=keys or None,
                user_config=None if p.zenoh_config is None else str(p.zenoh_config),
                copies=s.copies or 1, **more)


def _warn(who: str):
    log = logging.getLogger("agreeswarm")
    return lambda m: log.warning(f"{who}: {m}")


def cmd_world(args) -> int:
    """``swarm world``: the world's session (a router with --listen, else a client or peer
    of --connect), and the world server in it."""
    launch = _started(args, "world", "agreeswarm.world_server.episode")
    from ..files.resume import ready
    from ..world_server.server import WorldError, WorldServer
    cfg, files, out = launch.run, launch.files, launch.files.out
    saved = ready(cfg, files)
    try:
        creds = credentials(launch.process.credentials, "world")
        with connect("world", _join(launch, creds.zenoh, modules=cfg.modules),
                     _warn("swarm world")) as bus:
            summary = WorldServer(bus, cfg, files, launch.swarm, resume=saved,
                                  verify_keys=creds.verify_keys).run()
    except (ConnectError, WorldError) as e:
        print(f"swarm world: {e}; outputs so far in {out}; go on with --resume {out}",
              file=sys.stderr)
        return _exit(launch, exits.FAILED)
    return _exit(launch, exits.OK, result_line(cfg.condition, summary, out))


def _exit(launch: Launch, code: int, line: str | None = None) -> int:
    """The world's exit code, and its result ``line`` but under swarm run (--parent),
    which says its own; under swarm run at once, its outputs written and its session
    closed: the interpreter's teardown took seconds of the run's stop."""
    if not launch.process.parent:
        if line:
            print(line)
        return code
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


def cmd_module(args) -> int:
    """``swarm module``: module --id's session, and the module node in it."""
    launch = _started(args, "module", "agreeswarm.module_node.learner")
    from ..module_node.node import ModuleNode, NodeError, Stopped, Unusable
    p, i, timeout = launch.process, launch.process.id, launch.swarm.timeout
    states, log = _own_state(p), logging.getLogger("agreeswarm")
    try:  # the router or world may come up after the module: it tries for --timeout
        creds = credentials(p.credentials, f"module-{i}")
        with connect(f"module-{i}", _join(launch, creds.zenoh, retry_for=timeout),
                     _warn(f"swarm module: module {i}")) as bus:
            ModuleNode(bus, i, timeout, states, p.cause or "", creds.signing_key).run()
        return exits.OK
    except ConnectError as e:
        who = "" if str(e).startswith(f"module {i}:") else f"module {i}: "
        log.error(f"swarm module: {who}{e}")
        return exits.FAILED
    except NodeError as e:
        log.error(f"swarm module: {e}")
        return {Stopped: exits.STOPPED, Unusable: exits.UNUSABLE}.get(type(e), exits.FAILED)


def _own_state(p: Process):
    """Module p.id's state folder, which says who I am now (my pid), for whoever looks
    after this module."""
    from ..module_node.state import ModuleStates
    try:
        p.state.mkdir(parents=True, exist_ok=True)
        (p.state / "pid").write_text(f"{os.getpid()}\n")
    except OSError as e:
        raise StartError(f"swarm module: module {p.id}: cannot use its state folder "
                         f"{p.state}: {e.strerror}") from None
    return ModuleStates(p.state, p.id)


def cmd_router(args) -> int:
    """``swarm router``: a host's Zenoh router. Its modules join it as clients (--listen)
    and it joins the world's router (--connect); its credentials hold the access list of
    its modules and of its link to the world's router (security.hosts_access_lists)."""
    launch = _started(args, "router", None)
    p, k = launch.process, launch.process.id
    role = security.role_of_router(k)
    creds = security.read(p.credentials, role) if p.credentials else \
        security.Credentials({}, role)
    modules = len(creds.modules) if p.modules is None else p.modules
    try:
        with connect(role, _join(launch, creds.zenoh, modules=modules),
                     _warn(f"swarm router: router {k}")) as bus:
            _route(bus, f"swarm router: router {k}", launch.swarm.connect,
                   logging.getLogger("agreeswarm"))
    except ConnectError as e:
        logging.getLogger("agreeswarm").error(f"swarm router: {e}")
        return exits.FAILED
    return exits.OK


def _route(bus, who: str, upstream: str, log) -> None:
    """Route until stopped, saying when the link to the world's router goes and comes
    back (Zenoh closes it when its lease of 10 s runs out, and connects it again). A
    link is lost when it is missing at two looks in a row, a second apart: the world
    that ends a run closes it a moment before swarm run stops the routers."""
    linked, missing, was = False, 0, False
    while True:
        now = bool(list(bus.session.info.routers_zid()))
        missing = 0 if now else missing + 1
        if now and not linked and was:
            log.warning(f"{who}: linked again to the world's router at {upstream}")
        if missing == 2 and was:
            log.warning(f"{who}: lost its link to the world's router at {upstream}; its "
                        f"modules wait for it")
        linked = now or (linked and missing < 2)
        was = was or now
        time.sleep(1.0)


def cmd_keys(args) -> int:
    d = Path(args.dir)
    if d.exists() and any(d.iterdir()) and not args.force:
        raise UsageError(f"{d} exists and is not empty; give --force to write new keys there")
    if not 0 <= args.routers <= args.modules:
        raise UsageError(f"--routers must be a whole number from 0 to --modules, got "
                         f"{args.routers}")
    hosts = [h.strip() for h in (args.host or []) if h.strip()] or ["127.0.0.1", "localhost"]
    args.connect = args.connect or f"tls/{hosts[0]}:7447"
    if args.routers:
        security.make_hosts(d, args.name, args.modules, args.routers, hosts, args.connect,
                            passwords=False)
    else:
        security.make_keys(d, args.name, args.modules, hosts, args.connect)
    routers = f"{args.routers} host routers, " if args.routers else ""
    print(f"wrote a certificate authority and the credentials of the world, {routers}"
          f"{args.modules} modules and the observer in {d} (valid for the world at "
          f"{', '.join(hosts)})")
    print(f"  swarm world --listen tls/0.0.0.0:7447 --credentials {d / 'world.json'} ...")
    if args.routers:
        print(f"  swarm router --id K --listen tls/127.0.0.1:7448 --connect {args.connect} "
              f"--credentials {d}/router-K.json      # on each host K")
        print(f"  swarm module --id I --connect tls/127.0.0.1:7448 --credentials "
              f"{d}/module-I.json   # on host I*{args.routers}//{args.modules}")
    else:
        print(f"  swarm module --id I --connect {args.connect} --credentials {d}/module-I.json")
    print(f"  {security.observer_command(d / 'observer.json5', args.name)}")
    return exits.OK


def register(sub) -> None:
    for add in (_world_parser, _keys_parser, _module_parser, _router_parser):
        add(sub)


def _world_parser(sub) -> None:
    w = sub.add_parser(
        "world", help="run the world server alone (modules join with `swarm module`)",
        description="Run the world server: it owns the lattice, runs the episodes and writes "
                    "the outputs and its checkpoints. It is the router (--listen, the default) "
                    "or joins one (--connect). Start `swarm module --id I` for every id. "
                    "--resume DIR goes on from the run's checkpoint.")
    add_run_options(w)
    add_options(w, "world")
    w.add_argument("--prepared", action="store_true", help=argparse.SUPPRESS)  # by swarm run
    w.add_argument("--credentials", metavar="FILE",
                   help="the world's credentials: world.json from swarm keys makes it the "
                        "router (--listen) that checks everyone's certificate and enforces the "
                        "access list; swarm run's world.json (a user and password) proves who "
                        "it is to swarm run's router (--connect)")
    w.set_defaults(func=cmd_world)


def _keys_parser(sub) -> None:
    k = sub.add_parser(
        "keys", help="make the certificates and credentials of a closed swarm across machines",
        description="Write a certificate authority and, for the world, each module and the "
                    "observer, a certificate (its common name is the process's role) and its "
                    "credentials file, for mutual TLS: each process proves who it is, and the "
                    "world, the router, lets each speak only as itself. Files are readable by "
                    "their owner only; copy each process's to its machine.")
    k.add_argument("dir", metavar="DIR", help="where to write them")
    k.add_argument("--modules", type=int, required=True, help="N, the number of modules")
    k.add_argument("--name", default=DEFAULT_NAME, help=f"the swarm's name (default "
                                                        f"{DEFAULT_NAME})")
    k.add_argument("--host", action="append", metavar="HOST",
                   help="a name or address the world is reached at (repeat; default 127.0.0.1 "
                        "and localhost)")
    k.add_argument("--connect", metavar="ENDPOINT",
                   help="the world's endpoint, for the observer's zenoh-cli config and the "
                        "commands printed (default tls/<first --host>:7447)")
    k.add_argument("--routers", type=int, default=0, metavar="K",
                   help="a router per host, on K hosts (module I on host I*K//N): the "
                        "credentials of K host routers too, each module's for its host's "
                        "router (docs/swarm.md, \"Many hosts\"; default 0: the world is "
                        "every module's router)")
    k.add_argument("--force", action="store_true", help="write into a non-empty DIR")
    k.set_defaults(func=cmd_keys)


def _module_parser(sub) -> None:
    m = sub.add_parser(
        "module", help="run one module of a swarm",
        description="Run module --id I: it learns the run's settings from the world server "
                    "and takes part in every episode until the run ends. It keeps its own "
                    "state in --state DIR, and comes back from it after a crash.")
    m.add_argument("--id", type=int, required=True, help="the module's id, 0 .. N-1")
    m.add_argument("--state", metavar="DIR",
                   help="the module's own state folder (default swarm-state/<name>/module-<id>)")
    m.add_argument("--config", metavar="FILE.toml",
                   help="a launch file: its connect/name/timeout/mode keys are used")
    m.add_argument("--credentials", metavar="FILE",
                   help="this module's credentials (from swarm run, or swarm keys): it joins "
                        "as a client of the router and proves its id")
    m.add_argument("--cause", help=argparse.SUPPRESS)  # how the process before died
    add_options(m, "module")
    m.set_defaults(func=cmd_module)


def _router_parser(sub) -> None:
    r = sub.add_parser(
        "router", help="run a host's router, for a swarm with a router per host",
        description="Run host router --id K: a Zenoh router that this host's modules join "
                    "as its clients (--listen), joined to the world's router (--connect). "
                    "With credentials from swarm keys --routers it checks each module's "
                    "certificate and lets it speak only as itself, and its link to the "
                    "world's router carries only what its modules may say and hear. It "
                    "runs until stopped.")
    r.add_argument("--id", type=int, required=True, help="the host router's number, 0 .. K-1")
    r.add_argument("--credentials", metavar="FILE",
                   help="this router's credentials (router-K.json, from swarm keys --routers "
                        "or swarm run --hosts)")
    r.add_argument("--modules", type=int, metavar="M",
                   help="how many modules join this router: it keeps a receiving thread for "
                        "each (default: those its credentials are for)")
    add_options(r, "router")
    r.set_defaults(func=cmd_router)


def entry(command: str, argv: list[str] | None = None) -> None:
    """``python -m agreeswarm.cli.world`` / ``agreeswarm.cli.module`` / ``agreeswarm.cli.router``:
    as ``swarm <command>`` (with ``argv``, default this process's), without importing the
    other subcommands."""
    from .runner import entry as alone
    alone(register, command, argv)


def module_entry(argv: list[str]) -> None:
    """``swarm module ARGV``: the entry point that swarm run's zygote forks into."""
    entry("module", argv)


MODULE_ENTRY = "agreeswarm.cli.parts:module_entry"  # as the zygote is given it
