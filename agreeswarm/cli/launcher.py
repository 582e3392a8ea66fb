"""``swarm run``: the whole swarm on this machine, its processes in one group.

It starts the world server, whose session is the swarm's Zenoh router (one hop from
the world to each module), and N module processes, all in one process group of its
own; with ``--hosts K``, on a network bed of K hosts, each with a router of its own
(``hosts.py``). It
shows the world's progress (or, with ``--watch``, the live view of ``swarm watch``) and
leaves the world's outputs. A module that dies is
started again (``--restarts`` times at most), from its own state folder; the world
sends everyone back to the start of the episode under way, and the run goes on as if
nothing had happened. When the world dies, or on Ctrl-C, it names the child and why,
stops the group and leaves the outputs and the checkpoints: ``swarm run --resume DIR``
goes on.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from contextlib import nullcontext
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from ..files import checkpoint as ck
from .. import exits
from ..bus import security
from ..bus.transport import listening
from ..swarm.netbed import netns_path
from .options import config_from_args, default_out, resume_config, run_flags, tensorboard_from
from .options import rerun_from
from ..exits import StartError, UsageError
from ..files.outputs import prepare_out, result_line
from ..engine.sim import resumable
from ..swarm.swarm_settings import settings, user_config_readable
from ..swarm.zygote import Zygote

STOP_GRACE = 3.0  # seconds between SIGTERM and SIGKILL for the children
WORLD = "the world server"
ROUTER = "router"  # the name of each host's router starts with it (--hosts)
LOG = "swarm.log"  # with --watch: every child's stderr, and the launcher's own lines


def describe(code: int) -> str:
    if code < 0:
        try:
            return f"was killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"was killed by signal {-code}"
    return f"exited with code {code}"


class Forked:
    """A module the zygote forked: what the launcher uses of a Popen."""

    def __init__(self, pid: int, zygote: Zygote):
        self.pid, self.zygote, self.returncode = pid, zygote, None

    def poll(self):
        if self.returncode is None:
            self.zygote.pump()
            self.returncode = self.zygote.exited.get(self.pid)
        if self.returncode is None and not self.zygote.alive \
                and not os.path.exists(f"/proc/{self.pid}"):
            self.returncode = -signal.SIGKILL  # it went with the zygote, unreported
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

    Modules are forked by a zygote (``agreeswarm.swarm.zygote``) that has imported and
    compiled everything once; without one they start as processes of their own.
    A child may run in a network namespace of its own (``--hosts``), a module forked
    by the zygote too. ``log``: a file for every child's stderr (``--watch``), else the
    launcher's."""

    def __init__(self, log=None):
        self.procs: dict[str, subprocess.Popen | Forked] = {}
        self.argv: dict[str, list[str]] = {}  # a module's arguments of swarm module
        self.commands: dict[str, tuple[list[str], str | None]] = {}  # another's, and where
        self.netns: dict[str, str] = {}  # a module's network namespace, by its name
        self.pgid: int | None = None
        self.zygote: Zygote | None = None
        self.log = log

    def start(self, name: str, argv: list[str], netns: str | None = None) -> None:
        """``argv`` as child ``name``, in namespace ``netns`` if given (``ip netns exec``,
        which becomes the command: the child is still the launcher's)."""
        self.commands.setdefault(name, (argv, netns))
        p = subprocess.Popen(["ip", "netns", "exec", netns, *argv] if netns else argv,
                             stdin=subprocess.DEVNULL, stderr=self.log,
                             process_group=0 if self.pgid is None else self.pgid)
        if self.pgid is None:
            self.pgid = p.pid
        self.procs[name] = p

    def start_zygote(self, label: str, entry: str) -> None:
        """The fork server; each module it forks runs ``entry`` (``zygote.load_entry``)."""
        self.zygote = Zygote(sys.executable, label, entry, self.pgid, stderr=self.log)

    def start_modules(self, modules: dict[str, list[str]], extra: tuple[str, ...] = (),
                      netns: dict[str, str] | None = None) -> None:
        """Each module ``name: argv`` (the arguments of ``swarm module``, kept for a
        restart), all at once, each in its namespace ``netns[name]`` if given (kept);
        ``extra``: more for this start only (``--parent`` is set here)."""
        self.argv.update(modules)
        self.netns.update(netns or {})
        if self.zygote is None or not self.zygote.alive:
            for name, argv in modules.items():
                self.start(name, [sys.executable, "-m", "agreeswarm.cli.module", *argv,
                                  *extra, "--parent", str(os.getpid())], self.netns.get(name))
            return
        mine = ["--parent", str(self.zygote.proc.pid)]
        pids = self.zygote.fork_all({n: [*a, *extra, *mine] for n, a in modules.items()},
                                    netns={n: netns_path(self.netns[n]) for n in modules
                                           if n in self.netns})
        for name, pid in pids.items():
            self.procs[name] = Forked(pid, self.zygote)

    def restart(self, name: str, extra: list[str]) -> None:
        """A module again, with its own arguments and ``extra`` (why it is restarted); any
        other child again as it was started."""
        if name in self.argv:
            self.start_modules({name: self.argv[name]}, tuple(extra))
        else:
            self.start(name, *self.commands[name])

    def dead(self) -> list[tuple[str, subprocess.Popen | Forked]]:
        return [(n, p) for n, p in self.procs.items() if p.poll() is not None]

    def stop(self) -> None:
        """SIGTERM to the group, then SIGKILL after a grace period; reap every child."""
        if self.pgid is None:
            return
        everyone = [*self.procs.values(), *([self.zygote.proc] if self.zygote else [])]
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
        if self.zygote is not None:
            self.zygote.close()


