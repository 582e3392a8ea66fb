"""The launch record: everything a command of the swarm was told, read once from its command
line (``cli/options.py``'s ``from_args``), handed down whole, and written back as a child's
command line (``to_argv``): ``swarm run`` starts its world, its modules and its hosts'
routers so.

A ``Launch`` holds the run's settings (``RunConfig``), the swarm's (``SwarmSettings``),
the run's files (``files/run_files.py``'s ``Files``: the world server takes them, so they
lie below it), this process's place in the swarm (``Process``) and, for ``swarm run``,
its views (``View``). Pure records: no I/O.
"""
from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass
from pathlib import Path

from ..files.run_files import Files
from ..rules.config import RunConfig, flag
from .swarm_settings import SwarmSettings, only, taken_by

RUNS = ("sim", "run", "world")  # the commands that take the run options
SWARM = ("run", "world", "module", "router")  # and those of a swarm's process


@dataclass(frozen=True)
class Process:
    """This process's place in the swarm; ``parent``: swarm run's pid (or its zygote's),
    for its children; ``cause``: how a restarted module's process before it died."""
    log_level: str = "info"
    zenoh_config: Path | None = None
    credentials: Path | None = None
    parent: int | None = None
    id: int | None = None  # a module's, or a host router's
    state: Path | None = None  # a module's state folder
    cause: str | None = None
    modules: int | None = None  # a host router's modules


# each command's Process fields (its flags)
PROCESS = {"run": ("log_level", "zenoh_config", "parent"),
           "world": ("log_level", "zenoh_config", "parent", "credentials"),
           "module": ("log_level", "zenoh_config", "parent", "credentials", "id", "state",
                      "cause"),
           "router": ("log_level", "zenoh_config", "parent", "credentials", "id", "modules")}


@dataclass(frozen=True)
class View:
    """How ``swarm run`` shows the run: --watch, --web PORT; --open: an open bus."""
    watch: bool = False
    web: int | None = None
    open: bool = False


@dataclass(frozen=True)
class Launch:
    """One command's whole launch: what it was told, resolved and checked."""
    command: str
    swarm: SwarmSettings | None = None
    process: Process | None = None
    run: RunConfig | None = None
    files: Files | None = None
    view: View | None = None

    def child(self, parent: int, cause: str | None = None) -> "Launch":
        """This launch as a child of ``parent`` (swarm run's, or its zygote's), restarted
        after ``cause`` if given."""
        return dataclasses.replace(self, process=dataclasses.replace(
            self.process, parent=parent, cause=cause))


# --- swarm run's children ------------------------------------------------------------------

def world_launch(launch: Launch, listen: str, credentials: Path | None) -> Launch:
    """The world's launch under swarm run's ``launch``: its router at ``listen``, the
    run's folder made ready (or resumed), its progress bar unless a view shows it."""
    f, p = launch.files, launch.process
    return Launch("world", only(launch.swarm, "world", listen=listen),
                  Process(p.log_level, p.zenoh_config, credentials, os.getpid()),
                  launch.run, dataclasses.replace(f, force=False, prepared=not f.resume,
                                                  quiet=f.quiet or launch.view.watch))


def module_launch(launch: Launch, i: int, connect: str, mode: str,
                  credentials: Path | None) -> Launch:
    """Module i's launch under swarm run's ``launch``: it joins ``connect`` as ``mode``,
    its state in the run's folder (its parent is set as it starts: ``Launch.child``)."""
    p = launch.process
    return Launch("module", only(launch.swarm, "module", connect=connect, mode=mode),
                  Process(p.log_level, p.zenoh_config, credentials,
                          id=i, state=launch.files.out / "modules" / str(i)))


# --- back to a command line ---------------------------------------------------------------

def to_argv(launch: Launch) -> list[str]:
    """The arguments of ``swarm <launch.command>`` that ``from_args`` reads back as
    ``launch``."""
    c, argv = launch.command, []
    if launch.run is not None:
        argv += run_flags(launch.run)
    if launch.files is not None:
        f = launch.files
        argv += ["--resume" if f.resume else "--out", str(f.out)]
        argv += _flags(f, [n for n in names(Files) if n not in ("out", "resume")])
    if launch.swarm is not None:
        argv += _flags(launch.swarm, taken_by(c))
    if launch.process is not None:
        argv += _flags(launch.process, PROCESS[c])
    if launch.view is not None:
        argv += _flags(launch.view, names(View))
    return argv


def names(cls) -> list[str]:
    """A record's field names, in order."""
    return [f.name for f in dataclasses.fields(cls)]


def _flags(record, which) -> list[str]:
    """The fields ``which`` of ``record`` as flags: a true bool alone, a value after its
    flag, a false bool or None left out."""
    out = []
    for name in which:
        v = getattr(record, name)
        if v is True:
            out.append(flag(name))
        elif v is not None and v is not False:
            out += [flag(name), _text(v)]
    return out


def _text(v) -> str:
    if isinstance(v, tuple):
        return f"{v[0]}x{v[1]}"
    return repr(v) if isinstance(v, float) else str(v)


def run_flags(cfg: RunConfig) -> list[str]:
    """The resolved settings as the flags that ``add_run_options`` reads back."""
    return _flags(cfg, names(RunConfig))
