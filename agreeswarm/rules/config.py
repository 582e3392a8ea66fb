"""Run configuration: every setting of a learning run, its default, its help and its checks.

The same resolved ``RunConfig`` drives ``swarm sim`` (in one process) and
``swarm run`` (one process per module), and is written to ``config.json``. Each
field carries its command-line help in its metadata, and the options of
``swarm sim``, ``swarm run`` and ``swarm world`` are generated from the fields
(``cli/options.py``'s ``add_run_options``), so a new setting is one new field here.
"""
from __future__ import annotations

import dataclasses
import functools
import math
import tomllib
import types
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from . import conditions, schemes

if TYPE_CHECKING:
    from .state import Physics

CENTRAL_FORMS = ("mean", "sum")
# average-theta's weights: Metropolis-Hastings (symmetric, doubly stochastic: the mean of
# theta over the robot is kept), or the plain mean over the closed neighbourhood
THETA_WEIGHTS = ("metropolis", "mean")
DEFAULT_SCHEME = "flood"  # exact agreement in a few rounds
STEP_SCHEME = "neighbour-average"  # a flood has no rounds to stop after each step
# MODEL.md: the default shape and episode length follow N
DEFAULT_SETUPS = {15: ((5, 3), 50), 20: ((5, 4), 100)}

# upper bounds that keep a typo from becoming a crash deep inside a run
MAX_EPISODES = 10_000_000
MAX_ROUNDS = 2**31 - 1
MAX_STEPS = 100_000
MAX_MODULES = 10_000

ROBOT, RATES, AGREEMENT, WORLD = ("robot and run", "learning rates (linear schedules)",
                                  "agreement and the central learner",
                                  "the world's open choices (MODEL.md)")
ARBITRATIONS = ("sequential", "simultaneous", "simultaneous-greedy")
CORNERS = ("confirmed", "true")
CONNECTIVITIES = ("4", "8", "tether")


class ConfigError(ValueError):
    """A setting that cannot be used; the message names it."""


def setting(default, help: str, group: str = ROBOT, metavar: str | None = None,
            choices=None):
    """A RunConfig field with its command-line help (``choices``: a callable naming the
    allowed values, read when the options are built)."""
    return dataclasses.field(default=default, metadata={
        "help": help, "group": group, "metavar": metavar, "choices": choices})


