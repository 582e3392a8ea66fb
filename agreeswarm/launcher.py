"""``swarm run``, ``swarm world`` and ``swarm module``: the swarm's processes.

``swarm run`` is the whole swarm on this machine: an embedded Zenoh router (a
session in router mode, in this process), the world server and N module
processes, all in one process group of their own. It shows the world's progress
and leaves the world's outputs. When a child dies, or on Ctrl-C, it names the
child and why, stops the group and leaves the outputs written so far.

``swarm world`` and ``swarm module`` start the parts one at a time, for swarms
that span machines (``python -m agreeswarm.world_server`` and
``python -m agreeswarm.module_node`` are the same commands).
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from . import bus as wire
from .cli import UsageError, add_run_options, config_from_args, default_out, run_flags
from .config import load_toml
from .endpoint import LOG_LEVELS, setup_logging
from .outputs import prepare_out, result_line

RUN_EPISODES = 200  # swarm run's default: learning shows within a few minutes (docs/swarm.md)
DEADLINE = 5.0  # seconds for a module's action, each step
TIMEOUT = 60.0  # seconds to assemble the swarm, or to wait for any other message
# keys of a launch file (TOML) that are for the launcher, not the run
LAUNCH_KEYS = ("listen", "connect", "name", "deadline", "timeout", "mode")
STOP_GRACE = 3.0  # seconds between SIGTERM and SIGKILL for the children


def _launch_options(p: argparse.ArgumentParser, *, listen: bool, connect: bool,
                    deadline: bool, mode: str | None) -> None:
    g = p.add_argument_group("the swarm")
    if listen:
        g.add_argument("--listen", metavar="ENDPOINT",
                       help=f"where the router listens (default {wire.DEFAULT_ENDPOINT})")
    if connect:
        g.add_argument("--connect", metavar="ENDPOINT",
                       help=f"a router (or world) to connect to (default "
                            f"{wire.DEFAULT_ENDPOINT})")
    g.add_argument("--name", help=f"the swarm's name: its keys are swarm/<name>/... "
                                  f"(default {wire.DEFAULT_NAME})")
    if deadline:
        g.add_argument("--deadline", type=float, metavar="SECONDS",
                       help=f"time for a module's action each step; a late module stays "
                            f"where it is (default {DEADLINE:g})")
    g.add_argument("--timeout", type=float, metavar="SECONDS",
                   help=f"time to assemble the swarm, or for any other message "
                        f"(default {TIMEOUT:g})")
    if mode:
        g.add_argument("--mode", choices=wire.MODES,
                       help=f"how the module(s) join: as Zenoh peers, which also talk "
                            f"directly, or as clients of the router (default {mode})")
    g.add_argument("--log-level", choices=LOG_LEVELS, default="info",
                   help="what the processes log on stderr (default info: dropped messages, "
                        "missed deadlines, failures)")
    g.add_argument("--parent", type=int, help=argparse.SUPPRESS)


def _settings(args, defaults: dict) -> dict:
    """Launch settings: the flags, else the --config file's, else the defaults; checked."""
    data = load_toml(args.config) if getattr(args, "config", None) else {}
    out = {}
    for k, default in defaults.items():
        v = getattr(args, k, None)
        out[k] = v if v is not None else data.get(k, default)
    try:
        wire.check_name(out["name"])
        for k in ("listen", "connect"):
            if k in out and out[k] is not None:
                wire.check_endpoint(out[k], f"--{k}")
    except ValueError as e:
        raise UsageError(str(e)) from None
    for k in ("deadline", "timeout"):
        if k in out and not (isinstance(out[k], (int, float)) and out[k] > 0):
            raise UsageError(f"--{k} must be a positive number of seconds, got {out[k]!r}")
    if "mode" in out and out["mode"] not in wire.MODES:
        raise UsageError(f"--mode must be peer or client, got {out['mode']!r}")
    return out


def _die_with_parent(pid: int | None) -> None:
    """A child of ``swarm run`` ends when the launcher does, however it ends."""
    if not pid:
        return
    try:
        import ctypes
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass
    if os.getppid() != pid:
        sys.exit(1)  # the launcher is already gone


