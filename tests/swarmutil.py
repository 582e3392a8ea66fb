"""Helpers of the swarm's integration tests: processes that cannot outlive a test,
free ports, and the comparison of a swarm run with ``swarm sim``.

Every process a test starts gets a process group of its own (start_new_session)
and is ended by that group's id, whether the test passes or fails.
"""
from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
import uuid
from pathlib import Path

from agreeswarm.bus.transport import free_port  # noqa: F401 (the tests' import)
from agreeswarm.files.compare import differences

SMALL = ["--modules", "6", "--shape", "3x2", "--steps", "8"]


def unique_name(prefix: str = "t") -> str:
    return f"{prefix}{uuid.uuid4().hex[:10]}"


class Group:
    """Processes started in their own session; ``close`` kills each group by its id."""

    def __init__(self):
        self.procs: list[subprocess.Popen] = []

    def start(self, argv, **kw) -> subprocess.Popen:
        kw.setdefault("stdin", subprocess.DEVNULL)
        p = subprocess.Popen(argv, start_new_session=True, **kw)
        self.procs.append(p)
        return p

    def close(self) -> None:
        for p in self.procs:
            try:
                os.killpg(p.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
        for p in self.procs:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                pass
            for f in (p.stdout, p.stderr):
                if f:
                    f.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def swarm_cmd(*args) -> list[str]:
    return [sys.executable, "-m", "agreeswarm.cli", *args]


def run(group: Group, argv, timeout: float) -> tuple[int, str, str]:
    """Run ``argv`` in its own group; (exit code, stdout, stderr); killed at ``timeout``."""
    p = group.start(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        out, err = p.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        out, err = p.communicate()
        raise AssertionError(f"{' '.join(argv[2:])} did not finish in {timeout} s:\n{err}")
    return p.returncode, out, err


def sim(out: Path, args: list[str]) -> None:
    """``swarm sim ARGS --trace`` into ``out``, in this process: a second Python would
    spend over a second loading Numba and the engine, once for every swarm test."""
    import contextlib
    import io

    from agreeswarm.cli import main
    said = io.StringIO()
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(said):
        code = main(["sim", *args, "--trace", "--quiet", "--out", str(out)])
    assert code == 0, said.getvalue()


def assert_same_run(swarm_out: Path, sim_out: Path, rounds: bool = True) -> None:
    """MODEL.md's promise (agreeswarm.files.compare): the integer fields of the traces are
    identical; rewards and theta agree within 1e-9; so do the curves, with identical
    agreement rounds (unless ``rounds`` is false)."""
    diff = differences(swarm_out, sim_out, rounds=rounds)
    assert not diff, "; ".join(diff)


def assert_same_traffic(swarm_out: Path, sim_out: Path) -> None:
    """The engine's prediction of every kind it counts (agreeswarm/engine/traffic.py) is what the
    swarm's processes counted of their first sends, message for message and byte for
    byte."""
    got, want = summary(swarm_out)["traffic"], summary(sim_out)["traffic"]
    for kind in want["messages"]:
        assert (got["messages"].get(kind), got["bytes"].get(kind)) == \
            (want["messages"][kind], want["bytes"][kind]), (kind, got, want)


def summary(out: Path) -> dict:
    return json.loads((out / "summary.json").read_text())


def our_processes(name: str) -> list[int]:
    """Pids of processes whose command line names swarm ``name`` (none may be left)."""
    pids = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            cmd = (d / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if name.encode() in cmd and int(d.name) != os.getpid():
            pids.append(int(d.name))
    return pids


def observer_config(out: Path, timeout: float = 90):
    """The observer's Zenoh config of a closed swarm run into ``out`` (once written)."""
    import zenoh
    path = out / "credentials" / "observer.json5"
    wait_for(path.exists, timeout, f"{path}")  # written whole: renamed into place
    return zenoh.Config.from_file(str(path))


def open_when_up(conf, stop, every: float = 0.1):
    """A Zenoh session to a swarm whose router may not be up yet, tried every ``every``
    seconds; None if ``stop`` (a threading.Event) is set first."""
    import zenoh
    while not stop.is_set():
        try:
            return zenoh.open(conf)
        except Exception:
            time.sleep(every)
    return None


def run_id_of(session, name: str, stop) -> str | None:
    """The run id, from the world's config queryable once it answers; None if ``stop``
    is set first."""
    from agreeswarm import bus
    while not stop.is_set():
        for reply in session.get(f"swarm/{name}/config", timeout=0.5):
            if reply.ok is not None:
                return bus.decode("config", reply.ok.payload.to_bytes()).run
    return None


def in_session(sid: int) -> list[int]:
    """Pids of the processes of session ``sid``, whatever their group."""
    pids = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                if os.getsid(int(d.name)) == sid:
                    pids.append(int(d.name))
            except OSError:
                continue
    return pids


def kill_session(sid: int) -> None:
    """SIGKILL every process group of session ``sid`` (a launcher started in a session of
    its own keeps its children in a group of theirs, in the same session)."""
    groups = set()
    for pid in in_session(sid):
        try:
            groups.add(os.getpgid(pid))
        except OSError:
            continue
    for g in groups:
        try:
            os.killpg(g, signal.SIGKILL)
        except OSError:
            pass


def module_pid(out: Path, i: int) -> int | None:
    """The pid of module i of the swarm run into ``out`` (each module writes its own)."""
    try:
        pid = int((out / "modules" / str(i) / "pid").read_text())
    except (OSError, ValueError):
        return None
    return pid if Path(f"/proc/{pid}").exists() else None


def listening(endpoint: str) -> bool:
    """Does something accept TCP connections at this tcp/ or tls/ endpoint?"""
    host, port = endpoint.split("/", 1)[1].rsplit(":", 1)
    try:
        with socket.create_connection((host, int(port)), timeout=1.0):
            return True
    except OSError:
        return False


def wait_for(pred, timeout: float, what: str, every: float = 0.05) -> None:
    limit = time.monotonic() + timeout
    while not pred():
        if time.monotonic() > limit:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(every)
