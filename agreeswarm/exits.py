"""The exit codes of every ``swarm`` command and process, and the two errors that end a
command with one of them, in one place (a leaf: every command imports it)."""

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
