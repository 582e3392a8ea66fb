"""The options of a learning run, which ``swarm sim``, ``swarm run`` and ``swarm world``
share (one per RunConfig field, as the swarm's are in ``swarm_settings.py``, and the run's
files); ``from_args``, which reads a command's parsed flags once into its launch record
(``swarm/launch_record.py``): no function below the CLI takes a Namespace; and ``swarm
sim``, the whole run in one process."""
from __future__ import annotations

import argparse
import dataclasses
import signal
import sys
import time
from pathlib import Path

from .. import exits
from ..args import finite_float, int_at_least, int_value
from ..exits import UsageError
from ..files.outputs import result_line
from ..files.run_files import Files
from ..rules.config import RunConfig, field_types, flag, load_toml, parse_shape
from ..swarm.launch_record import PROCESS, RUNS, SWARM, Launch, Process, View, names
from ..swarm.swarm_settings import LAUNCH_KEYS, SwarmSettings, settings, user_config_readable


# --- from the command line ----------------------------------------------------------------

def from_args(args: argparse.Namespace, command: str) -> Launch:
    """``command``'s launch from its parsed flags (and the --config file's keys): the one
    place a Namespace is read."""
    given = vars(args)
    swarm = settings(given, command, given.get("config")) if command in SWARM else None
    if command == "run" and swarm.hosts:  # before the run's settings: one cannot run here
        from ..swarm.netbed import check_machine
        check_machine()
    run, files = _run(args) if command in RUNS else (None, None)
    process = _process(given, command, swarm) if command in SWARM else None
    view = View(args.watch, args.web, args.open) if command == "run" else None
    if view and view.web is not None:
        if view.watch:
            raise UsageError("give --watch (the terminal's view) or --web (a browser's), "
                             "not both")
        rerun_ready("--web")
    return Launch(command, swarm, process, run, files, view)


def _run(args) -> tuple[RunConfig, Files]:
    if args.resume:
        cfg, out = resume_config(args)
    else:
        cfg = config_from_args(args)
        out = Path(args.out) if args.out else default_out(cfg)
    return cfg, Files(out, args.force, args.trace, args.quiet, tensorboard_from(args),
                      rerun_from(args), bool(args.resume), getattr(args, "prepared", False))


def _process(given: dict, command: str, s: SwarmSettings) -> Process:
    p = Process(**{n: given[n] for n in PROCESS[command] if given.get(n) is not None})
    paths = {n: Path(getattr(p, n)) for n in ("zenoh_config", "credentials", "state")
             if getattr(p, n) is not None}
    if command == "module" and p.state is None:
        paths["state"] = Path("swarm-state") / s.name / f"module-{p.id}"
    what = {"module": "a module id", "router": "a host router's number"}
    if p.id is not None and p.id < 0:
        raise UsageError(f"--id must be {what[command]} >= 0, got {p.id}")
    if p.modules is not None and p.modules < 0:
        raise UsageError(f"--modules must be a whole number >= 0, got {p.modules}")
    user_config_readable(str(p.zenoh_config) if p.zenoh_config else None)
    return dataclasses.replace(p, **paths)


# --- the run options ----------------------------------------------------------------------

def _option_type(name: str, base: type):
    if base is int:
        return int_value(flag(name))
    if base is float:
        return finite_float(flag(name))
    return None  # str, and the shape (parsed by config)


def add_run_options(p: argparse.ArgumentParser, episodes_default: int | None = None) -> None:
    """The options of a learning run, one per RunConfig field (its metadata holds the
    help), shared by ``swarm sim``, ``swarm run`` and ``swarm world``."""
    groups: dict[str, argparse._ArgumentGroup] = {}
    types = field_types()
    for f in dataclasses.fields(RunConfig):
        meta = f.metadata
        g = groups.get(meta["group"]) or groups.setdefault(
            meta["group"], p.add_argument_group(meta["group"]))
        default = episodes_default if (f.name == "episodes" and episodes_default) else f.default
        help_ = meta["help"]
        if meta["choices"] is not None:
            help_ += f": {', '.join(meta['choices']())}"
        if types[f.name] is bool:
            g.add_argument(flag(f.name), action="store_true", default=None, help=help_)
            continue
        if default is not None:
            help_ += f" (default {default:g})" if isinstance(default, float) else \
                f" (default {default})"
        g.add_argument(flag(f.name), type=_option_type(f.name, types[f.name]),
                       metavar=meta["metavar"], help=help_)
    g = p.add_argument_group("files")
    g.add_argument("--config", metavar="FILE.toml",
                   help="settings in TOML (keys as the long options); flags override it")
    g.add_argument("--out", help="output folder (default runs/<condition>-s<seed>-<time>)")
    g.add_argument("--force", action="store_true", help="write into a non-empty --out")
    g.add_argument("--trace", action="store_true", help="also write trace.jsonl")
    add_tensorboard_option(g)
    add_rerun_option(g)
    g.add_argument("--quiet", action="store_true", help="no progress bar")
    g.add_argument("--resume", metavar="DIR",
                   help="go on with the run in DIR from its last checkpoint (its settings; "
                        "only --episodes may change, to extend it)")


