"""swarm watch and swarm run --watch on a live swarm, read off a tmux pane: the lattice
and the curve are drawn and change, the cells drawn are trace.jsonl's, q and Ctrl-C do
what they say. And the swarm's TensorBoard event file, read back against curve.csv.

Each test runs its own tmux server (``-L``), and ends every process of its panes by
session id, and the server, whatever the outcome."""
from __future__ import annotations

import os
import re
import shlex
import shutil
import signal
import subprocess
import time

import numpy as np
import pytest

from agreeswarm.files.outputs import read_curve, read_trace
from screen import drawn_cells
from swarmutil import (Group, free_port, kill_session, module_pid, our_processes, swarm_cmd,
                       unique_name, wait_for)

pytestmark = [pytest.mark.swarm,
              pytest.mark.skipif(shutil.which("tmux") is None, reason="needs tmux")]
N = 15


class Tmux:
    """A tmux server of the test's own, one pane per command."""

    def __init__(self):
        self.sock = unique_name("tmux")

    def __call__(self, *args) -> str:
        # the pane's size is -x by -y: no COLUMNS or LINES of ours (pytest's environment
        # can hold 80 and 24) may override what its programs read from the terminal
        env = {k: v for k, v in os.environ.items() if k not in ("COLUMNS", "LINES")}
        return subprocess.run(["tmux", "-L", self.sock, *args], capture_output=True,
                              text=True, timeout=10, env=env).stdout

    def start(self, command: str, width: int = 150, height: int = 42,
              pane: str = "main") -> None:
        self("new-session", "-d", "-s", pane, "-x", str(width), "-y", str(height), command)

    def screen(self, pane: str = "main") -> list[str]:
        return self("capture-pane", "-p", "-t", pane).splitlines()

    def keys(self, *keys: str, pane: str = "main") -> None:
        self("send-keys", "-t", pane, *keys)

    def close(self) -> None:
        panes = self("list-panes", "-a", "-F", "#{pane_pid}").split()
        server = self("display-message", "-p", "#{pid}").strip()
        for pid in panes:
            if pid.isdigit():
                kill_session(int(pid))
        self("kill-server")
        if server.isdigit():
            kill_session(int(server))


@pytest.fixture
def tmux():
    t = Tmux()
    try:
        yield t
    finally:
        t.close()


def shell(argv: list[str], log, stderr: bool = True) -> str:
    """A pane's command: ``argv``, its stderr into ``log`` (or on the pane), its exit code
    after it; the pane stays to be read."""
    into = f" 2>{log}" if stderr else ""
    return f"{shlex.join(argv)}{into}; echo exit=$? >> {log}; sleep 600"


