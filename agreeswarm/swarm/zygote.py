"""A fork server for ``swarm run``'s modules: it imports and compiles once, then forks.

A module process's start, importing numpy and Numba and loading the compiled rules
before it touches Zenoh, costs CPU time that forty of them on two cores feel
(docs/benchmarks.md, "a module process's start"). The zygote pays that once. It opens
no Zenoh session (a forked child could not use one), and each child it forks is a
whole module process of its own, in the swarm's process group, that opens its own
session.

The protocol, one JSON object a line: on stdin ``{"start": NAME, "argv": [...]}``
(the arguments of ``swarm module``), with ``"netns": PATH`` for a child that runs in
that network namespace (``swarm run --hosts``: one zygote for every host); on the file
descriptor given, ``{"ready": true}``
once, then ``{"started": NAME, "pid": PID}`` and ``{"exited": PID, "code": CODE}``
(CODE as subprocess gives it: negative for a signal). ``Zygote`` is the launcher's
side of it.
"""
from __future__ import annotations

import json
import os
import select
import signal
import subprocess
import sys
import time
from importlib import import_module

from ..exits import UNUSABLE, StartError


def die_with_parent(pid: int | None) -> None:
    """A child of ``swarm run`` ends when its parent does, however it ends."""
    if not pid:
        return
    try:
        import ctypes
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass
    if os.getppid() != pid:
        sys.exit(1)  # the parent is already gone


def set_title(title: str) -> None:
    """What ps and top show for this process: its role, its id and the swarm's name."""
    import setproctitle
    setproctitle.setproctitle(title)


# --- the fork server ------------------------------------------------------------------

def load_entry(spec: str):
    """``package.module:function``, imported: what each child runs."""
    module, _, name = spec.partition(":")
    return getattr(import_module(module), name)


def _child(run, argv: list[str], out_fd: int, netns: str | None = None) -> None:
    """In the forked child: become ``run(ARGV)`` (``swarm module ARGV``), in network
    namespace ``netns`` if given, and never return."""
    os.close(out_fd)
    if netns:
        from .netbed import enter
        try:
            enter(netns)  # before any socket: Zenoh's threads start in it too
        except OSError as e:
            print(f"swarm zygote: cannot enter the network namespace {netns}: {e.strerror}",
                  file=sys.stderr, flush=True)
            os._exit(UNUSABLE)
    fd = os.open(os.devnull, os.O_RDONLY)
    os.dup2(fd, 0)
    os.close(fd)
    signal.signal(signal.SIGCHLD, signal.SIG_DFL)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    code = 1
    try:
        sys.argv = ["swarm", *argv]
        run(argv)
    except SystemExit as e:
        code = e.code if isinstance(e.code, int) else 1
    except BaseException:
        import traceback
        traceback.print_exc()
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)


def main() -> None:
    out_fd = int(sys.argv[1])
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # no threads to lose in a fork
    die_with_parent(int(sys.argv[2]))
    set_title(f"swarm zygote [{sys.argv[3]}]")
    run = load_entry(sys.argv[4])  # imported once, for every child
    from ..module_node import node  # noqa: F401 (a child's code: imported once, not in each)
    from ..module_node.learner import warm_up
    warm_up()
    out = os.fdopen(out_fd, "w", buffering=1)

    def say(**msg):
        out.write(json.dumps(msg) + "\n")

    say(ready=True)
    signal.signal(signal.SIGTERM, lambda *a: os._exit(0))  # no teardown: it holds nothing
    buf = b""
    while True:
        r, _, _ = select.select([0], [], [], 0.05)
        if r:
            chunk = os.read(0, 65536)
            if not chunk:
                return  # the launcher is gone
            buf += chunk
            while b"\n" in buf:
                line, buf = buf.split(b"\n", 1)
                cmd = json.loads(line)
                pid = os.fork()
                if pid == 0:
                    _child(run, cmd["argv"], out_fd, cmd.get("netns"))
                say(started=cmd["start"], pid=pid)
        while True:  # reap
            try:
                pid, status = os.waitpid(-1, os.WNOHANG)
            except ChildProcessError:
                break
            if pid == 0:
                break
            code = -os.WTERMSIG(status) if os.WIFSIGNALED(status) else os.WEXITSTATUS(status)
            say(exited=pid, code=code)


