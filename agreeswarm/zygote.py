"""A fork server for ``swarm run``'s modules: it imports and compiles once, then forks.

A module process spends about 0.6 s of CPU importing numpy and Numba and loading the
compiled rules before it touches Zenoh; forty of them on two cores take most of a
quarter of a minute. The zygote pays that once. It opens no Zenoh session (a forked
child could not use one), and each child it forks is a whole module process of its
own, in the swarm's process group, that opens its own session.

The protocol, one JSON object a line: on stdin ``{"start": NAME, "argv": [...]}``
(the arguments of ``swarm module``); on the file descriptor given, ``{"ready": true}``
once, then ``{"started": NAME, "pid": PID}`` and ``{"exited": PID, "code": CODE}``
(CODE as subprocess gives it: negative for a signal).
"""
from __future__ import annotations

import json
import os
import select
import signal
import sys


def _child(argv: list[str], out_fd: int) -> None:
    """In the forked child: become ``swarm module ARGV``, and never return."""
    os.close(out_fd)
    fd = os.open(os.devnull, os.O_RDONLY)
    os.dup2(fd, 0)
    os.close(fd)
    signal.signal(signal.SIGCHLD, signal.SIG_DFL)
    code = 1
    try:
        from .launcher import entry
        sys.argv = ["swarm", *argv]
        entry("module")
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
    from .launcher import _die_with_parent
    _die_with_parent(int(sys.argv[2]))
    from .module_node import node  # noqa: F401  (imported once, for every child)
    from .module_node.learner import warm_up
    warm_up()
    out = os.fdopen(out_fd, "w", buffering=1)

    def say(**msg):
        out.write(json.dumps(msg) + "\n")

    say(ready=True)
    signal.signal(signal.SIGTERM, lambda *a: sys.exit(0))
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
                    _child(cmd["argv"], out_fd)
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


if __name__ == "__main__":
    main()