def test_swarm_watch_draws_the_live_swarm_as_its_trace_has_it(tmp_path, tmux):
    out, port, name = tmp_path / "run", free_port(), unique_name()
    log = tmp_path / "watch.log"
    with Group() as g:
        run = g.start(swarm_cmd("run", "--episodes", "40", "--trace", "--tensorboard", "10",
                                "--out", str(out), "--listen", f"tcp/127.0.0.1:{port}",
                                "--name", name, "--quiet"),
                      stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        wait_for((out / "credentials" / "observer.json5").exists, 60, "the credentials")
        tmux.start(shell(swarm_cmd("watch", str(out)), log))
        screens = []
        limit = time.monotonic() + 120
        while run.poll() is None and time.monotonic() < limit:
            screens.append(tmux.screen())
            time.sleep(0.7)
        assert run.wait(timeout=60) == 0, run.stderr.read()
        wait_for(lambda: "exit=" in log.read_text(), 30, "swarm watch to end")
    drawn = [d for d in (drawn_cells(s, N) for s in screens) if d is not None]
    curves = {line.strip("│ ") for s in screens for line in s if "episodes 0.." in line}
    last = "\n".join(screens[-1] if screens else [])
    assert len({(e, t) for e, t, _ in drawn}) >= 3, \
        f"the lattice did not change:\n{last}\n{log.read_text()}"
    assert len(curves) >= 3, "the curve did not grow"
    assert any("learning curve" in line for s in screens for line in s)
    trace = read_trace(out / "trace.jsonl")
    at = {(r["episode"], r["t"]): r["positions"] for r in trace if not r.get("end")}
    at.update({(r["episode"], 50): r["positions"] for r in trace if r.get("end")})
    for e, t, pos in drawn:
        assert (pos == np.array(at[(e, t)])).all(), f"episode {e} t {t}: not the trace's cells"
    text = log.read_text()
    assert "the world has gone" in text and "exit=0" in text, text
    # the swarm's event file: curve.csv, and each episode's mean step time
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
    acc = EventAccumulator(str(out), size_guidance={"scalars": 0, "images": 0})
    acc.Reload()
    curve = read_curve(out / "curve.csv")
    for tag in ("com_displacement", "reward_used", "alpha", "beta", "agreement_rounds"):
        assert np.array_equal(np.float32([e.value for e in acc.Scalars(tag)]),
                              np.float32(curve[tag])), tag
    step_ms = [e.value for e in acc.Scalars("step_ms")]
    assert len(step_ms) == 40 and min(step_ms) > 0
    assert [im.step for im in acc.Images("end_configuration")] == [9, 19, 29, 39]


def test_swarm_run_watch_q_gives_the_bar_back_and_ctrl_c_stops_the_run(tmp_path, tmux):
    """The view of swarm run --watch: a second view ends on Ctrl-C, and the run goes on; a
    module killed shows in the view, by the launcher's line and in the table; q gives the
    bar back, with the view's lines printed; Ctrl-C stops the run, every process of it."""
    out, port, name = tmp_path / "run", free_port(), unique_name()
    log = tmp_path / "run.log"
    argv = swarm_cmd("run", "--watch", "--episodes", "400", "--out", str(out), "--listen",
                     f"tcp/127.0.0.1:{port}", "--name", name)
    tmux.start(shell(argv, log, stderr=False))  # the progress bar is on stderr

    def shows(text: str):
        return lambda: any(text in line for line in tmux.screen())
    wait_for(shows("q: back to the progress bar"), 90, "the live view")
    wait_for(shows("· t "), 60, "a lattice")
    # a second view, swarm watch's: Ctrl-C ends it, and the run goes on
    other = tmp_path / "watch.log"
    tmux.start(shell(swarm_cmd("watch", str(out)), other), pane="other")
    wait_for(lambda: any("· t " in x for x in tmux.screen("other")), 60, "swarm watch's lattice")
    tmux.keys("C-c", pane="other")
    wait_for(lambda: other.exists() and "exit=" in other.read_text(), 30, "swarm watch to end")
    assert "exit=0" in other.read_text() and "interrupted" in other.read_text()
    # a module killed: the launcher's line in the view, its restart in the table
    os.kill(module_pid(out, 3), signal.SIGKILL)
    wait_for(shows("module 3 (pid"), 60, "the launcher's line in the view")

    def restarts(i: int) -> int | None:
        rows = [re.search(rf"│\s+{i}\s+(?:yes|no)\s+(\d+)\s", x) for x in tmux.screen()]
        return next((int(r.group(1)) for r in rows if r), None)
    wait_for(lambda: restarts(3) == 1, 90, "module 3's restart in the modules table")
    tmux.keys("q")

    def bar() -> int | None:  # the episodes the progress bar shows
        found = [x for x in tmux.screen() if x.startswith("agree-all ") and "/400 episodes" in x]
        return int(found[-1].split("/400")[0].split()[-1]) if found else None
    wait_for(lambda: bar() is not None, 30, "the progress bar")
    assert not shows("q: back to the progress bar")()
    assert shows("starting it again (1 of 3)")(), "the lines the view showed, after it"
    first = bar()
    wait_for(lambda: bar() > first, 60, "the run to go on after q")
    tmux.keys("C-c")
    wait_for(lambda: log.exists() and "exit=" in log.read_text(), 60, "swarm run to stop")
    assert "exit=130" in log.read_text()
    assert shows("interrupted; stopping the swarm")(), tmux.screen()
    assert (out / "checkpoint.npz").exists()
    wait_for(lambda: not our_processes(name), 10, "every process of the swarm to end")
