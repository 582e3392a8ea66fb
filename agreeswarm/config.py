"""Run configuration: every setting of a learning run, its defaults and its checks.

The same resolved ``RunConfig`` drives ``swarm sim`` (in one process) and
``swarm run`` (one process per module), and is written to ``config.json``.
"""
from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

from .agreement import SCHEMES

CONDITIONS = (
    "dgaps",
    "common-reward",
    "agree-reward-step",
    "agree-reward",
    "agree-all",
    "centralized",
)
# MODEL.md's table of conditions, for the world server and the module nodes
MEAN_REWARD = frozenset({"common-reward", "centralized"})  # the world hands out the true mean
AGREE_EACH_STEP = frozenset({"agree-reward-step"})  # two exchanges after every step
AGREE_AT_END = frozenset({"agree-reward", "agree-all"})  # rounds to convergence
AGREED_COUNTS = frozenset({"agree-all"})  # the counts are agreed too
CENTRAL_FORMS = ("mean", "sum")
# MODEL.md: the default shape and episode length follow N
DEFAULT_SETUPS = {15: ((5, 3), 50), 20: ((5, 4), 100)}


# upper bounds that keep a typo from becoming a crash deep inside a run
MAX_EPISODES = 10_000_000
MAX_ROUNDS = 2**31 - 1
MAX_STEPS = 100_000
MAX_MODULES = 10_000


class ConfigError(ValueError):
    """A setting that cannot be used; the message names it."""


@dataclass
class RunConfig:
    modules: int = 15
    shape: tuple[int, int] | None = None  # (W, H); from `modules` when None
    steps: int | None = None  # T; from `modules` when None
    episodes: int = 3000
    condition: str = "agree-all"
    agreement: str = "neighbour-average"
    # the paper's Sect. 4.2 schedules
    alpha_start: float = 0.01
    alpha_end: float = 0.001
    alpha_episodes: int = 7000
    beta_start: float = 1.0
    beta_end: float = 3.0
    beta_episodes: int = 7000
    alpha_scale: float = 10.0  # agree-all only, as the paper's Sect. 4.4
    agree_tol: float = 1e-6
    agree_max_rounds: int = 2000
    central_form: str = "mean"
    shared_init: bool = False  # every module starts from the shared stream's theta
    seed: int = 0

    def resolved(self) -> "RunConfig":
        """A copy with shape and T filled in and every setting checked."""
        c = dataclasses.replace(self)
        if not isinstance(c.modules, int) or c.modules < 1:
            raise ConfigError(f"--modules must be a positive integer, got {c.modules!r}")
        if c.shape is not None and len(c.shape) == 2 and c.shape[0] * c.shape[1] != c.modules:
            raise ConfigError(
                f"--modules {c.modules} does not match --shape {c.shape[0]}x{c.shape[1]}"
                f" ({c.shape[0] * c.shape[1]} cells)"
            )
        if c.shape is None or c.steps is None:
            if c.modules not in DEFAULT_SETUPS:
                missing = " and ".join(
                    n for n, v in (("--shape", c.shape), ("--steps", c.steps)) if v is None
                )
                raise ConfigError(
                    f"--modules {c.modules} has no default setup (only 15 and 20 do): give {missing}"
                )
            shape, steps = DEFAULT_SETUPS[c.modules]
            c.shape = tuple(c.shape) if c.shape is not None else shape
            c.steps = c.steps if c.steps is not None else steps
        c.shape = tuple(int(v) for v in c.shape)
        if len(c.shape) != 2 or min(c.shape) < 1:
            raise ConfigError(f"--shape must be WxH with W, H >= 1, got {c.shape!r}")
        if c.shape[0] * c.shape[1] != c.modules:
            raise ConfigError(
                f"--modules {c.modules} does not match --shape {c.shape[0]}x{c.shape[1]}"
                f" ({c.shape[0] * c.shape[1]} cells)"
            )
        if c.steps < 1:
            raise ConfigError(f"--steps (T) must be at least 1, got {c.steps}")
        if c.episodes < 1:
            raise ConfigError(f"--episodes must be at least 1, got {c.episodes}")
        if c.condition not in CONDITIONS:
            raise ConfigError(
                f"unknown condition {c.condition!r}; choose one of {', '.join(CONDITIONS)}"
            )
        if c.agreement not in SCHEMES:
            raise ConfigError(
                f"unknown agreement {c.agreement!r}; choose one of {', '.join(SCHEMES)}"
            )
        if c.central_form not in CENTRAL_FORMS:
            raise ConfigError(f"--central-form must be mean or sum, got {c.central_form!r}")
        if not c.agree_tol >= 0:
            raise ConfigError(f"--agree-tol must be >= 0, got {c.agree_tol}")
        if c.agree_max_rounds < 1:
            raise ConfigError(f"--agree-max-rounds must be at least 1, got {c.agree_max_rounds}")
        for name in ("alpha_episodes", "beta_episodes"):
            if getattr(c, name) < 0:
                raise ConfigError(f"--{name.replace('_', '-')} must be >= 0")
        for name in ("alpha_start", "alpha_end", "beta_start", "beta_end", "alpha_scale",
                     "agree_tol"):
            if not math.isfinite(getattr(c, name)):
                raise ConfigError(f"--{name.replace('_', '-')} must be a finite number, "
                                  f"got {getattr(c, name)}")
        if not (c.beta_start > 0 and c.beta_end > 0):
            raise ConfigError("--beta-start and --beta-end must be positive")
        if c.seed < 0:
            raise ConfigError(f"--seed must be >= 0 (numpy seeds are non-negative), got {c.seed}")
        for name, cap in (("episodes", MAX_EPISODES), ("agree_max_rounds", MAX_ROUNDS),
                          ("steps", MAX_STEPS), ("modules", MAX_MODULES)):
            if getattr(c, name) > cap:
                raise ConfigError(f"--{name.replace('_', '-')} must be at most {cap:,}, "
                                  f"got {getattr(c, name):,}")
        return c

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        if d["shape"] is not None:
            d["shape"] = list(d["shape"])
        return d

    @classmethod
    def from_dict(cls, d: dict, source: str = "config") -> "RunConfig":
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ConfigError(f"{source}: unknown setting(s) {', '.join(unknown)}")
        d = dict(d)
        if isinstance(d.get("shape"), str):
            d["shape"] = parse_shape(d["shape"])
        if d.get("shape") is not None:
            sh = d["shape"]
            if (not isinstance(sh, (list, tuple)) or len(sh) != 2
                    or not all(isinstance(v, int) and not isinstance(v, bool) for v in sh)):
                raise ConfigError(f"{source}: setting shape must be \"WxH\" or [W, H], got {sh!r}")
            d["shape"] = tuple(sh)
        for f in dataclasses.fields(cls):
            if f.name in d and d[f.name] is not None and f.name != "shape":
                want = {"int": int, "float": float, "str": str, "bool": bool}.get(
                    str(f.type).split(" ")[0].replace("'", "")
                )
                v = d[f.name]
                if want is float and isinstance(v, int) and not isinstance(v, bool):
                    d[f.name] = float(v)
                elif want is not None and (not isinstance(v, want)
                                           or (want is not bool and isinstance(v, bool))):
                    raise ConfigError(
                        f"{source}: setting {f.name} must be {want.__name__}, got {v!r}"
                    )
        return cls(**d)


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