def add_tensorboard_option(g) -> None:
    from ..files.run_files import IMAGE_EVERY
    g.add_argument("--tensorboard", type=int_at_least("--tensorboard", 0), nargs="?",
                   const=IMAGE_EVERY, metavar="K",
                   help=f"also write TensorBoard event files into the run folder: each "
                        f"episode's curve.csv row as scalars, and the end configuration as an "
                        f"image every K episodes (default {IMAGE_EVERY}; 0: none). Needs "
                        f"pip install 'agreeswarm[tb]'")


def tensorboard_from(args) -> int | None:
    """--tensorboard's K, or None without it; a UsageError when tensorboardX is missing."""
    k = getattr(args, "tensorboard", None)
    if k is not None:
        from ..files.tblog import TensorBoardError, require
        try:
            require()
        except TensorBoardError as e:
            raise UsageError(str(e)) from None
    return k


def add_rerun_option(g) -> None:
    from ..files.run_files import LATTICE_EVERY, RERUN_NAME as NAME
    g.add_argument("--rerun", type=int_at_least("--rerun", 0), nargs="?", const=LATTICE_EVERY,
                   metavar="K",
                   help=f"also write a Rerun recording, {NAME} in the run folder: every column "
                        f"of curve.csv per episode, and the lattice step by step in episode 0 "
                        f"and every K-th (default {LATTICE_EVERY}; 0: none); open it with "
                        f"rerun OUT/{NAME}. Needs pip install 'agreeswarm[viewer]'")


def rerun_from(args, option: str = "--rerun") -> int | None:
    """--rerun's K, or None without it; a UsageError when rerun-sdk is missing."""
    k = getattr(args, "rerun", None)
    if k is not None:
        rerun_ready(option)
    return k


def rerun_ready(option: str) -> None:
    """rerun-sdk is there (the viewer extra), or a UsageError naming ``option``."""
    from ..files.rerunlog import RerunError, require
    try:
        require(option)
    except RerunError as e:
        raise UsageError(str(e)) from None


def config_from_args(args: argparse.Namespace, episodes_default: int | None = None,
                     ignore_keys: tuple[str, ...] = LAUNCH_KEYS,
                     base: dict | None = None) -> RunConfig:
    """Defaults (or ``base``, a resumed run's settings), then the --config file (but its
    launch keys), then the flags; resolved and checked."""
    settings_: dict = dict(base or {})
    if episodes_default is not None and base is None:
        settings_["episodes"] = episodes_default
    if args.config:
        data = load_toml(args.config)
        settings_.update({k: v for k, v in data.items() if k not in ignore_keys})
    for name in names(RunConfig):
        v = getattr(args, name, None)
        if v is not None:
            settings_[name] = parse_shape(v) if name == "shape" else v
    return RunConfig.from_dict(settings_, args.config or "options").resolved()


def default_out(cfg: RunConfig) -> Path:
    return Path("runs") / f"{cfg.condition}-s{cfg.seed}-{time.strftime('%Y%m%d-%H%M%S')}"


def resume_config(args, episodes_default: int | None = None,
                  ignore_keys: tuple[str, ...] = LAUNCH_KEYS) -> tuple[RunConfig, Path]:
    """For --resume DIR: the run's own settings, with only what the flags change."""
    from ..files.resume import saved_config
    if args.out or args.force:
        raise UsageError("--resume goes on in its own folder: give no --out and no --force")
    out = Path(args.resume)
    if not out.is_dir():
        raise UsageError(f"--resume {out} is not a folder")
    return config_from_args(args, episodes_default, ignore_keys, base=saved_config(out)), out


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
        exits.restore_signals(self.old)


def cmd_sim(args: argparse.Namespace) -> int:
    launch = from_args(args, "sim")  # a bad argument is told before Numba loads
    from ..engine.sim import simulate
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
    from ..files.checkpoint import SIM_EVERY as CHECKPOINT_EVERY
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
