"""agreeswarm: distributed GAPS with agreement for lattice modular robots.

The Python API, for notebooks::

    from agreeswarm import RunConfig, simulate, load_run
    run = simulate(RunConfig(condition="agree-all", episodes=2000, seed=1))
    run.curve["com_displacement"], run.theta, run.summary
"""
from .version import __version__
from .rules.conditions import TABLE as _TABLE  # noqa: E402
from .rules.config import ConfigError, RunConfig  # noqa: E402
from .engine.sim import RunResult, load_run, simulate  # noqa: E402

CONDITIONS = tuple(_TABLE)  # the paper's conditions (conditions.names() adds plugins')

__all__ = ["CONDITIONS", "ConfigError", "RunConfig", "RunResult", "load_run", "simulate",
           "__version__"]
