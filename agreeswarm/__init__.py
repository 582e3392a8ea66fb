"""agreeswarm: distributed GAPS with agreement for lattice modular robots.

The Python API, for notebooks::

    from agreeswarm import RunConfig, simulate, load_run
    run = simulate(RunConfig(condition="agree-all", episodes=2000, seed=1))
    run.curve["com_displacement"], run.theta, run.summary
"""
from .version import __version__

# the face's names, each imported when first asked for: a process that needs only a layer
# (a router, zenoh-cli's decoder, the command line's parser) does not load Numba and the
# engine to start (PEP 562)
_FACE = {"ConfigError": ".rules.config", "RunConfig": ".rules.config",
         "RunResult": ".engine.sim", "load_run": ".engine.sim", "simulate": ".engine.sim"}

__all__ = ["CONDITIONS", "ConfigError", "RunConfig", "RunResult", "load_run", "simulate",
           "__version__"]


def __getattr__(name: str):
    import importlib
    if name == "CONDITIONS":  # the built-in conditions (conditions.names() adds plugins')
        return importlib.import_module(".rules.conditions", __name__).BUILTIN
    if name in _FACE:
        return getattr(importlib.import_module(_FACE[name], __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
