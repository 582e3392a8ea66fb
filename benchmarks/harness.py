"""What every benchmark shares: the loop's time, builds, turns, the printer of median
[min, max], and a swarm started and read.

This machine's speed drifts (about 3x within an hour), so a benchmark measures its arms
in turns, each turn starting with the next arm, and gives every figure as the median and
range over the turns, with a 20-million-iteration Python loop's time before and after.

- ``python_loop_s``: the loop's time.
- ``Build``, ``build``: a build of agreeswarm to measure (an interpreter, a checkout, or
  a commit checked out in a worktree with a venv of its own, made on request).
- ``turns``, ``rotated``: the order of the arms in each turn.
- ``Report``: the loop's time at the start; each turn's figures; at the end, the loop's
  time again and every figure's median [min, max].
- ``Swarm``: a `swarm run` in a process group of its own, and its summary.json.
- ``start``, ``stop``, ``free_port``: processes by their group's id; a port of 127.0.0.1.
- ``children_cpu_s``: the CPU-seconds of every process this one has reaped, and of
  theirs (``Swarm.summary`` adds a run's as ``cpu_s``).
"""
from __future__ import annotations

import argparse
import atexit
import itertools
import json
import os
import resource
import shutil
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple, TypeVar

from agreeswarm.files.progress import LOOP, python_loop_s  # noqa: F401 (harness.python_loop_s)

ROOT = Path(__file__).resolve().parent.parent
A = TypeVar("A")


# -- processes ------------------------------------------------------------------------