@dataclass
class RunConfig:
    modules: int = setting(15, "number of modules N", metavar="N")
    shape: tuple[int, int] | None = setting(
        None, "start rectangle WxH (default: 5x3 for 15 modules, 5x4 for 20)", metavar="WxH")
    steps: int | None = setting(None, "episode length T (default: 50 for 15 modules, 100 "
                                      "for 20)", metavar="T")
    episodes: int = setting(2000, "episodes to run", metavar="E")
    condition: str = setting("agree-all", "learning condition", metavar="NAME",
                             choices=conditions.names)
    agreement: str | None = setting(
        None, "agreement scheme (default flood; neighbour-average for a condition that "
              "exchanges after every step)", metavar="NAME", choices=schemes.names)
    seed: int = setting(0, "run seed S: it names every random stream", metavar="S")
    # the paper's Fig. 4a setup as MODEL.md reads it: a gait in a couple of thousand
    # episodes (the Sect. 4.2 schedules are 0.01 -> 0.001 and 1 -> 3 over 7,000, scale 10)
    alpha_start: float = setting(0.1, "learning rate of episode 0 (Fig. 4 uses 0.2 for 20 "
                                          "modules)", RATES, "A")
    alpha_end: float = setting(0.01, "learning rate from --alpha-episodes on", RATES, "A")
    alpha_episodes: int = setting(1500, "episodes to reach --alpha-end", RATES, "K")
    beta_start: float = setting(1.0, "inverse temperature of episode 0", RATES, "B")
    beta_end: float = setting(3.0, "inverse temperature from --beta-episodes on", RATES, "B")
    beta_episodes: int = setting(1500, "episodes to reach --beta-end", RATES, "K")
    alpha_scale: float = setting(1.0, "factor on alpha for the conditions that scale it "
                                      "(agree-all; the paper's Sect. 4.4 used 10)", RATES, "X")
    agree_tol: float = setting(1e-6, "rounds stop when no reward changes by more than this",
                               AGREEMENT, "TOL")
    agree_max_rounds: int = setting(2000, "round cap of agreement to convergence", AGREEMENT,
                                    "R")
    central_form: str = setting("mean", "centralized update with the mean counts or the "
                                        "summed counts", AGREEMENT, "FORM",
                                choices=lambda: CENTRAL_FORMS)
    theta_weights: str = setting(
        "metropolis", "average-theta's weights: Metropolis-Hastings, 1 / (1 + max(n_i, n_j)) "
        "for each neighbour j and the rest for itself (they keep the mean of theta), or the "
        "plain mean over itself and its neighbours", AGREEMENT, "W",
        choices=lambda: THETA_WEIGHTS)
    shared_init: bool = setting(False, "every module starts from the one shared theta "
                                       "(stream [S, 2])", AGREEMENT)
    init_scale: float = setting(0.01, "the initial theta is uniform on [0, X)", RATES, "X")
    arbitration: str = setting(
        "sequential", "how a step's moves are applied: one at a time in a random order, "
        "each checked at its turn; all at once against the step's start; or at once, then "
        "kept one by one while the robot stays valid", WORLD, "RULE",
        choices=lambda: ARBITRATIONS)
    wall_support: bool = setting(False, "the wall holds a module that slides along it",
                                 WORLD)
    corners: str = setting("confirmed", "corner cells seen only when a face neighbour "
                                        "confirms them, or as they are", WORLD, "SEEN",
                           choices=lambda: CORNERS)
    connectivity: str = setting("4", "the robot stays connected through faces, through "
                                     "faces and corners (agreement neighbours too), or only "
                                     "tethered to the wall", WORLD, "KIND",
                                choices=lambda: CONNECTIVITIES)

    def resolved(self) -> "RunConfig":
        """A copy with shape, T and the scheme filled in and every setting checked."""
        c = dataclasses.replace(self)
        _check_types(c)
        _fill_setup(c)
        _check_numbers(c)
        try:
            cond = conditions.condition(c.condition)
            if c.agreement is None:
                c.agreement = STEP_SCHEME if cond.step_exchanges else DEFAULT_SCHEME
            sch = schemes.scheme(c.agreement)
        except ValueError as e:
            raise ConfigError(str(e)) from None
        check_dispatch(cond, sch)
        if cond.step_exchanges and not sch.fam.in_steps:
            raise ConfigError(f"--condition {c.condition} exchanges after every step, which "
                              f"--agreement {c.agreement} cannot do (a {sch.family} has no "
                              f"rounds to stop after); use neighbour-average or pairwise")
        for name, allowed in (("central_form", CENTRAL_FORMS), ("arbitration", ARBITRATIONS),
                              ("corners", CORNERS), ("connectivity", CONNECTIVITIES),
                              ("theta_weights", THETA_WEIGHTS)):
            if getattr(c, name) not in allowed:
                raise ConfigError(f"{flag(name)} must be one of {', '.join(allowed)}, got "
                                  f"{getattr(c, name)!r}")
        if c.connectivity == "tether" and (cond.agrees_at_end or cond.step_exchanges):
            raise ConfigError(f"--connectivity tether may split the robot, and --condition "
                              f"{c.condition} agrees with neighbours, which a split robot "
                              f"cannot: use --connectivity 4 or 8, or a condition that does "
                              f"not agree (dgaps, common-reward, centralized)")
        return c

    def physics(self) -> Physics:
        """The world's choices as the compiled rules read them."""
        from .state import Physics  # the compiled code's: a run's, not a parser's
        return Physics(arbitration=ARBITRATIONS.index(self.arbitration),
                       wall_support=bool(self.wall_support),
                       true_corners=self.corners == "true",
                       connectivity={"4": 4, "8": 8, "tether": 0}[self.connectivity])

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        if d["shape"] is not None:
            d["shape"] = list(d["shape"])
        return d

    @classmethod
    def from_dict(cls, d: dict, source: str = "config") -> "RunConfig":
        """Settings from a mapping (TOML, JSON, the world's reply), each checked for type."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ConfigError(f"{source}: unknown setting(s) {', '.join(unknown)}")
        d = dict(d)
        if isinstance(d.get("shape"), str):
            d["shape"] = parse_shape(d["shape"])
        if isinstance(d.get("shape"), list):
            d["shape"] = tuple(d["shape"])
        for name, want in field_types().items():
            if name in d and d[name] is not None:
                d[name] = _coerce(name, d[name], want, source)
        return cls(**d)


@functools.cache
def field_types() -> dict[str, type]:
    """Each setting's base type (int, float, str, bool or tuple), Optional removed."""
    out = {}
    for name, t in typing.get_type_hints(RunConfig).items():
        if typing.get_origin(t) in (typing.Union, types.UnionType):
            t = next(a for a in typing.get_args(t) if a is not type(None))
        out[name] = typing.get_origin(t) or t
    return out


def _coerce(name: str, v, want: type, source: str):
    if want is tuple:
        if (not isinstance(v, tuple) or len(v) != 2
                or not all(isinstance(x, int) and not isinstance(x, bool) for x in v)):
            raise ConfigError(f"{source}: setting {name} must be \"WxH\" or [W, H], got {v!r}")
        return v
    if want is float and isinstance(v, int) and not isinstance(v, bool):
        return float(v)
    if not isinstance(v, want) or (want is not bool and isinstance(v, bool)):
        raise ConfigError(f"{source}: setting {name} must be {want.__name__}, got {v!r}")
    return v


