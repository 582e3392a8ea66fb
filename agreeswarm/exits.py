"""The exit codes of every ``swarm`` command and process, in one place."""

OK = 0
FAILED = 1  # the run failed, or a part could not start: the message says why
USAGE = 2  # a bad argument, setting or input file: one line names it
STOPPED = 3  # a module whose world stopped the run: nothing to start again for
INTERRUPTED = 130  # Ctrl-C or SIGTERM