def _sigterm_is_interrupt() -> None:
    def handler(signum, frame):
        raise KeyboardInterrupt
    signal.signal(signal.SIGTERM, handler)


# --- swarm world ----------------------------------------------------------------------

def cmd_world(args) -> int:
    from .world_server.server import WorldError, run_world
    _die_with_parent(args.parent)
    _sigterm_is_interrupt()
    setup_logging(args.log_level)
    cfg = config_from_args(args, RUN_EPISODES, LAUNCH_KEYS)
    s = _settings(args, {"listen": None, "connect": None, "name": wire.DEFAULT_NAME,
                         "deadline": DEADLINE, "timeout": TIMEOUT})
    if s["listen"] and s["connect"]:
        raise UsageError("give --listen (be the router) or --connect (use one), not both")
    if not s["listen"] and not s["connect"]:
        s["listen"] = wire.DEFAULT_ENDPOINT
    out = prepare_out(Path(args.out) if args.out else default_out(cfg), args.force)
    try:
        summary = run_world(cfg, out, name=s["name"], connect=s["connect"], listen=s["listen"],
                            trace=args.trace, progress=not args.quiet, deadline=s["deadline"],
                            timeout=s["timeout"])
    except WorldError as e:
        print(f"swarm world: {e}; outputs so far in {out}", file=sys.stderr)
        return 1
    if not args.parent:
        print(result_line(cfg.condition, summary, out))
    return 0


# --- swarm module ---------------------------------------------------------------------

def cmd_module(args) -> int:
    from .module_node.node import run_module
    _die_with_parent(args.parent)
    _sigterm_is_interrupt()
    setup_logging(args.log_level)
    s = _settings(args, {"connect": wire.DEFAULT_ENDPOINT, "name": wire.DEFAULT_NAME,
                         "timeout": TIMEOUT, "mode": "client"})
    if args.id < 0:
        raise UsageError(f"--id must be a module id >= 0, got {args.id}")
    return run_module(args.id, s["connect"], s["name"], s["mode"], s["timeout"])


# --- swarm run --------------------------------------------------------------------------

def _describe(code: int) -> str:
    if code < 0:
        try:
            return f"was killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"was killed by signal {-code}"
    return f"exited with code {code}"


class Swarm:
    """The children of ``swarm run``, in one process group that is always stopped whole."""

    def __init__(self):
        self.procs: dict[str, subprocess.Popen] = {}
        self.pgid: int | None = None

    def start(self, name: str, argv: list[str]) -> None:
        p = subprocess.Popen(argv, stdin=subprocess.DEVNULL,
                             process_group=0 if self.pgid is None else self.pgid)
        if self.pgid is None:
            self.pgid = p.pid
        self.procs[name] = p

    def dead(self) -> list[tuple[str, subprocess.Popen]]:
        return [(n, p) for n, p in self.procs.items() if p.poll() is not None]

    def stop(self) -> None:
        """SIGTERM to the group, then SIGKILL after a grace period; reap every child."""
        if self.pgid is None:
            return
        for sig in (signal.SIGTERM, signal.SIGKILL):
            try:
                os.killpg(self.pgid, sig)
            except ProcessLookupError:
                break  # nobody is left in the group
            limit = time.monotonic() + STOP_GRACE
            while time.monotonic() < limit and any(p.poll() is None for p in self.procs.values()):
                time.sleep(0.02)
        for p in self.procs.values():
            p.wait()