def _fill_setup(c: RunConfig) -> None:
    """The shape and T: given, or MODEL.md's default setup for N."""
    if c.modules < 1:
        raise ConfigError(f"--modules must be a positive integer, got {c.modules!r}")
    if c.shape is not None and len(c.shape) == 2 and c.shape[0] * c.shape[1] != c.modules:
        raise ConfigError(f"--modules {c.modules} does not match --shape "
                          f"{c.shape[0]}x{c.shape[1]} ({c.shape[0] * c.shape[1]} cells)")
    if c.shape is None or c.steps is None:
        if c.modules not in DEFAULT_SETUPS:
            missing = " and ".join(
                n for n, v in (("--shape", c.shape), ("--steps", c.steps)) if v is None)
            raise ConfigError(f"--modules {c.modules} has no default setup (only 15 and "
                              f"20 do): give {missing}")
        shape, steps = DEFAULT_SETUPS[c.modules]
        c.shape = tuple(c.shape) if c.shape is not None else shape
        c.steps = c.steps if c.steps is not None else steps
    c.shape = tuple(int(v) for v in c.shape)
    if len(c.shape) != 2 or min(c.shape) < 1:
        raise ConfigError(f"--shape must be WxH with W, H >= 1, got {c.shape!r}")


def _check_numbers(c: RunConfig) -> None:
    """Counts, rates and bounds: each in its range, naming the flag."""
    for name, low, what in (("steps", 1, "--steps (T)"), ("episodes", 1, "--episodes"),
                            ("agree_max_rounds", 1, "--agree-max-rounds"),
                            ("alpha_episodes", 0, "--alpha-episodes"),
                            ("beta_episodes", 0, "--beta-episodes"),
                            ("seed", 0, "--seed (numpy seeds are non-negative)")):
        if getattr(c, name) < low:
            raise ConfigError(f"{what} must be at least {low}, got {getattr(c, name)}")
    if not (math.isfinite(c.init_scale) and c.init_scale >= 0):
        raise ConfigError(f"--init-scale must be a finite number >= 0, got {c.init_scale}")
    for name in ("alpha_start", "alpha_end", "beta_start", "beta_end", "alpha_scale",
                 "agree_tol"):
        if not math.isfinite(getattr(c, name)):
            raise ConfigError(f"{flag(name)} must be a finite number, "
                              f"got {getattr(c, name)}")
    if not c.agree_tol >= 0:
        raise ConfigError(f"--agree-tol must be >= 0, got {c.agree_tol}")
    if not (c.beta_start > 0 and c.beta_end > 0):
        raise ConfigError("--beta-start and --beta-end must be positive")
    for name, cap in (("episodes", MAX_EPISODES), ("agree_max_rounds", MAX_ROUNDS),
                      ("steps", MAX_STEPS), ("modules", MAX_MODULES)):
        if getattr(c, name) > cap:
            raise ConfigError(f"{flag(name)} must be at most {cap:,}, "
                              f"got {getattr(c, name):,}")


def flag(name: str) -> str:
    """The command-line option of setting ``name`` (of RunConfig, SwarmSettings or a
    launch record): ``agree_tol`` is ``--agree-tol``."""
    return "--" + name.replace("_", "-")


def check_dispatch(cond, sch) -> None:
    """Refuse, before anything runs, a condition or scheme whose reward, counts or
    agreement family has no code in the engine or in a module: the engine names the
    kinds it compiles in ``state.HANDLES``, a module in ``inputs.py``, and a family's
    record names its code in both (schemes.FAMILIES)."""
    from . import inputs
    from .state import HANDLES as engine
    fam = sch.fam
    for where, reward, counts, family in (
            ("the engine (agreeswarm/engine/engine.py)", engine["reward"], engine["counts"],
             fam.engine is not None),
            ("the module node (agreeswarm/rules/inputs.py)", inputs.REWARD, inputs.COUNTS,
             fam.exchange is not None)):
        for what, kind, whose, handled in (
                ("reward", cond.reward, f"condition {cond.name!r}", reward),
                ("counts", cond.counts, f"condition {cond.name!r}", counts),
                ("family", sch.family, f"agreement {sch.name!r}",
                 (sch.family,) if family else ())):
            if kind not in handled:
                which = f" (it handles {', '.join(handled)})" if what != "family" else ""
                raise ConfigError(f"{whose}: {what} {kind!r} has no code in {where}{which}")


def _check_types(c: RunConfig) -> None:
    for name, want in field_types().items():
        v = getattr(c, name)
        if v is not None:
            _coerce(name, tuple(v) if want is tuple and isinstance(v, list) else v, want,
                    "options")


def parse_shape(text: str) -> tuple[int, int]:
    try:
        w, h = text.lower().split("x")
        return int(w), int(h)
    except ValueError:
        raise ConfigError(f"--shape must look like 5x3, got {text!r}") from None


def load_toml(path: str | Path) -> dict:
    """Settings from a TOML file, keys as in RunConfig (dashes or underscores)."""
    try:
        with open(path, "rb") as f:
            data = tomllib.load(f)
    except OSError as e:
        raise ConfigError(f"cannot read config {path}: {e.strerror}") from None
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"config {path} is not valid TOML: {e}") from None
    return {k.replace("-", "_"): v for k, v in data.items()}
