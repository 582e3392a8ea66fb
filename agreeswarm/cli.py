"""The ``swarm`` command. Each subcommand module adds itself through ``register``.

Exit codes (``exits.py``): 0 done, 1 a run that failed or a part that could not start,
2 a bad argument, setting or file (one line names it), 130 interrupted.
"""
from __future__ import annotations

import argparse
import importlib
import os
import signal
import sys

from . import exits
from .args import OneLineParser, int_at_least
from .checkpoint import CheckpointError
from .conditions import ConditionError
from .config import ConfigError
from .exits import StartError, UsageError
from .run_options import add_run_options, from_args
from .outputs import OutputError, result_line
from .security import SecurityError
from .swarm_settings import SettingError

# modules with a register(subparsers) function, one per group of subcommands
SUBCOMMAND_MODULES = ["agreeswarm.cli", "agreeswarm.swarm_cli", "agreeswarm.experiments",
                      "agreeswarm.evaluate", "agreeswarm.render", "agreeswarm.watch.command"]


class StopOnSignals:
    """SIGINT and SIGTERM ask for a clean stop at the next episode's end (a checkpoint is
    written then); a second one stops at once."""

    def __init__(self):
        self.asked = False

    def __call__(self) -> bool:
        return self.asked

    def _handler(self, signum, frame):
        if self.asked:
            raise KeyboardInterrupt
        self.asked = True
        print(f"\nswarm: {signal.Signals(signum).name}: stopping after this episode "
              f"(again to stop at once)", file=sys.stderr)

    def __enter__(self):
        self.old = {s: signal.signal(s, self._handler) for s in (signal.SIGINT, signal.SIGTERM)}
        return self

    def __exit__(self, *exc):
        for s, h in self.old.items():
            signal.signal(s, h)


def cmd_sim(args: argparse.Namespace) -> int:
    from .sim import simulate
    launch = from_args(args, "sim")
    cfg, f = launch.run, launch.files
    with StopOnSignals() as stop:
        res = simulate(cfg, f.out, trace=f.trace, force=f.force, progress=not f.quiet,
                       resume=f.resume, checkpoint_every=args.checkpoint_every,
                       should_stop=stop, tensorboard=f.tensorboard, rerun=f.rerun)
    print(result_line(cfg.condition, res.summary, f.out))
    if res.summary["status"] == "interrupted":
        print(f"swarm sim: interrupted; go on with: swarm sim --resume {f.out}",
              file=sys.stderr)
        return exits.INTERRUPTED
    return exits.OK


def register(sub) -> None:
    from .sim import CHECKPOINT_EVERY
    p = sub.add_parser("sim", help="run a whole learning run in one process (fast)",
                       description="Run the learners and the world inside one process. "
                                   "Writes config.json, summary.json, curve.csv, curve.png, "
                                   "policies.npz (and trace.jsonl with --trace) and "
                                   "checkpoint.npz into --out. Ctrl-C stops after the "
                                   "block of episodes under way (at most 64); --resume "
                                   "goes on.")
    add_run_options(p)
    p.add_argument("--checkpoint-every", type=int_at_least("--checkpoint-every", 0),
                   default=CHECKPOINT_EVERY, metavar="K",
                   help=f"write a checkpoint every K episodes, and when the run stops "
                        f"(default {CHECKPOINT_EVERY}; 0: only when it stops)")
    p.set_defaults(func=cmd_sim)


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


if __name__ == "__main__":
    sys.exit(main())
