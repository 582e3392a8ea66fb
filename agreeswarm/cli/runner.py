"""One command of ``swarm``, run: its errors as the exit codes of ``exits.py`` (0 done, 1 a
run that failed or a part that could not start, 2 a bad argument, setting or file (one
line names it), 130 interrupted). Every command goes through ``run_command``: ``swarm``
with all of them (``cli/__init__.py``), and an entry that starts one group alone."""
from __future__ import annotations

import argparse
import os
import sys

from .. import exits
from ..args import OneLineParser
from ..bus.security import SecurityError
from ..exits import StartError, UsageError
from ..files.checkpoint import CheckpointError
from ..files.outputs import OutputError
from ..rules.config import ConfigError
from ..swarm.swarm_settings import SettingError


def run_command(argv: list[str] | None, parser: argparse.ArgumentParser) -> int:
    """Parse ``argv`` with ``parser`` and run the command it names."""
    args = parser.parse_args(argv)
    if os.environ.get("RUST_LOG"):  # Zenoh's own log, e.g. the access list's denials
        import zenoh
        zenoh.try_init_log_from_env()
    if not getattr(args, "func", None):
        parser.print_help()
        return exits.USAGE
    try:
        return int(args.func(args) or 0)
    except (ConfigError, OutputError, UsageError, CheckpointError, SecurityError,
            SettingError) as e:
        print(f"swarm {args.command}: error: {e}", file=sys.stderr)
        return exits.USAGE
    except StartError as e:  # a part that could not start: not the user's argument
        print(f"{e}", file=sys.stderr)
        return exits.FAILED
    except KeyboardInterrupt:  # a child of swarm run (--parent) leaves it to the launcher
        if not getattr(args, "parent", None):
            print(f"swarm {args.command}: interrupted", file=sys.stderr)
        return exits.INTERRUPTED


def entry(register, command: str, argv: list[str] | None = None) -> None:
    """``swarm <command>`` (with ``argv``, default this process's) among the commands that
    ``register`` adds alone: a process started by name skips importing the others."""
    parser = OneLineParser(prog="swarm")
    register(parser.add_subparsers(dest="command"))
    sys.exit(run_command([command, *(sys.argv[1:] if argv is None else argv)], parser))
