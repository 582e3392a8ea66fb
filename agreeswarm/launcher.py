"""``swarm run``, ``swarm world`` and ``swarm module``: the swarm's processes.

``swarm run`` is the whole swarm on this machine: an embedded Zenoh router (a
session in router mode, in this process), the world server and N module
processes, all in one process group of their own. It shows the world's progress
and leaves the world's outputs. A module that dies is started again (``--restarts``
times at most), from its own state folder; the world sends everyone back to the
start of the episode under way, and the run goes on as if nothing had happened. When
the world dies, or on Ctrl-C, it names the child and why, stops the group and leaves
the outputs and the checkpoints: ``swarm run --resume DIR`` goes on.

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
from . import checkpoint as ck
from . import security
from .cli import (UsageError, add_run_options, config_from_args, default_out, resume_config,
                  run_flags)
from .config import load_toml
from .sim import resumable
from .endpoint import LOG_LEVELS, setup_logging
from .outputs import prepare_out, result_line

DEADLINE = 5.0  # seconds for a module's action, each step
TIMEOUT = 60.0  # seconds to assemble the swarm, or to wait for any other message
REJOIN_TIMEOUT = 60.0  # seconds for a module that died to come back
CHECKPOINT_EVERY = 10  # episodes between the world's checkpoints
RESTARTS = 3  # restarts of each module, at most
STOP_GRACE = 3.0  # seconds between SIGTERM and SIGKILL for the children


def _launch_options(p: argparse.ArgumentParser, *, listen: bool, connect: bool,
                    world: bool, mode: str | None) -> None:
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
    if world:
        g.add_argument("--deadline", type=float, metavar="SECONDS",
                       help=f"time for a module's action each step; a late module stays "
                            f"where it is (default {DEADLINE:g})")
        g.add_argument("--rejoin-timeout", type=float, metavar="SECONDS",
                       help=f"time for a module that died to come back; the episode under "
                            f"way then runs again (default {REJOIN_TIMEOUT:g})")
        g.add_argument("--checkpoint-every", type=int, metavar="K",
                       help=f"the world's checkpoint every K episodes, and when it stops "
                            f"(default {CHECKPOINT_EVERY}; 0: only when it stops)")
    g.add_argument("--timeout", type=float, metavar="SECONDS",
                   help=f"time to assemble the swarm, or for any other message; an "
                        f"episode that has not ended this long after its end runs again "
                        f"(default {TIMEOUT:g})")
    if mode:
        g.add_argument("--mode", choices=wire.MODES,
                       help=f"how the module(s) join: as Zenoh peers, which also talk "
                            f"directly, or as clients of the router (default {mode}; a closed "
                            f"swarm's are clients)")
    g.add_argument("--zenoh-config", metavar="FILE",
                   help="a Zenoh config (JSON5) merged into every session this command opens: "
                        "your transports and limits; the swarm's own keys win where the two "
                        "collide, and each collision is reported")
    g.add_argument("--log-level", choices=LOG_LEVELS, default="info",
                   help="what the processes log on stderr (default info: dropped messages, "
                        "missed deadlines, restarts, failures)")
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
        if getattr(args, "zenoh_config", None):  # unreadable: refused before anything is written
            wire.session_config("peer", user_config=args.zenoh_config)
    except ValueError as e:
        raise UsageError(str(e)) from None
    for k in ("deadline", "timeout", "rejoin_timeout"):
        if k in out and not (isinstance(out[k], (int, float)) and out[k] > 0):
            raise UsageError(f"--{k.replace('_', '-')} must be a positive number of seconds, "
                             f"got {out[k]!r}")
    for k in ("restarts", "checkpoint_every"):
        if k in out and not (isinstance(out[k], int) and out[k] >= 0):
            raise UsageError(f"--{k.replace('_', '-')} must be a whole number >= 0, "
                             f"got {out[k]!r}")
    if out.get("mode") is not None and out["mode"] not in wire.MODES:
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
    """SIGTERM and SIGINT stop the process as Ctrl-C does, even where SIGINT came in
    ignored (a job started in the background by a script inherits that)."""
    def handler(signum, frame):
        raise KeyboardInterrupt
    signal.signal(signal.SIGTERM, handler)
    signal.signal(signal.SIGINT, handler)


# --- swarm world ----------------------------------------------------------------------

WORLD_DEFAULTS = {"listen": None, "connect": None, "name": wire.DEFAULT_NAME,
                  "deadline": DEADLINE, "timeout": TIMEOUT, "rejoin_timeout": REJOIN_TIMEOUT,
                  "checkpoint_every": CHECKPOINT_EVERY}


def cmd_world(args) -> int:
    from .world_server.server import WorldError, run_world
    _die_with_parent(args.parent)
    _sigterm_is_interrupt()
    setup_logging(args.log_level)
    s = _settings(args, WORLD_DEFAULTS)
    if s["listen"] and s["connect"]:
        raise UsageError("give --listen (be the router) or --connect (use one), not both")
    if not s["listen"] and not s["connect"]:
        s["listen"] = wire.DEFAULT_ENDPOINT
    saved = None
    if args.resume:
        cfg, out = resume_config(args)
        saved = resumable(cfg, out)
        trace = saved.meta["trace"]
    else:
        cfg = config_from_args(args)
        out = Path(args.out) if args.prepared else \
            prepare_out(Path(args.out) if args.out else default_out(cfg), args.force)
        trace = args.trace
    try:
        summary = run_world(cfg, out, name=s["name"], connect=s["connect"], listen=s["listen"],
                            trace=trace, progress=not args.quiet, deadline=s["deadline"],
                            timeout=s["timeout"], rejoin_timeout=s["rejoin_timeout"],
                            checkpoint_every=s["checkpoint_every"], resume=saved,
                            credentials=args.credentials, user_config=args.zenoh_config)
    except WorldError as e:
        print(f"swarm world: {e}; outputs so far in {out}; go on with --resume {out}",
              file=sys.stderr)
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
    state = args.state or str(Path("swarm-state") / s["name"] / f"module-{args.id}")
    return run_module(args.id, s["connect"], s["name"], s["mode"], s["timeout"], state,
                      args.cause or "", args.credentials, args.zenoh_config)


# --- swarm run --------------------------------------------------------------------------

def _describe(code: int) -> str:
    if code < 0:
        try:
            return f"was killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"was killed by signal {-code}"
    return f"exited with code {code}"


class Forked:
    """A module the zygote forked: what the launcher uses of a Popen."""

    def __init__(self, pid: int, swarm: "Swarm"):
        self.pid, self.swarm, self.returncode = pid, swarm, None

    def poll(self):
        self.swarm.pump()
        return self.returncode

    def wait(self, timeout: float = STOP_GRACE):
        limit = time.monotonic() + timeout
        while self.poll() is None and time.monotonic() < limit:
            if not os.path.exists(f"/proc/{self.pid}"):  # reaped by another, after the zygote
                self.returncode = -signal.SIGKILL
                break
            time.sleep(0.02)
        return self.returncode


class Swarm:
    """The children of ``swarm run``, in one process group that is always stopped whole.

    Modules are forked by a zygote (``agreeswarm.zygote``) that has imported and
    compiled everything once; without one they start as processes of their own."""

    def __init__(self):
        self.procs: dict[str, subprocess.Popen | Forked] = {}
        self.argv: dict[str, list[str]] = {}
        self.pgid: int | None = None
        self.zygote: subprocess.Popen | None = None
        self._zr, self._buf, self._forked = None, b"", {}
        self._started: dict[str, int] = {}  # module name -> pid, as the zygote reports it

    def start(self, name: str, argv: list[str]) -> None:
        p = subprocess.Popen(argv, stdin=subprocess.DEVNULL,
                             process_group=0 if self.pgid is None else self.pgid)
        if self.pgid is None:
            self.pgid = p.pid
        self.procs[name], self.argv[name] = p, argv

    def start_zygote(self, py: str, label: str, timeout: float = 60.0) -> None:
        """``label`` is only shown: in ps, for the zygote and every module it forks."""
        r, w = os.pipe()
        self.zygote = subprocess.Popen([py, "-m", "agreeswarm.zygote", str(w), str(os.getpid()),
                                        label],
                                       stdin=subprocess.PIPE, pass_fds=(w,),
                                       process_group=self.pgid)
        os.close(w)
        self._zr = r
        os.set_blocking(r, False)
        limit = time.monotonic() + timeout
        while not any(m.get("ready") for m in self._messages()):
            if self.zygote.poll() is not None or time.monotonic() > limit:
                raise UsageError("swarm run: the module zygote did not start")
            time.sleep(0.01)

    def _messages(self) -> list[dict]:
        try:
            self._buf += os.read(self._zr, 65536)
        except BlockingIOError:
            pass
        out = []
        while b"\n" in self._buf:
            line, self._buf = self._buf.split(b"\n", 1)
            out.append(json.loads(line))
        return out

    def pump(self) -> None:
        """The zygote's news: children started and exited."""
        if self._zr is None:
            return
        for m in self._messages():
            if "exited" in m and m["exited"] in self._forked:
                self._forked[m["exited"]].returncode = m["code"]
            elif "started" in m:
                self._started[m["started"]] = m["pid"]

    def start_module(self, name: str, argv: list[str], extra: tuple[str, ...] = ()) -> None:
        """``argv``: the arguments of ``swarm module``, kept for a restart; ``extra``:
        more for this start only (``--parent`` is set here)."""
        if self.zygote is None or self.zygote.poll() is not None:
            self.start(name, [sys.executable, "-m", "agreeswarm.module_node", *argv, *extra,
                              "--parent", str(os.getpid())])
            self.argv[name] = argv
            return
        self.argv[name] = argv
        self._started.pop(name, None)
        self.zygote.stdin.write(json.dumps({"start": name, "argv": [
            *argv, *extra, "--parent", str(self.zygote.pid)]}).encode() + b"\n")
        self.zygote.stdin.flush()
        limit = time.monotonic() + 10
        while name not in self._started:
            if time.monotonic() > limit:
                raise RuntimeError(f"the zygote did not start {name}")
            self.pump()
            time.sleep(0.002)
        f = Forked(self._started.pop(name), self)
        self._forked[f.pid] = f
        self.procs[name] = f

    def restart(self, name: str, extra: list[str]) -> None:
        """A module again, with its own arguments and ``extra`` (why it is restarted)."""
        self.start_module(name, self.argv[name], tuple(extra))

    def dead(self) -> list[tuple[str, subprocess.Popen | Forked]]:
        return [(n, p) for n, p in self.procs.items() if p.poll() is not None]

    def stop(self) -> None:
        """SIGTERM to the group, then SIGKILL after a grace period; reap every child."""
        if self.pgid is None:
            return
        everyone = [*self.procs.values(), *([self.zygote] if self.zygote else [])]
        for sig in (signal.SIGTERM, signal.SIGKILL):
            try:
                os.killpg(self.pgid, sig)
            except ProcessLookupError:
                break  # nobody is left in the group
            limit = time.monotonic() + STOP_GRACE
            while time.monotonic() < limit and any(p.poll() is None for p in everyone):
                time.sleep(0.02)
        for p in everyone:
            p.wait()
        if self._zr is not None:
            os.close(self._zr)
            self._zr = None


