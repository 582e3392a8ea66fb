"""The exit codes of every ``swarm`` command and process, the two errors that end a
command with one of them, and ``signals_held``, in one place (a leaf: every command
imports it)."""
from __future__ import annotations

import signal
import threading
from contextlib import contextmanager
from typing import Iterator

OK = 0
FAILED = 1  # the run failed, or a part could not start: the message says why
USAGE = 2  # a bad argument, setting or input file: one line names it
STOPPED = 3  # a module whose world stopped the run: nothing to start again for
UNUSABLE = 4  # a module that cannot run with the run's settings or its state folder: started
# again, it would fail the same way, so it is not
INTERRUPTED = 130  # Ctrl-C or SIGTERM


class UsageError(Exception):
    """Bad input from the user: printed as one line, exit code 2 (USAGE)."""


class StartError(RuntimeError):
    """A part of the swarm could not be started; the message says which and why (exit
    code 1, FAILED)."""


@contextmanager
def signals_held() -> Iterator[None]:
    """SIGTERM and SIGINT wait while the block runs, then reach the handlers set before
    it, as if they came just after: for what an interrupt must not cut in two (a
    checkpoint's write, which numpy's savez turns into a traceback from inside its zip
    file; the compiled rules' load, where Numba's callbacks lose a KeyboardInterrupt).
    Outside the main thread, where Python takes no signals, nothing waits."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    held: list[int] = []
    old = {s: signal.signal(s, lambda signum, frame: held.append(signum))
           for s in (signal.SIGTERM, signal.SIGINT)}
    try:
        yield
    finally:
        restore_signals(old)
        if held:
            signal.raise_signal(held[0])


def restore_signals(old: dict) -> None:
    """The handlers ``old`` (signal -> handler, as ``signal.signal`` returned them) set
    again; None (one set outside Python) as the default."""
    for s, h in old.items():
        signal.signal(s, signal.SIG_DFL if h is None else h)
