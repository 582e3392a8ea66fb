"""The ``swarm`` command: every subcommand (each module here adds its own through
``register``), and the processes' entries.

| file | holds |
|---|---|
| ``__init__.py`` | ``swarm``: the subcommands' modules, the parser of them all, ``main`` |
| ``runner.py`` | one command run, its errors as exit codes; a group of commands alone |
| ``options.py`` | a run's options; each command's launch record (``from_args``); ``swarm sim`` |
| ``run.py`` | ``swarm run``: the whole swarm on this machine |
| ``launcher.py`` | what ``swarm run`` starts and looks after: the world, the zygote, the routers |
| ``hosts.py`` | ``swarm run --hosts K``: a router per host on a network bed |
| ``parts.py`` | the swarm's parts one by one: ``swarm world``, ``module``, ``router``, ``keys`` |
| ``world.py``, ``module.py``, ``router.py`` | ``python -m agreeswarm.cli.world`` ...: one alone |
| ``evaluate.py`` | ``swarm eval``: a learned run's test episodes, each a gait or stuck |
| ``render.py`` | ``swarm render``: an episode as text, pictures or a Rerun recording |
| ``watch/`` | ``swarm watch``: the live view of a running swarm (terminal and web) |
| ``experiments/`` | ``swarm reproduce``: the paper's experiments, their analysis and report |

The processes below the CLI (the world server, the modules) never import it: a part's
entry here starts them.
"""
from __future__ import annotations

import argparse
import importlib
import sys

from .. import exits
from ..args import OneLineParser
from ..rules.conditions import ConditionError
from .runner import run_command

# modules with a register(subparsers) function, one per group of subcommands
SUBCOMMAND_MODULES = ["agreeswarm.cli.options", "agreeswarm.cli.run", "agreeswarm.cli.parts",
                      "agreeswarm.cli.experiments", "agreeswarm.cli.evaluate",
                      "agreeswarm.cli.render", "agreeswarm.cli.watch.command"]


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
        prog="swarm",
        description="Fully distributed reinforcement learning through agreement for lattice "
                    "modular robots (Varshavskaya, Kaelbling & Rus 2008).")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in SUBCOMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: list[str] | None = None, parser: argparse.ArgumentParser | None = None) -> int:
    """Run a command; ``parser`` (default: every subcommand) lets an entry point skip
    importing the subcommands it does not need."""
    try:
        parser = parser or build_parser()  # the choices of --condition load the plugins
    except ConditionError as e:
        print(f"swarm: error: {e}", file=sys.stderr)
        return exits.USAGE
    return run_command(argv, parser)