RUN_DEFAULTS = {"listen": wire.DEFAULT_ENDPOINT, "name": wire.DEFAULT_NAME,
                "deadline": DEADLINE, "timeout": TIMEOUT, "mode": None,
                "rejoin_timeout": REJOIN_TIMEOUT, "restarts": RESTARTS,
                "checkpoint_every": CHECKPOINT_EVERY}


def _check_states(out: Path, n: int, saved: ck.Checkpoint) -> None:
    """Before anything starts: each module's state folder holds this run's episode."""
    from .module_node.state import ModuleStates, StateError
    for i in range(n):
        st = ModuleStates(out / "modules" / str(i), i)
        try:
            st.check(saved.meta["run"], saved.config)
            st.load(saved.episode)
        except StateError as e:
            raise UsageError(f"cannot resume {out}: {e}") from None


def cmd_run(args) -> int:
    import zenoh
    _sigterm_is_interrupt()  # stopped from outside: stop the swarm as on Ctrl-C
    s = _settings(args, RUN_DEFAULTS)
    if args.resume:
        cfg, out = resume_config(args)
        saved = resumable(cfg, out)
        _check_states(out, cfg.modules, saved)
        trace = saved.meta["trace"]
    else:
        cfg = config_from_args(args)
        out = prepare_out(Path(args.out) if args.out else default_out(cfg), args.force)
        trace = args.trace
    connect = s["listen"].replace("/0.0.0.0:", "/127.0.0.1:")
    creds = out / "credentials"
    if args.open:
        print(f"swarm run: --open: the bus is open; anyone who reaches {s['listen']} can "
              f"publish as any module or as the world", file=sys.stderr)
        router_keys = None
        s["mode"] = s["mode"] or "peer"
    else:
        if s["mode"] == "peer":
            raise UsageError("a closed swarm's modules join as clients of the router, which "
                             "checks everyone: --mode peer needs --open")
        s["mode"] = "client"
        router_keys = security.make_passwords(creds, s["name"], cfg.modules, connect)
        print(f"swarm run: a closed swarm; credentials in {creds}; to watch it:\n  "
              f"{security.observer_command(creds / 'observer.json5', s['name'])}",
              file=sys.stderr)
    clash: list[str] = []
    try:
        router = zenoh.open(wire.session_config("router", listen=[s["listen"]],
                                                security=router_keys,
                                                user_config=args.zenoh_config,
                                                collisions=clash))
    except Exception as e:
        print(f"swarm run: cannot start the router on {s['listen']}: {e}", file=sys.stderr)
        return 1
    for key in clash:
        print(f"swarm run: {wire.collided(key)}", file=sys.stderr)
    py, me = sys.executable, str(os.getpid())
    common = ["--name", s["name"], "--timeout", repr(float(s["timeout"])),
              "--log-level", args.log_level]
    common += ["--zenoh-config", args.zenoh_config] if args.zenoh_config else []
    world = [py, "-m", "agreeswarm.world_server", "--connect", connect,
             "--deadline", repr(float(s["deadline"])),
             "--rejoin-timeout", repr(float(s["rejoin_timeout"])),
             "--checkpoint-every", str(s["checkpoint_every"]), *common, "--parent", me]
    if args.resume:
        world += ["--resume", str(out), "--episodes", str(cfg.episodes)]
    else:
        world += [*run_flags(cfg), "--out", str(out), "--prepared"] + (["--trace"] if trace
                                                                        else [])
    world += ["--quiet"] if args.quiet else []
    world += [] if args.open else ["--credentials", str(creds / "world.json")]
    swarm = Swarm()
    with router:
        try:
            swarm.start("the world server", world)
            swarm.start_zygote(py, f"--name {s['name']}")
            for i in range(cfg.modules):
                auth = [] if args.open else ["--credentials", str(creds / f"module-{i}.json")]
                swarm.start_module(f"module {i}", [
                    "--id", str(i), "--connect", connect, "--mode", s["mode"],
                    "--state", str(out / "modules" / str(i)), *auth, *common])
            code = _watch(swarm, out, s["restarts"], s["timeout"])
        except KeyboardInterrupt:
            print(f"\nswarm run: interrupted; stopping the swarm; outputs so far in {out}; go on "
                  f"with: swarm run --resume {out}", file=sys.stderr)
            code = 130
        finally:
            swarm.stop()
    if code == 0:
        summary = json.loads((out / "summary.json").read_text())
        print(result_line(cfg.condition, summary, out))
    return code


