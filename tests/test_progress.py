"""The progress bars, drawn by rich: into a pipe or a file plain lines (no \\r, no escape
codes) at a modest rate and one at the end; on a terminal a bar redrawn in place, with
lines printed above it; the same numbers either way. Likewise the sweep's progress."""
from __future__ import annotations

import io

import pytest
from rich.console import Console

from agreeswarm.files import progress
from agreeswarm.cli.experiments import PROFILES, plan
from agreeswarm.cli.experiments.sweep import SweepProgress
from agreeswarm.files.progress import Progress
from agreeswarm.cli.watch.command import RunView


class Clock:
    """time.perf_counter, moved by the test."""

    def __init__(self):
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


@pytest.fixture
def clock(monkeypatch):
    c = Clock()
    monkeypatch.setattr(progress.time, "perf_counter", c)
    return c


@pytest.fixture
def no_tty_env(monkeypatch):
    """rich takes these to mean a terminal whatever the stream is: not here."""
    for var in ("FORCE_COLOR", "TTY_COMPATIBLE", "TTY_INTERACTIVE"):
        monkeypatch.delenv(var, raising=False)


def terminal() -> Console:
    return Console(file=io.StringIO(), force_terminal=True, force_interactive=True, width=120,
                   color_system=None)


def test_into_a_pipe_a_bar_writes_one_plain_line_at_the_end(monkeypatch, no_tty_env):
    err = io.StringIO()
    monkeypatch.setattr("sys.stderr", err)
    bar = Progress(300, label="agree-all ")  # the default console: stderr, not a terminal
    for i in range(300):
        bar.update(1, com=float(i))
    assert err.getvalue() == ""  # no line before PLAIN_EVERY seconds
    bar.close()
    bar.close()  # once
    lines = err.getvalue().splitlines(keepends=True)
    assert len(lines) == 1 and "\r" not in err.getvalue() and "\x1b" not in err.getvalue()
    mean = sum(range(200, 300)) / 100  # the last 100 episodes
    assert lines[0].startswith("agree-all 300/300 episodes  ")
    assert f"CoM(last 100)={mean:+.2f}" in lines[0] and lines[0].endswith("left 0:00\n")


def test_plain_lines_come_every_few_seconds_with_todays_numbers(clock, no_tty_env):
    out = io.StringIO()
    bar = Progress(100, label="dgaps ", done=40, console=Console(file=out))  # resumed at 40
    for _ in range(12):
        clock.now += 1.0
        bar.update(1, com=[0.5])
    bar.close()
    lines = out.getvalue().splitlines()
    assert len(lines) == 3, lines  # at 5 s and 10 s, and the end
    # episodes per second count the episodes of this process only: 5 in 5 s
    assert lines[0] == "dgaps 45/100 episodes  1.0 ep/s  CoM(last 5)=+0.50  left 0:55"
    assert lines[1] == "dgaps 50/100 episodes  1.0 ep/s  CoM(last 10)=+0.50  left 0:50"
    assert lines[2] == "dgaps 52/100 episodes  1.0 ep/s  CoM(last 12)=+0.50  left 0:48"
    assert "\r" not in out.getvalue()


def test_on_a_terminal_the_bar_is_redrawn_in_place_with_lines_above_it(clock):
    con = terminal()
    bar = Progress(10, label="agree-all ", console=con)
    for i in range(1, 5):
        clock.now += 0.5
        bar.update(1, com=0.25 * i)
    bar.print("swarm run: module 3 (pid 7) was killed by SIGKILL; starting it again")
    clock.now += 0.5
    bar.update(1, com=0.0)
    bar.close()
    text = con.file.getvalue()
    frames = text.split("\r\x1b[2K")  # rich's: back to the line's start, and clear it
    assert len(frames) >= 6
    assert "\x1b[?25l" in text and text.endswith("\x1b[?25h")  # the cursor given back
    drawn = [f for f in frames if f.startswith("agree-all ━")]
    assert "4/10 episodes  2.0 ep/s  CoM(last 4)=+0.62  left 0:03" in drawn[3]
    above = next(f for f in frames if f.startswith("swarm run: module 3"))
    assert above.endswith("SIGKILL; starting it again\nagree-all " + drawn[3][10:])
    # the last frame, and the bar ends its line
    assert drawn[-1].endswith("5/10 episodes  2.0 ep/s  CoM(last 5)=+0.50  left 0:02\n\x1b[?25h")