@dataclass
class Plan:
    """What ``swarm run`` starts, and where: the world's router listens at ``listen``
    (in namespace ``world_ns``, if given); ``routers``: other children, name ->
    (argv, namespace); ``modules``: each module's own arguments of ``swarm module``, in
    its namespace ``netns[name]``; ``hint``: what to say once the router is up, waited
    for at ``wait`` (from this namespace) if given."""
    listen: str
    modules: dict[str, list[str]]
    hint: str | None = None
    wait: str | None = None
    world_ns: str | None = None
    credentials: Path | None = None  # the world's
    routers: dict[str, tuple[list[str], str]] = field(default_factory=dict)
    netns: dict[str, str] = field(default_factory=dict)


def _check_states(out: Path, n: int, saved: ck.Checkpoint) -> None:
    """Before anything starts: each module's state folder holds this run's episode."""
    from ..module_node.state import ModuleStates, StateError
    for i in range(n):
        st = ModuleStates(out / "modules" / str(i), i)
        try:
            st.check(saved.meta["run"], saved.config)
            st.load(saved.episode)
        except StateError as e:
            raise UsageError(f"cannot resume {out}: {e}") from None


def _prepare(args):
    """(settings, run config, output folder, trace) of ``swarm run``, checked before
    anything is written or started."""
    s = settings(args, "run")
    if s.hosts:
        from .hosts import check_machine
        check_machine()
    user_config_readable(args.zenoh_config)
    tensorboard_from(args)  # tensorboardX is there, before anything starts
    rerun_from(args)  # and rerun-sdk
    web_ready(args)
    if args.resume:
        cfg, out = resume_config(args)
        _can_run(args, s, cfg)
        saved = resumable(cfg, out)
        _check_states(out, cfg.modules, saved)
        return s, cfg, out, saved.meta["trace"]
    cfg = config_from_args(args)
    _can_run(args, s, cfg)
    return s, cfg, prepare_out(Path(args.out) if args.out else default_out(cfg), args.force), \
        args.trace


def _can_run(args, s, cfg) -> None:
    if s.hosts:
        from .hosts import check
        check(args, s, cfg.modules)


def _security(args, s, cfg, out: Path, connect_to: str) -> str | None:
    """Write everyone's credentials, the world's (the router's) included; what to say
    once the router is up (how to watch the swarm)."""
    if args.open:
        print(f"swarm run: --open: the bus is open; anyone who reaches {s.listen} can "
              f"publish as any module or as the world, and flood records are not signed",
              file=sys.stderr)
        s.mode = s.mode or ("client" if s.transport == "quic" else "peer")
        return None
    if s.mode == "peer":
        raise UsageError("a closed swarm's modules join as clients of the router, which "
                         "checks everyone: --mode peer needs --open")
    s.mode = "client"
    creds = out / "credentials"
    security.make_passwords(creds, s.name, cfg.modules, connect_to)
    return (f"swarm run: a closed swarm; credentials in {creds}; to watch it:\n  "
            f"{security.observer_command(creds / 'observer.json5', s.name)}")