def _watch(swarm: Swarm, out: Path, restarts: int, timeout: float) -> int:
    """Wait for the world to finish and the modules to follow; start again a module that
    dies (``restarts`` times at most); 1 if the world fails, or a module for good."""
    from .module_node.node import EXIT_STOPPED
    world = swarm.procs["the world server"]
    left = {n: restarts for n in swarm.procs if n.startswith("module")}
    gone: set[str] = set()  # modules dead for good: the world ends the run without them
    finished_at = None
    while True:
        for n, p in swarm.dead():
            if p.returncode in (0, EXIT_STOPPED) or n == "the world server" or n in gone:
                continue  # done, or stopped by the world: nothing to start again
            how = _describe(p.returncode)
            if world.poll() is None and left[n] > 0:
                left[n] -= 1
                print(f"swarm run: {n} (pid {p.pid}) {how}; starting it again "
                      f"({restarts - left[n]} of {restarts})", file=sys.stderr)
                swarm.restart(n, ["--cause", f"{n} (pid {p.pid}) {how}"])
                continue
            gone.add(n)
            if world.poll() is None:
                print(f"swarm run: {n} (pid {p.pid}) {how}; no restarts left: the world "
                      f"ends the run when its rejoin timeout passes", file=sys.stderr)
        if world.poll() is not None and world.returncode != 0:
            print(f"swarm run: the world server (pid {world.pid}) "
                  f"{_describe(world.returncode)}; stopping the swarm; outputs so far in "
                  f"{out}; go on with: swarm run --resume {out}", file=sys.stderr)
            return 1
        if all(p.poll() is not None for p in swarm.procs.values()):
            return 0
        if world.returncode == 0:
            finished_at = finished_at or time.monotonic()
            if time.monotonic() - finished_at > timeout:
                waiting = [n for n, p in swarm.procs.items() if p.poll() is None]
                print(f"swarm run: {', '.join(waiting)} did not exit after the run",
                      file=sys.stderr)
                return 1
        time.sleep(0.05)