def free_port() -> int:
    """A TCP port of 127.0.0.1 that is free just now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start(argv: Sequence[str], **kw) -> subprocess.Popen:
    """A process in a session (and group) of its own, ended by ``stop``."""
    kw.setdefault("stdin", subprocess.DEVNULL)
    return subprocess.Popen(list(argv), start_new_session=True, **kw)


def stop(*procs: subprocess.Popen | None) -> None:
    """Kill each process's group by its id (what it started goes too), and reap it."""
    for p in procs:
        if p is None:
            continue
        try:
            os.killpg(p.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        p.wait()


class Thread(NamedTuple):
    """One thread as /proc tells it: its name, its context switches so far (voluntary,
    involuntary) and the nanoseconds it has run (schedstat: exact, where utime and stime
    are sampled at the clock's ticks)."""
    name: str
    voluntary: int
    involuntary: int
    ran_ns: int


def threads(pid: int) -> dict[int, Thread]:
    """Every thread of process ``pid`` now, by its id ({} once the process is gone)."""
    out = {}
    try:
        tids = os.listdir(f"/proc/{pid}/task")
    except OSError:
        return out
    for t in tids:
        base = f"/proc/{pid}/task/{t}"
        try:
            status = Path(f"{base}/status").read_text()
            name = Path(f"{base}/comm").read_text().strip()
            ran = int(Path(f"{base}/schedstat").read_text().split()[0])
        except OSError:
            continue  # it ended meanwhile
        vol = int(status.split("\nvoluntary_ctxt_switches:")[1].split()[0])
        invol = int(status.split("nonvoluntary_ctxt_switches:")[1].split()[0])
        out[int(t)] = Thread(name, vol, invol, ran)
    return out


def children_cpu_s() -> float:
    """User and system CPU-seconds of every child this process has reaped, theirs
    included (each reaps its own: the launcher its world and zygote, the zygote its
    modules), from the kernel's rusage: a difference of two readings is what ran between."""
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


# -- builds ---------------------------------------------------------------------------

BUILD_HELP = ("a build: the interpreter of a venv where it is installed; a checkout (a "
              "folder), run by this interpreter with the folder first on its path (the "
              "engine only: world_server/ and module_node/ need an install); or a commit, "
              "checked out in a worktree with a venv of its own, made now and removed at "
              "the end")


@dataclass(frozen=True)
class Build:
    """A build of agreeswarm: an interpreter, and a checkout put first on its path (None:
    the build installed in the interpreter's environment). Its processes run from /, so
    that no checkout in the working directory stands in for it."""
    name: str
    python: str
    source: Path | None = None

    def env(self) -> dict[str, str]:
        if self.source is None:
            return dict(os.environ)
        rest = [os.environ["PYTHONPATH"]] if os.environ.get("PYTHONPATH") else []
        return {**os.environ, "PYTHONPATH": os.pathsep.join([str(self.source), *rest])}

    def popen(self, args: Sequence[str], **kw) -> subprocess.Popen:
        """``python *args`` of this build, in a session of its own (``stop`` ends it)."""
        return start([self.python, *args], env=self.env(), cwd="/", **kw)

    def json(self, code: str, *args: str) -> Any:
        """Run ``code`` (``python -c``) with ``args``: the JSON of its last line. A
        failure ends the benchmark with the child's error."""
        p = self.popen(["-c", code, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                       text=True)
        try:
            out, err = p.communicate()
        finally:
            stop(p)
        if p.returncode:
            sys.exit(f"build {self.name} ({self.python}) failed:\n{err[-2000:]}")
        return json.loads(out.strip().splitlines()[-1])

    def check(self, *modules: str) -> str:
        """The folder this build's agreeswarm is imported from. Each of ``modules`` (and
        agreeswarm) must come from the checkout, if the build has one: else a run would
        mix two builds."""
        names = ["agreeswarm", *modules]
        where = self.json("import importlib, json, os, sys\nprint(json.dumps([os.path."
                          "dirname(importlib.import_module(m).__file__) for m in "
                          "sys.argv[1:]]))", *names)
        for name, folder in zip(names, where):
            if self.source and not Path(folder).resolve().is_relative_to(
                    self.source.resolve()):
                sys.exit(f"build {self.name}: {name} is imported from {folder}, not from "
                         f"{self.source}; give the interpreter of a venv where it is "
                         "installed, or a commit")
        return str(Path(where[0]).parent)


def build_spec(text: str) -> str:
    """``text`` if it names a build (argparse's type for an option that takes one)."""
    try:
        _kind(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None
    return text


def named_build(text: str) -> tuple[str, str]:
    """``NAME=BUILD`` as (name, build) if BUILD names a build (argparse's type for
    ``--build``)."""
    name, _, spec = text.partition("=")
    if not name or not spec:
        raise argparse.ArgumentTypeError(f"--build must be NAME=BUILD, got {text!r}")
    return name, build_spec(spec)


def build(name: str, spec: str) -> Build:
    """The build ``spec`` names (see ``BUILD_HELP``)."""
    kind, value = _kind(spec)
    if kind == "python":
        return Build(name, value)
    if kind == "checkout":
        return Build(name, sys.executable, Path(value))
    return _made(name, value)


def _kind(spec: str) -> tuple[str, str]:
    """("python", path), ("checkout", folder) or ("commit", its hash)."""
    path = Path(spec).expanduser()
    if path.is_dir():
        return "checkout", str(path.resolve())
    if path.is_file():  # not resolved: a venv's python is a link out of the venv
        return "python", str(path.absolute())
    if os.sep not in spec and shutil.which(spec):
        return "python", shutil.which(spec)
    r = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--verify", "--quiet",
                        f"{spec}^{{commit}}"], capture_output=True, text=True)
    if r.returncode == 0:
        return "commit", r.stdout.strip()
    raise ValueError(f"{spec!r} is not an interpreter, a folder, or a commit of {ROOT}")


def _made(name: str, commit: str) -> Build:
    """A worktree of ``commit`` with a venv of its own, removed when the benchmark ends."""
    tmp = Path(tempfile.mkdtemp(prefix=f"agreeswarm-{commit[:10]}-"))
    tree = tmp / "src"
    atexit.register(_remove, tmp, tree)
    print(f"build {name}: a worktree of {commit[:10]} with a venv of its own, in {tree} ...",
          file=sys.stderr, flush=True)
    python = tree / ".venv" / "bin" / "python"
    for argv in (["git", "-C", str(ROOT), "worktree", "add", "--detach", str(tree), commit],
                 [sys.executable, "-m", "venv", str(tree / ".venv")],
                 [str(python), "-m", "pip", "install", "-q", "-e", str(tree)]):
        r = subprocess.run(argv, capture_output=True, text=True)
        if r.returncode:
            sys.exit(f"build {name}: {' '.join(argv)} failed:\n{r.stderr[-2000:]}")
    return Build(name, str(python), tree)


def _remove(tmp: Path, tree: Path) -> None:
    subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(tree)],
                   capture_output=True)
    shutil.rmtree(tmp, ignore_errors=True)
    subprocess.run(["git", "-C", str(ROOT), "worktree", "prune"], capture_output=True)


# -- turns ----------------------------------------------------------------------------

def rotated(arms: Sequence[A], turn: int) -> list[A]:
    """The arms in turn ``turn``'s order: from arm ``turn`` (mod their number) on."""
    k = turn % len(arms)
    return [*arms[k:], *arms[:k]]


def turns(arms: Sequence[A], pairs: int) -> Iterator[tuple[int, list[A]]]:
    """``pairs`` turns of every arm once, each turn starting with the next arm: no arm is
    always first (over a multiple of len(arms) turns, each is first equally often).
    Yields (turn, the arms in its order)."""
    for turn in range(pairs):
        yield turn, rotated(arms, turn)


# -- the printer ----------------------------------------------------------------------