# --- the launcher's side --------------------------------------------------------------

class Zygote:
    """The fork server, as the launcher drives it: ``fork`` a module, hear who exited.

    Every exit it reports is kept by pid, whenever it comes: a module that dies at
    once may be reported before the launcher has heard it was started."""

    def __init__(self, py: str, label: str, entry: str, pgid: int | None,
                 timeout: float = 60.0, stderr=None):
        r, w = os.pipe()
        self.proc = subprocess.Popen([py, "-m", "agreeswarm.swarm.zygote", str(w), str(os.getpid()),
                                      label, entry], stdin=subprocess.PIPE, pass_fds=(w,),
                                     process_group=pgid, stderr=stderr)
        os.close(w)
        self._r, self._buf = r, b""
        os.set_blocking(r, False)
        self.started: dict[str, int] = {}  # name -> pid, as reported
        self.exited: dict[int, int] = {}  # pid -> exit code, as reported
        limit = time.monotonic() + timeout
        while not any(m.get("ready") for m in self._messages()):
            if self.proc.poll() is not None or time.monotonic() > limit:
                raise StartError(f"swarm run: the module zygote did not start "
                                 f"({'it exited' if self.proc.poll() is not None else 'timeout'})")
            time.sleep(0.01)

    @property
    def alive(self) -> bool:
        return self.proc.poll() is None

    def _messages(self) -> list[dict]:
        try:
            self._buf += os.read(self._r, 65536)
        except BlockingIOError:
            pass
        out = []
        while b"\n" in self._buf:
            line, self._buf = self._buf.split(b"\n", 1)
            out.append(json.loads(line))
        return out

    def pump(self) -> None:
        """The zygote's news: children started and exited."""
        for m in self._messages():
            if "exited" in m:
                self.exited[m["exited"]] = m["code"]
            elif "started" in m:
                self.started[m["started"]] = m["pid"]

    def fork(self, name: str, argv: list[str], timeout: float = 10.0) -> int:
        """Module ``name`` as ``swarm module ARGV``; its pid."""
        return self.fork_all({name: argv}, timeout)[name]

    def fork_all(self, modules: dict[str, list[str]], timeout: float = 10.0,
                 netns: dict[str, str] | None = None) -> dict[str, int]:
        """Every module ``name: argv`` at once (the zygote forks them one after another,
        without waiting for the launcher in between), each in its network namespace
        ``netns[name]`` if given; their pids by name. It fails when none has started for
        ``timeout`` seconds."""
        netns = netns or {}
        for name in modules:
            self.started.pop(name, None)
        try:
            self.proc.stdin.write(b"".join(json.dumps(
                {"start": n, "argv": a, **({"netns": netns[n]} if n in netns else {})}
            ).encode() + b"\n" for n, a in modules.items()))
            self.proc.stdin.flush()
        except OSError as e:
            raise StartError(f"swarm run: the module zygote is gone: {e.strerror}") from None
        limit, started = time.monotonic() + timeout, 0
        while not all(n in self.started for n in modules):
            if time.monotonic() > limit or not self.alive:  # none started for ``timeout`` s
                missing = sorted(set(modules) - set(self.started))
                raise StartError(f"swarm run: the module zygote did not start "
                                 f"{', '.join(missing)}")
            self.pump()
            if len(self.started) > started:
                limit, started = time.monotonic() + timeout, len(self.started)
            time.sleep(0.002)
        return {n: self.started.pop(n) for n in modules}

    def close(self) -> None:
        os.close(self._r)


if __name__ == "__main__":
    main()