def _world_argv(args, s, cfg, out: Path, trace: bool, common: list, plan: Plan) -> list:
    world = [sys.executable, "-m", "agreeswarm.cli.world", "--listen", plan.listen,
             "--deadline", repr(float(s.deadline)),
             "--rejoin-timeout", repr(float(s.rejoin_timeout)),
             "--checkpoint-every", str(s.checkpoint_every), *common, "--parent", str(os.getpid())]
    if args.resume:
        world += ["--resume", str(out), "--episodes", str(cfg.episodes)]
    else:
        world += [*run_flags(cfg), "--out", str(out), "--prepared"] + (["--trace"] if trace
                                                                        else [])
    world += ["--quiet"] if args.quiet or args.watch else []  # --watch: the view shows it
    world += ["--tensorboard", str(args.tensorboard)] if args.tensorboard is not None else []
    world += ["--rerun", str(args.rerun)] if args.rerun is not None else []
    world += [] if plan.credentials is None else ["--credentials", str(plan.credentials)]
    return world


def cmd_run(args, module_entry: str) -> int:
    """``swarm run``; each module process runs ``module_entry`` (``swarm module``'s)."""
    s, cfg, out, trace = _prepare(args)
    if not s.hosts:
        return _launch(args, s, cfg, out, trace, module_entry, _plan(args, s, cfg, out))
    from . import hosts
    with hosts.bed(s.hosts) as bed:  # removed in every outcome
        return _launch(args, s, cfg, out, trace, module_entry,
                       Plan(**hosts.plan(args, s, cfg, out, bed)))


def _plan(args, s, cfg, out: Path) -> Plan:
    """Every module a client of the world's router (or, with --open, its peer)."""
    connect_to = s.listen.replace("/0.0.0.0:", "/127.0.0.1:")
    if listening(connect_to):  # the world would fail to listen, after the modules started
        raise StartError(f"swarm run: cannot start the router: something is listening at "
                         f"{s.listen} already; give another --listen")
    hint = _security(args, s, cfg, out, connect_to)
    creds = out / "credentials"
    modules = {f"module {i}": [
        "--id", str(i), "--connect", connect_to, "--mode", s.mode,
        "--state", str(out / "modules" / str(i)),
        *([] if args.open else ["--credentials", str(creds / f"module-{i}.json")])]
        for i in range(cfg.modules)}
    viewed = args.watch or getattr(args, "web", None) is not None
    return Plan(s.listen, modules, hint, connect_to if hint or viewed else None,
                credentials=None if args.open else creds / "world.json")


def _launch(args, s, cfg, out: Path, trace: bool, module_entry: str, plan: Plan) -> int:
    common = ["--name", s.name, "--timeout", repr(float(s.timeout)), "--log-level",
              args.log_level, "--transport", s.transport, "--copies", str(s.copies)]
    common += ["--zenoh-config", args.zenoh_config] if args.zenoh_config else []
    log = open(out / LOG, "a") if args.watch else None  # the view shows its last lines
    swarm = Swarm(log)
    try:
        swarm.start(WORLD, _world_argv(args, s, cfg, out, trace, common, plan), plan.world_ns)
        for name, (argv, ns) in plan.routers.items():
            swarm.start(name, argv, ns)
        swarm.start_zygote(s.name, module_entry)
        swarm.start_modules({n: [*a, *common] for n, a in plan.modules.items()},
                            netns=plan.netns)
        if plan.wait:  # the hint and the view work once the world's router is up
            _until_listening(swarm.procs[WORLD], plan.wait, s.timeout)
        if plan.hint and not args.watch:
            print(plan.hint, file=sys.stderr)
        with _view(args, s, plan.wait, out, cfg.episodes) as tick:
            code = _supervise(swarm, out, s.restarts, s.timeout, tick, _say(log))
    except KeyboardInterrupt:
        off_bar = "\n" if sys.stderr.isatty() else ""  # off the line of the world's bar
        print(f"{off_bar}swarm run: interrupted; stopping the swarm; outputs so far in {out}; "
              f"go on with: swarm run --resume {out}", file=sys.stderr)  # the children: quiet
        code = exits.INTERRUPTED
    finally:
        swarm.stop()
        if log is not None:
            log.close()
    if code == 0:
        summary = json.loads((out / "summary.json").read_text())
        print(result_line(cfg.condition, summary, out))
    return code


