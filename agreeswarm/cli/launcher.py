"""``swarm run``: the whole swarm on this machine, its processes in one group.

It starts the world server, whose session is the swarm's Zenoh router (one hop from
the world to each module), and N module processes, all in one process group of its
own; with ``--hosts K``, on a network bed of K hosts, each with a router of its own
(``hosts.py``). Each child's command line is written from its launch record
(``swarm/launch_record.py``), made from swarm run's own. It shows the world's progress (or,
with ``--watch``, the live view of ``swarm watch``) and leaves the world's outputs. A
module that dies is started again (``--restarts`` times at most), from its own state
folder; the world sends everyone back to the start of the episode under way, and the
run goes on as if nothing had happened. When the world dies, or on Ctrl-C, it names
the child and why, stops the group and leaves the outputs and the checkpoints:
``swarm run --resume DIR`` goes on.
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

from .. import exits
from ..bus import security
from ..bus.transport import listening
from ..exits import StartError, UsageError
from ..files import checkpoint as ck
from ..files.resume import ready
from ..files.outputs import result_line
from ..swarm.launch_record import Launch, module_launch, to_argv, world_launch
from ..swarm.netbed import netns_path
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
        self.modules: dict[str, Launch] = {}  # a module's launch, kept for a restart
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

    def start_modules(self, modules: dict[str, Launch], cause: str | None = None,
                      netns: dict[str, str] | None = None) -> None:
        """Each module ``name: launch`` (kept for a restart), all at once, each in its
        namespace ``netns[name]`` if given (kept); ``cause``: why this start is a restart.
        Its parent is set here: the zygote that forks it, or the launcher."""
        self.modules.update(modules)
        self.netns.update(netns or {})
        if self.zygote is None or not self.zygote.alive:
            for name, m in modules.items():
                self.start(name, [sys.executable, "-m", "agreeswarm.cli.module",
                                  *to_argv(m.child(os.getpid(), cause))], self.netns.get(name))
            return
        pid = self.zygote.proc.pid
        pids = self.zygote.fork_all({n: to_argv(m.child(pid, cause)) for n, m in modules.items()},
                                    netns={n: netns_path(self.netns[n]) for n in modules
                                           if n in self.netns})
        for name, pid in pids.items():
            self.procs[name] = Forked(pid, self.zygote)

    def restart(self, name: str, cause: str) -> None:
        """A module again, as it was launched, after ``cause``; any other child again as
        it was started."""
        if name in self.modules:
            self.start_modules({name: self.modules[name]}, cause)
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
    (argv, namespace); ``modules``: each module's launch, in its namespace
    ``netns[name]``; ``hint``: what to say once the router is up, waited for at ``wait``
    (from this namespace) if given."""
    listen: str
    modules: dict[str, Launch]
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


def _prepare(launch: Launch) -> None:
    """Check everything ``swarm run`` needs, then make its output folder ready: nothing
    is written or started before."""
    s, cfg, f = launch.swarm, launch.run, launch.files
    if s.hosts:
        from .hosts import check
        check(launch)
    saved = ready(cfg, f)
    if saved:
        _check_states(f.out, cfg.modules, saved)


def _security(launch: Launch, connect_to: str) -> tuple[str | None, str]:
    """Write everyone's credentials, the world's (the router's) included; (what to say
    once the router is up: how to watch the swarm, the modules' mode)."""
    s = launch.swarm
    if launch.view.open:
        print(f"swarm run: --open: the bus is open; anyone who reaches {s.listen} can "
              f"publish as any module or as the world, and flood records are not signed",
              file=sys.stderr)
        return None, s.mode or ("client" if s.transport == "quic" else "peer")
    if s.mode == "peer":
        raise UsageError("a closed swarm's modules join as clients of the router, which "
                         "checks everyone: --mode peer needs --open")
    creds = launch.files.out / "credentials"
    security.make_passwords(creds, s.name, launch.run.modules, connect_to)
    return (f"swarm run: a closed swarm; credentials in {creds}; to watch it:\n  "
            f"{security.observer_command(creds / 'observer.json5', s.name)}"), "client"