def spread(values: Sequence[float], fmt: str = ".2f") -> str:
    """``median [min, max]``, each formatted by ``fmt``; one number when all three print
    alike. Turns without a figure (nan: a run that hung) are left out, and counted."""
    got = [v for v in values if v == v]
    missed = len(values) - len(got)
    text = "-"
    if got:
        med, lo, hi = (format(x, fmt) for x in (statistics.median(got), min(got), max(got)))
        text = med if lo == hi else f"{med} [{lo}, {hi}]"
    return text + (f" (none in {missed} of {len(values)} turns)" if missed else "")


@dataclass
class Figure:
    fmt: str
    values: list[float] = field(default_factory=list)


class Report:
    """The figures of a benchmark's turns, by row and column. Made, it prints its title
    and the loop's time; ``end`` prints the loop's time again and a table of every
    figure's median [min, max] over the turns.

        report = Report("15 modules, 3 turns")
        for turn, order in turns(arms, 3):
            ...; report.add("dgaps", "ep/s", eps)
        report.end()

    ``loop``: the loop's iterations (the tests use fewer)."""

    def __init__(self, title: str, loop: int = LOOP) -> None:
        self.loop = loop
        self.figures: dict[tuple[str, str], Figure] = {}
        print(f"{title}; {self._loop()}", flush=True)

    def _loop(self) -> str:
        return f"{self.loop / 1e6:g}M-iteration Python loop {python_loop_s(self.loop):.2f} s"

    def add(self, row: str, column: str, value: float, fmt: str = ".2f") -> float:
        """One turn's value of a figure (nan: this turn has none); returns ``value``."""
        self.figures.setdefault((row, column), Figure(fmt)).values.append(value)
        return value

    def table(self) -> list[str]:
        """A line a row, a column a figure ("-": a figure the row does not have)."""
        rows = list(dict.fromkeys(r for r, _ in self.figures))
        cols = list(dict.fromkeys(c for _, c in self.figures))
        text = {k: spread(f.values, f.fmt) for k, f in self.figures.items()}
        wide = {c: max([len(c)] + [len(text.get((r, c), "-")) for r in rows]) for c in cols}
        first = max(len(r) for r in rows)
        lines = [" " * first + "".join(f"  {c:<{wide[c]}}" for c in cols)]
        lines += [f"{r:<{first}}" + "".join(f"  {text.get((r, c), '-'):<{wide[c]}}"
                                             for c in cols) for r in rows]
        return ["  " + line.rstrip() for line in lines]

    def end(self, note: str = "") -> None:
        """The loop's time again, then the table. ``note``: more, beside the loop's."""
        print(f"\nmedian [min, max] over the turns ({self._loop()} now{note}):")
        for line in self.table():
            print(line, flush=True)


# -- a swarm --------------------------------------------------------------------------

_RUNS = itertools.count()


class Swarm:
    """A `swarm run` of ``build`` with ``options``, in a process group of its own, ended by
    its id on every outcome; it listens on a free port of 127.0.0.1 and writes to a
    temporary folder, without checkpoints (``options`` may say otherwise).

        with Swarm(build, ["--condition", "dgaps", "--episodes", "30"]) as run:
            ...  # run.out, run.endpoint, run.name: for whatever follows it
            summary = run.summary()
    """

    def __init__(self, build: Build, options: Sequence[str], timeout: float = 3600) -> None:
        self.build, self.options, self.timeout = build, list(options), timeout
        self.name = f"bench{os.getpid()}x{next(_RUNS)}"
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"

    def __enter__(self) -> Swarm:
        self._tmp = tempfile.TemporaryDirectory()
        self.out = Path(self._tmp.name) / "run"
        self.t0, self.cpu0 = time.perf_counter(), children_cpu_s()
        try:
            self.proc = self.build.popen(
                ["-m", "agreeswarm.cli", "run", "--quiet", "--out", str(self.out), "--listen",
                 self.endpoint, "--name", self.name, "--checkpoint-every", "0",
                 *self.options], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        except BaseException:
            self._tmp.cleanup()
            raise
        return self

    def summary(self) -> dict:
        """Its summary.json once it ends, with ``command_s``: the command's wall time, and
        ``cpu_s``: the CPU-seconds of all its processes (world, modules, routers, the
        launcher and its zygote), counted from its start."""
        _, err = self.proc.communicate(timeout=self.timeout)
        cpu = children_cpu_s() - self.cpu0
        if self.proc.returncode:
            sys.exit(f"swarm run {' '.join(self.options)} (build {self.build.name}) failed:"
                     f"\n{err[-2000:]}")
        s = json.loads((self.out / "summary.json").read_text())
        s["command_s"] = time.perf_counter() - self.t0
        s["cpu_s"] = cpu
        return s

    def __exit__(self, *exc) -> None:
        stop(self.proc)
        # the world and the modules end with their parent (PR_SET_PDEATHSIG), a moment
        # after it: one may still write to the folder while it goes
        for _ in range(50):
            try:
                self._tmp.cleanup()
                return
            except OSError:
                time.sleep(0.1)
        self._tmp.cleanup()