def _until_listening(world, endpoint: str, timeout: float) -> None:
    """Wait for the world's router to listen at ``endpoint``, for
    ``timeout`` at most, or until the world exits (``_supervise`` tells why)."""
    limit = time.monotonic() + timeout
    while world.poll() is None and time.monotonic() < limit and not listening(endpoint):
        time.sleep(0.1)


def web_ready(args) -> None:
    """--web: not with --watch, and rerun-sdk is there."""
    if getattr(args, "web", None) is not None:
        if args.watch:
            raise UsageError("give --watch (the terminal's view) or --web (a browser's), "
                             "not both")
        from .options import rerun_ready
        rerun_ready("--web")


def _view(args, s, endpoint: str, out: Path, episodes: int):
    """--watch: the live view, whose ``tick`` the loop calls; --web: the web viewer's
    feed; else a tick that does nothing."""
    if getattr(args, "web", None) is not None:
        from .watch.command import Watcher
        from .watch.web import RunWeb
        creds = out / "credentials" / "observer.json5"
        return RunWeb(s.name, endpoint, None if args.open else str(creds), args.web,
                      s.timeout, Watcher)
    if not args.watch:
        return nullcontext(lambda: None)
    from .watch.command import RunView
    creds = out / "credentials" / "observer.json5"
    return RunView(s.name, endpoint, None if args.open else str(creds), episodes, out / LOG,
                   s.timeout)


def _say(log) -> Callable[[str], None]:
    """How the launcher says what happens: on stderr, or with the view on, into ``log``
    beside the children's lines (the view shows them, and prints them when it ends)."""
    if log is None:
        return lambda line: print(line, file=sys.stderr)

    def say(line: str) -> None:
        log.write(line + "\n")
        log.flush()
    return say


def _supervise(swarm: Swarm, out: Path, restarts: int, timeout: float,
               tick: Callable[[], None] = lambda: None,
               say: Callable[[str], None] | None = None) -> int:
    """Wait for the world to finish and the modules to follow; start again a module that
    dies, or a host's router (``restarts`` times at most each); 1 if the world fails, or
    a module for good. ``tick()`` comes after each look (the live view); ``say`` tells
    what happened."""
    say = say or _say(None)
    world = swarm.procs[WORLD]
    left = {n: restarts for n in swarm.procs if n != WORLD}
    gone: set[str] = set()  # dead for good: the world ends the run without them
    finished_at = None
    while True:
        for n, p in swarm.dead():
            if n != WORLD and n not in gone:
                _dead(swarm, n, p, world, left, gone, restarts, say)
        ended = world.poll()  # once: the world may exit between two looks
        if ended is not None and ended != 0:
            say(f"swarm run: {WORLD} (pid {world.pid}) {describe(ended)}; "
                f"stopping the swarm; outputs so far in {out}; go on with: swarm run "
                f"--resume {out}")
            return exits.FAILED
        staying = [n for n, p in swarm.procs.items()
                   if p.poll() is None and not n.startswith(ROUTER)]
        if ended == 0 and not staying:  # the hosts' routers are stopped with the group
            return 0
        if ended == 0:
            finished_at = finished_at or time.monotonic()
            if time.monotonic() - finished_at > timeout:
                say(f"swarm run: {', '.join(staying)} did not exit after the run")
                return 1
        time.sleep(0.05)
        tick()


def _dead(swarm: Swarm, n: str, p, world, left: dict, gone: set, restarts: int,
          say: Callable[[str], None]) -> None:
    """Child ``n`` (not the world) has exited: start it again, or let it go."""
    module = not n.startswith(ROUTER)
    if module and p.returncode in (exits.OK, exits.STOPPED):
        return  # done, or stopped by the world: nothing to start again for
    how = describe(p.returncode)
    if p.returncode == (exits.UNUSABLE if module else exits.USAGE):  # it would fail again
        gone.add(n)
        say(f"swarm run: {n} (pid {p.pid}) cannot run with this run's settings or "
            f"{'its state folder' if module else 'its arguments'} (its error is above); it "
            f"is not started again")
        return
    if world.poll() is None and left[n] > 0:
        left[n] -= 1
        say(f"swarm run: {n} (pid {p.pid}) {how}; starting it again "
            f"({restarts - left[n]} of {restarts})")
        swarm.restart(n, ["--cause", f"{n} (pid {p.pid}) {how}"])
        return
    gone.add(n)
    if world.poll() is None:
        say(f"swarm run: {n} (pid {p.pid}) {how}; no restarts left: the world "
            f"ends the run when its rejoin timeout passes")