def cmd_run(args) -> int:
    import zenoh
    _sigterm_is_interrupt()  # stopped from outside: stop the swarm as on Ctrl-C
    cfg = config_from_args(args, RUN_EPISODES, LAUNCH_KEYS)
    s = _settings(args, {"listen": wire.DEFAULT_ENDPOINT, "name": wire.DEFAULT_NAME,
                         "deadline": DEADLINE, "timeout": TIMEOUT, "mode": "peer"})
    out = prepare_out(Path(args.out) if args.out else default_out(cfg), args.force)
    try:
        router = zenoh.open(wire.session_config("router", listen=[s["listen"]]))
    except Exception as e:
        print(f"swarm run: cannot start the router on {s['listen']}: {e}", file=sys.stderr)
        return 1
    py, me = sys.executable, str(os.getpid())
    common = ["--name", s["name"], "--timeout", repr(float(s["timeout"])), "--parent", me,
              "--log-level", args.log_level]
    connect = s["listen"].replace("/0.0.0.0:", "/127.0.0.1:")
    world = [py, "-m", "agreeswarm.world_server", *run_flags(cfg), "--connect", connect,
             "--out", str(out), "--force", "--deadline", repr(float(s["deadline"])), *common]
    world += ["--trace"] if args.trace else []
    world += ["--quiet"] if args.quiet else []
    swarm = Swarm()
    with router:
        try:
            swarm.start("the world server", world)
            for i in range(cfg.modules):
                swarm.start(f"module {i}", [py, "-m", "agreeswarm.module_node", "--id", str(i),
                                            "--connect", connect, "--mode", s["mode"], *common])
            code = _watch(swarm, out)
        except KeyboardInterrupt:
            print(f"\nswarm run: interrupted; stopping the swarm; outputs so far in {out}",
                  file=sys.stderr)
            code = 130
        finally:
            swarm.stop()
    if code == 0:
        summary = json.loads((out / "summary.json").read_text())
        print(result_line(cfg.condition, summary, out))
    return code


def _watch(swarm: Swarm, out: Path) -> int:
    """Wait for the world to finish and the modules to follow; 1 if any child fails."""
    world = swarm.procs["the world server"]
    finished_at = None
    while True:
        dead = swarm.dead()
        failed = [(n, p) for n, p in dead if p.returncode != 0]
        if failed:
            failed.sort(key=lambda np_: np_[0] == "the world server")  # modules first
            for n, p in failed:
                print(f"swarm run: {n} (pid {p.pid}) {_describe(p.returncode)}",
                      file=sys.stderr)
            print(f"swarm run: stopping the swarm; outputs so far in {out}", file=sys.stderr)
            return 1
        if len(dead) == len(swarm.procs):
            return 0
        if world.returncode == 0:
            finished_at = finished_at or time.monotonic()
            if time.monotonic() - finished_at > TIMEOUT:
                left = [n for n, p in swarm.procs.items() if p.poll() is None]
                print(f"swarm run: {', '.join(left)} did not exit after the run",
                      file=sys.stderr)
                return 1
        time.sleep(0.05)


def register(sub) -> None:
    p = sub.add_parser(
        "run", help="run the swarm: a router, the world server and one process per module",
        description="Run a learning run as a swarm on this machine: an embedded Zenoh router, "
                    "the world server and one OS process per module, learning over Zenoh. "
                    "Same options, defaults and outputs as `swarm sim`, except --episodes "
                    f"(default {RUN_EPISODES}).")
    add_run_options(p, RUN_EPISODES)
    _launch_options(p, listen=True, connect=False, deadline=True, mode="peer")
    p.set_defaults(func=cmd_run)

    w = sub.add_parser(
        "world", help="run the world server alone (modules join with `swarm module`)",
        description="Run the world server: it owns the lattice, runs the episodes and writes "
                    "the outputs. It is the router (--listen, the default) or joins one "
                    "(--connect). Start `swarm module --id I` for every id.")
    add_run_options(w, RUN_EPISODES)
    _launch_options(w, listen=True, connect=True, deadline=True, mode=None)
    w.set_defaults(func=cmd_world)

    m = sub.add_parser(
        "module", help="run one module of a swarm",
        description="Run module --id I: it learns the run's settings from the world server "
                    "and takes part in every episode until the run ends.")
    m.add_argument("--id", type=int, required=True, help="the module's id, 0 .. N-1")
    m.add_argument("--config", metavar="FILE.toml",
                   help="a launch file: its connect/name/timeout/mode keys are used")
    _launch_options(m, listen=False, connect=True, deadline=False, mode="client")
    m.set_defaults(func=cmd_module)


def entry(command: str) -> None:
    """``python -m agreeswarm.world_server`` / ``agreeswarm.module_node``: as ``swarm <command>``,
    without importing the other subcommands."""
    from .cli import OneLineParser, main
    parser = OneLineParser(prog="swarm")
    register(parser.add_subparsers(dest="command"))
    sys.exit(main([command, *sys.argv[1:]], parser))