def cmd_run(launch: Launch, module_entry: str) -> int:
    """``swarm run``; each module process runs ``module_entry`` (``swarm module``'s)."""
    _prepare(launch)
    if not launch.swarm.hosts:
        return _launch(launch, module_entry, _plan(launch))
    from . import hosts
    with hosts.bed(launch.swarm.hosts) as bed:  # removed in every outcome
        return _launch(launch, module_entry, Plan(**hosts.plan(launch, bed)))


def _plan(launch: Launch) -> Plan:
    """Every module a client of the world's router (or, with --open, its peer)."""
    s, v = launch.swarm, launch.view
    connect_to = s.listen.replace("/0.0.0.0:", "/127.0.0.1:")
    if listening(connect_to):  # the world would fail to listen, after the modules started
        raise StartError(f"swarm run: cannot start the router: something is listening at "
                         f"{s.listen} already; give another --listen")
    hint, mode = _security(launch, connect_to)
    creds = None if v.open else launch.files.out / "credentials"
    modules = {f"module {i}": module_launch(launch, i, connect_to, mode,
                                            creds and creds / f"module-{i}.json")
               for i in range(launch.run.modules)}
    viewed = v.watch or v.web is not None
    return Plan(s.listen, modules, hint, connect_to if hint or viewed else None,
                credentials=creds and creds / "world.json")


def _launch(launch: Launch, module_entry: str, plan: Plan) -> int:
    s, out, watch = launch.swarm, launch.files.out, launch.view.watch
    log = open(out / LOG, "a") if watch else None  # the view shows its last lines
    swarm = Swarm(log)
    try:
        world = world_launch(launch, plan.listen, plan.credentials)
        swarm.start(WORLD, [sys.executable, "-m", "agreeswarm.cli.world", *to_argv(world)],
                    plan.world_ns)
        for name, (argv, ns) in plan.routers.items():
            swarm.start(name, argv, ns)
        swarm.start_zygote(s.name, module_entry)
        swarm.start_modules(plan.modules, netns=plan.netns)
        if plan.wait:  # the hint and the view work once the world's router is up
            _until_listening(swarm.procs[WORLD], plan.wait, s.timeout)
        if plan.hint and not watch:
            print(plan.hint, file=sys.stderr)
        with _view(launch, plan.wait) as tick:
            code = _supervise(swarm, out, s.restarts, s.timeout, tick, _say(log))
    except KeyboardInterrupt:
        off_bar = "\n" if sys.stderr.isatty() else ""  # off the line of the world's bar
        print(f"{off_bar}swarm run: interrupted; stopping the swarm; outputs so far in {out}; "
              f"go on with: swarm run --resume {out}", file=sys.stderr)  # the children: quiet
        code = exits.INTERRUPTED
    finally:
        with exits.signals_held():  # a Ctrl-C now comes once every child is stopped, reaped
            swarm.stop()
            if log is not None:
                log.close()
    if code == 0:
        summary = json.loads((out / "summary.json").read_text())
        print(result_line(launch.run.condition, summary, out))
    return code


def _until_listening(world, endpoint: str, timeout: float) -> None:
    """Wait for the world's router to listen at ``endpoint``, for
    ``timeout`` at most, or until the world exits (``_supervise`` tells why)."""
    limit = time.monotonic() + timeout
    while world.poll() is None and time.monotonic() < limit and not listening(endpoint):
        time.sleep(0.1)


def _view(launch: Launch, endpoint: str):
    """--watch: the live view, whose ``tick`` the loop calls; --web: the web viewer's
    feed; else a tick that does nothing."""
    s, v, out = launch.swarm, launch.view, launch.files.out
    creds = None if v.open else str(out / "credentials" / "observer.json5")
    if v.web is not None:
        from .watch.command import Watcher
        from .watch.web import RunWeb
        return RunWeb(s.name, endpoint, creds, v.web, s.timeout, Watcher)
    if not v.watch:
        return nullcontext(lambda: None)
    from .watch.command import RunView
    return RunView(s.name, endpoint, creds, launch.run.episodes, out / LOG, s.timeout)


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
        swarm.restart(n, f"{n} (pid {p.pid}) {how}")
        return
    gone.add(n)
    if world.poll() is None:
        say(f"swarm run: {n} (pid {p.pid}) {how}; no restarts left: the world "
            f"ends the run when its rejoin timeout passes")
