"""``swarm run``: the whole swarm on this machine, started and looked after by the launcher
(launcher.py): the world, a zygote that forks every module, and the host routers.

``python -m agreeswarm.cli.run`` is the same command, without importing the others (for
``swarm reproduce``, which starts runs of its own).
"""
from __future__ import annotations

from ..exits import restore_signals
from ..swarm.swarm_settings import add_options
from .options import add_run_options, from_args
from .parts import MODULE_ENTRY, interrupted, sigterm_is_interrupt


def cmd_run(args) -> int:
    old = sigterm_is_interrupt()  # stopped from outside: stop the swarm as on Ctrl-C
    try:
        launch = from_args(args, "run")  # a bad argument is told before Numba loads
        from .launcher import cmd_run as run
        return run(launch, MODULE_ENTRY)
    finally:
        # a caller in this process (a test, a script's main) gets its own handlers back,
        # unless a signal came: then the process is on its way out, and a second one
        # stays ignored until it is gone, however the stop ended
        if not interrupted():
            restore_signals(old)


def register(sub) -> None:
    p = sub.add_parser(
        "run", help="run the swarm: the world server and one process per module",
        description="Run a learning run as a swarm on this machine: the world server, whose "
                    "session is the Zenoh router, and one OS process per module, learning "
                    "over Zenoh. "
                    "It takes the run options of `swarm sim`, with the same defaults: the same "
                    "seed is the same run, with the same outputs. Its own --checkpoint-every "
                    "is the world's (default 10 episodes, against sim's 2000). A module that "
                    "dies is started again; --resume DIR goes on with a stopped run.")
    add_run_options(p)
    add_options(p, "run")
    p.add_argument("--watch", action="store_true",
                   help="show the live view of swarm watch in place of the progress bar: q "
                        "goes back to the bar, Ctrl-C stops the run")
    from .watch.web import add_web_option
    add_web_option(p, "with the progress bar, the live view in a browser: ")
    p.add_argument("--open", action="store_true",
                   help="an open bus, as before credentials: anyone who reaches the router may "
                        "speak as any process (for tests that inject messages)")
    p.set_defaults(func=cmd_run)


if __name__ == "__main__":
    from .runner import entry
    entry(register, "run")