def register(sub) -> None:
    p = sub.add_parser(
        "run", help="run the swarm: a router, the world server and one process per module",
        description="Run a learning run as a swarm on this machine: an embedded Zenoh router, "
                    "the world server and one OS process per module, learning over Zenoh. "
                    "Same options, defaults and outputs as `swarm sim`: the same seed is the "
                    "same run. A module that dies is started again; --resume DIR goes on "
                    "with a stopped run.")
    add_run_options(p)
    _launch_options(p, listen=True, connect=False, world=True, mode="client, or peer with "
                                                                    "--open")
    p.add_argument("--restarts", type=int, metavar="N",
                   help=f"times each module is started again after dying (default {RESTARTS})")
    p.add_argument("--open", action="store_true",
                   help="an open bus, as before credentials: anyone who reaches the router may "
                        "speak as any process (for tests that inject messages)")
    p.set_defaults(func=cmd_run)

    w = sub.add_parser(
        "world", help="run the world server alone (modules join with `swarm module`)",
        description="Run the world server: it owns the lattice, runs the episodes and writes "
                    "the outputs and its checkpoints. It is the router (--listen, the default) "
                    "or joins one (--connect). Start `swarm module --id I` for every id. "
                    "--resume DIR goes on from the run's checkpoint.")
    add_run_options(w)
    _launch_options(w, listen=True, connect=True, world=True, mode=None)
    w.add_argument("--prepared", action="store_true", help=argparse.SUPPRESS)  # by swarm run
    w.add_argument("--credentials", metavar="FILE",
                   help="the world's credentials: world.json from swarm keys makes it the "
                        "router (--listen) that checks everyone's certificate and enforces the "
                        "access list; swarm run's world.json (a user and password) proves who "
                        "it is to swarm run's router (--connect)")
    w.set_defaults(func=cmd_world)

    k = sub.add_parser(
        "keys", help="make the certificates and credentials of a closed swarm across machines",
        description="Write a certificate authority and, for the world, each module and the "
                    "observer, a certificate (its common name is the process's role) and its "
                    "credentials file, for mutual TLS: each process proves who it is, and the "
                    "world, the router, lets each speak only as itself. Files are readable by "
                    "their owner only; copy each process's to its machine.")
    k.add_argument("dir", metavar="DIR", help="where to write them")
    k.add_argument("--modules", type=int, required=True, help="N, the number of modules")
    k.add_argument("--name", default=wire.DEFAULT_NAME, help="the swarm's name (default "
                                                             f"{wire.DEFAULT_NAME})")
    k.add_argument("--host", action="append", metavar="HOST",
                   help="a name or address the world is reached at (repeat; default 127.0.0.1 "
                        "and localhost)")
    k.add_argument("--connect", metavar="ENDPOINT",
                   help="the world's endpoint, for the observer's zenoh-cli config and the "
                        "commands printed (default tls/<first --host>:7447)")
    k.add_argument("--force", action="store_true", help="write into a non-empty DIR")
    k.set_defaults(func=cmd_keys)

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
    _launch_options(m, listen=False, connect=True, world=False, mode="client")
    m.set_defaults(func=cmd_module)


