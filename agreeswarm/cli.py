"""The ``swarm`` command. Each subcommand module adds itself through ``register``.

Exit codes: 0 done, 2 a bad argument or config (one line names it), 1 a run that
failed.
"""
from __future__ import annotations

import argparse
import importlib
import math
import sys
import time
from pathlib import Path

from .config import CENTRAL_FORMS, CONDITIONS, ConfigError, RunConfig, load_toml, parse_shape
from .agreement import SCHEMES
from .outputs import OutputError, result_line

# modules with a register(subparsers) function, one per group of subcommands
SUBCOMMAND_MODULES = ["agreeswarm.cli", "agreeswarm.launcher", "agreeswarm.experiments",
                      "agreeswarm.evaluate", "agreeswarm.render"]


class UsageError(Exception):
    """Bad input from the user: printed as one line, exit code 2."""


class OneLineParser(argparse.ArgumentParser):
    """argparse, but a usage error is one line that names the problem (exit code 2)."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see --help)\n")


def int_at_least(name: str, low: int, why: str = ""):
    """An argparse type: an integer >= low, or a one-line error naming the option."""
    def parse(text):
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be an integer, got {text!r}") from None
        if v < low:
            raise argparse.ArgumentTypeError(f"{name} must be at least {low}{why}, got {v}")
        return v
    return parse


def finite_float(name: str):
    """An argparse type: a finite number, or a one-line error naming the option."""
    def parse(text):
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number, got {text!r}") from None
        if not math.isfinite(v):
            raise argparse.ArgumentTypeError(f"{name} must be finite, got {text!r}")
        return v
    return parse


def add_run_options(p: argparse.ArgumentParser, episodes_default: int | None = None) -> None:
    """The options of a learning run, shared by ``swarm sim`` and ``swarm run``."""
    d = RunConfig()
    g = p.add_argument_group("robot and run")
    g.add_argument("--modules", type=int, help=f"number of modules N (default {d.modules})")
    g.add_argument("--shape", help="start rectangle WxH (default: 5x3 for 15, 5x4 for 20)")
    g.add_argument("--steps", type=int, help="episode length T (default: 50 for 15, 100 for 20)")
    g.add_argument("--episodes", type=int,
                   help=f"episodes to run (default {episodes_default or d.episodes})")
    g.add_argument("--condition", help=f"learning condition: {', '.join(CONDITIONS)} "
                                       f"(default {d.condition})")
    g.add_argument("--agreement", help=f"agreement scheme: {', '.join(SCHEMES)} "
                                       f"(default {d.agreement})")
    g.add_argument("--seed", type=int, help=f"run seed S (default {d.seed})")
    g = p.add_argument_group("learning rates (linear schedules, the paper's Sect. 4.2 by default)")
    for name, default in (("alpha-start", d.alpha_start), ("alpha-end", d.alpha_end),
                          ("beta-start", d.beta_start), ("beta-end", d.beta_end)):
        g.add_argument(f"--{name}", type=finite_float(f"--{name}"), help=f"(default {default})")
    for name, default in (("alpha-episodes", d.alpha_episodes),
                          ("beta-episodes", d.beta_episodes)):
        g.add_argument(f"--{name}", type=int, help=f"episodes to reach the end value "
                                                   f"(default {default})")
    g.add_argument("--alpha-scale", type=finite_float("--alpha-scale"),
                   help=f"factor on alpha for agree-all (default {d.alpha_scale:g}, as the paper)")
    g = p.add_argument_group("agreement and the central learner")
    g.add_argument("--agree-tol", type=finite_float("--agree-tol"),
                   help=f"stop when no reward changes by more than this (default {d.agree_tol:g})")
    g.add_argument("--agree-max-rounds", type=int,
                   help=f"round cap (default {d.agree_max_rounds})")
    g.add_argument("--central-form", choices=CENTRAL_FORMS,
                   help="centralized update with mean counts (default) or summed counts")
    g.add_argument("--shared-init", action="store_true", default=None,
                   help="every module starts from the one shared theta (stream [S, 2])")
    g = p.add_argument_group("files")
    g.add_argument("--config", metavar="FILE.toml",
                   help="settings in TOML (keys as the long options); flags override it")
    g.add_argument("--out", help="output folder (default runs/<condition>-s<seed>-<time>)")
    g.add_argument("--force", action="store_true", help="write into a non-empty --out")
    g.add_argument("--trace", action="store_true", help="also write trace.jsonl")
    g.add_argument("--quiet", action="store_true", help="no progress bar")


RUN_FIELDS = ("modules", "shape", "steps", "episodes", "condition", "agreement", "alpha_start",
              "alpha_end", "alpha_episodes", "beta_start", "beta_end", "beta_episodes",
              "alpha_scale", "agree_tol", "agree_max_rounds", "central_form", "shared_init",
              "seed")


def config_from_args(args: argparse.Namespace, episodes_default: int | None = None,
                     ignore_keys: tuple[str, ...] = ()) -> RunConfig:
    """Defaults, then the --config file, then the flags; resolved and checked."""
    settings: dict = {}
    if episodes_default is not None:
        settings["episodes"] = episodes_default
    if args.config:
        data = load_toml(args.config)
        settings.update({k: v for k, v in data.items() if k not in ignore_keys})
    for name in RUN_FIELDS:
        v = getattr(args, name, None)
        if v is not None:
            settings[name] = parse_shape(v) if name == "shape" else v
    return RunConfig.from_dict(settings, args.config or "options").resolved()


def default_out(cfg: RunConfig, kind: str = "") -> Path:
    return Path("runs") / f"{kind}{cfg.condition}-s{cfg.seed}-{time.strftime('%Y%m%d-%H%M%S')}"


def cmd_sim(args: argparse.Namespace) -> int:
    from .sim import simulate
    cfg = config_from_args(args)
    out = Path(args.out) if args.out else default_out(cfg)
    res = simulate(cfg, out, trace=args.trace, force=args.force, progress=not args.quiet)
    print(result_line(cfg.condition, res.summary, out))
    return 0


def register(sub) -> None:
    p = sub.add_parser("sim", help="run a whole learning run in one process (fast)",
                       description="Run the learners and the world inside one process. "
                                   "Writes config.json, summary.json, curve.csv, curve.png, "
                                   "policies.npz (and trace.jsonl with --trace) into --out.")
    add_run_options(p)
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
    parser = parser or build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except (ConfigError, OutputError, UsageError) as e:
        print(f"swarm {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"swarm {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    # `python -m agreeswarm.cli`: run the imported module's main, so that the errors the
    # subcommands raise (agreeswarm.cli.UsageError) are the ones caught there
    from agreeswarm.cli import main as _main
    sys.exit(_main())