def test_a_disabled_bar_draws_nothing(capsys):
    bar = Progress(10, enabled=False)
    bar.update(10, com=1.0)
    bar.close()
    bar.print("a line")  # still said, without a bar
    assert capsys.readouterr().err == "a line\n"


def test_the_run_views_lines_go_above_its_bar(tmp_path, clock):
    """swarm run --watch after q: the swarm's lines (its log) are printed by rich above
    the bar, not by cursor moves of our own."""
    log = tmp_path / "swarm.log"
    log.write_text("swarm run: module 2 (pid 9) exited with code 1; starting it again\n"
                   "half a li")
    view = RunView("s", "tcp/127.0.0.1:1", None, 20, log)
    con = terminal()
    view.bar = Progress(20, label="agree-all ", console=con)
    clock.now += 1.0
    view.bar.update(2)
    view._print(view.lines())
    text = con.file.getvalue()
    assert "\r\x1b[2Kswarm run: module 2 (pid 9) exited with code 1; starting it again\n" \
           "agree-all ━" in text
    assert "half a li" not in text  # a line is printed once whole


def _tasks(tmp_path):
    return plan(tmp_path, PROFILES["tiny"])


def test_the_sweeps_progress_into_a_pipe_is_plain_lines(tmp_path, clock):
    tasks = _tasks(tmp_path)
    out = io.StringIO()
    bar = SweepProgress(tasks, 4, console=Console(file=out), status=lambda: "  2 workers")
    bar.update()  # the first look draws at once
    clock.now += 5.0
    bar.finished.update({0, 1})
    bar.update()  # not yet: every 10 s
    clock.now += 5.0
    bar.update()
    bar.close()
    lines = out.getvalue().splitlines()
    n = 4 + len(tasks)
    assert len(lines) == 3 and "\r" not in out.getvalue(), lines
    assert lines[0] == f"reproduce 4/{n} runs    0.0%  elapsed 0:00  left ~?  2 workers"
    frac = (tasks[0].cost + tasks[1].cost) / sum(t.cost for t in tasks)
    left = progress.fmt_time(10.0 * (1 - frac) / frac)
    assert lines[1] == (f"reproduce 6/{n} runs  {100 * frac:5.1f}%  elapsed 0:10  "
                        f"left ~{left}  2 workers")
    assert lines[2] == lines[1]  # the end: the same state


def test_the_sweeps_progress_on_a_terminal_is_a_bar(tmp_path, clock):
    tasks = _tasks(tmp_path)
    con = terminal()
    bar = SweepProgress(tasks, 0, console=con)
    assert bar.tty
    bar.update()
    bar.finished.update(range(len(tasks)))
    clock.now += 2.0
    bar.update(force=True)
    bar.close()
    frames = [f for f in con.file.getvalue().split("\r\x1b[2K") if f.startswith("reproduce ")]
    assert f"0/{len(tasks)} runs    0.0%  elapsed 0:00  left ~?" in frames[0]
    assert "━" in frames[-1]
    assert f"{len(tasks)}/{len(tasks)} runs  100.0%  elapsed 0:02  left ~0:00" in frames[-1]


def test_a_disabled_sweep_progress_says_nothing(tmp_path, capsys):
    bar = SweepProgress(_tasks(tmp_path), 0, enabled=False)
    bar.update(force=True)
    bar.close()
    assert capsys.readouterr().err == ""