def cmd_keys(args) -> int:
    d = Path(args.dir)
    if d.exists() and any(d.iterdir()) and not args.force:
        raise UsageError(f"{d} exists and is not empty; give --force to write new keys there")
    hosts = [h.strip() for h in (args.host or []) if h.strip()] or ["127.0.0.1", "localhost"]
    args.connect = args.connect or f"tls/{hosts[0]}:7447"
    security.make_keys(d, args.name, args.modules, hosts, args.connect)
    print(f"wrote a certificate authority and the credentials of the world, {args.modules} "
          f"modules and the observer in {d} (valid for the world at {', '.join(hosts)})")
    print(f"  swarm world --listen tls/0.0.0.0:7447 --credentials {d / 'world.json'} ...")
    print(f"  swarm module --id I --connect {args.connect} --credentials {d}/module-I.json")
    print(f"  {security.observer_command(d / 'observer.json5', args.name)}")
    return 0


def entry(command: str) -> None:
    """``python -m agreeswarm.world_server`` / ``agreeswarm.module_node``: as ``swarm <command>``,
    without importing the other subcommands."""
    from .cli import OneLineParser, main
    parser = OneLineParser(prog="swarm")
    register(parser.add_subparsers(dest="command"))
    sys.exit(main([command, *sys.argv[1:]], parser))
