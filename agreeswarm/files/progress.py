"""Progress on stderr, drawn by ``rich``: on a terminal a live bar, redrawn in place;
elsewhere (a pipe, a log file) plain lines, one every few seconds and one at the end,
never a ``\\r``.

``Progress`` is a learning run's: episodes done of the total, episodes per second, the
mean CoM of the last 100 episodes and the time left. ``Bar`` is what it shares with the
sweep's progress (``experiments/sweep.py``)."""
from __future__ import annotations

import math
import sys
import time
from collections import deque

PLAIN_EVERY = 5.0  # seconds between two plain lines
RECENT = 100  # episodes in the recent CoM mean
LOOP = 20_000_000  # iterations of the loop that says how fast the machine is just now


def python_loop_s(n: int = LOOP) -> float:
    """Seconds of ``for _ in range(n): pass``: how fast the machine is just now (the
    benchmarks' and ``swarm reproduce``'s yardstick on a shared machine)."""
    t = time.perf_counter()
    for _ in range(n):
        pass
    return time.perf_counter() - t


def fmt_time(s: float) -> str:
    """Seconds as m:ss, or h:mm:ss; ``?`` when not finite."""
    if not math.isfinite(s):
        return "?"
    s = int(round(s))
    h, rest = divmod(s, 3600)
    m, sec = divmod(rest, 60)
    return f"{h}:{m:02d}:{sec:02d}" if h else f"{m}:{sec:02d}"


class Bar:
    """One progress line: ``label``, a bar ``width`` cells wide (on a terminal) and a text.
    ``due()``: is it time to draw (on a terminal every ``every`` seconds, else every
    ``plain_every``)? ``show`` draws; ``print`` puts a line above the bar; ``close``
    draws the last state. ``console``: a ``rich`` Console (default one on stderr)."""

    def __init__(self, label: str, width: int, enabled: bool = True, every: float = 0.2,
                 plain_every: float = PLAIN_EVERY, console=None):
        self.label, self.enabled, self.closed = label.strip(), enabled, False
        self.last = time.perf_counter()
        self.console = console
        self.tty = False
        self.rich = None
        if not enabled:
            return
        if console is None:
            from rich.console import Console
            self.console = console = Console(stderr=True)
        self.tty = console.is_interactive  # a terminal that takes cursor moves
        self.every = every if self.tty else plain_every
        if self.tty:
            from rich.progress import BarColumn, Progress as RichProgress, TextColumn
            from rich.table import Column
            self.rich = RichProgress(
                TextColumn("{task.description}", markup=False), BarColumn(bar_width=width),
                TextColumn("{task.fields[text]}", markup=False,
                           table_column=Column(no_wrap=True, overflow="ellipsis")),
                console=console, auto_refresh=False,  # redrawn by show: no thread of its own
                redirect_stdout=False, redirect_stderr=False)
            self.task = self.rich.add_task(self.label, total=1.0, text="")

    def due(self, force: bool = False) -> bool:
        return self.enabled and not self.closed and \
            (force or time.perf_counter() - self.last >= self.every)

    def show(self, fraction: float, text: str) -> None:
        """The bar at ``fraction`` (0..1) with ``text``: redrawn, or a plain line."""
        self.last = time.perf_counter()
        if self.rich is not None:
            if not self.rich.live.is_started:
                self.rich.start()
            self.rich.update(self.task, completed=fraction, text=text, refresh=True)
        else:
            self.console.file.write(f"{self.label} {text}\n")
            self.console.file.flush()

    def print(self, line: str) -> None:
        """``line`` on stderr, above the bar if one is drawn (it is drawn again below)."""
        if self.rich is not None and self.rich.live.is_started:
            self.rich.console.print(line, markup=False, highlight=False, emoji=False,
                                    soft_wrap=True)
        else:
            out = self.console.file if self.console is not None else sys.stderr
            out.write(line + "\n")
            out.flush()

    def close(self, fraction: float, text: str) -> None:
        """The last state, drawn once (the bar ends its line)."""
        if not self.enabled or self.closed:
            return
        self.show(fraction, text)
        self.closed = True
        if self.rich is not None:
            self.rich.stop()


class Progress:
    """A learning run's bar: ``update`` after each episode or block of them, ``close`` at
    the end. ``done``: a resumed run starts where it stopped."""

    def __init__(self, total: int, label: str = "", enabled: bool = True, every: float = 0.2,
                 done: int = 0, plain_every: float = PLAIN_EVERY, console=None):
        self.total = total
        self.done = self.first = done
        self.recent = deque(maxlen=RECENT)
        self.bar = Bar(label, 20, enabled, every, plain_every, console)
        self.t0 = time.perf_counter()  # after rich's import: not counted in the rate

    def update(self, n: int = 1, com: float | list[float] | None = None) -> None:
        """``n`` more episodes done; ``com``: the last one's CoM, or a list of each one's."""
        self.done += n
        if isinstance(com, list):
            self.recent.extend(com)
        elif com is not None:
            self.recent.append(com)
        # on a terminal the bar shows the end at once; a plain line waits for close
        if self.bar.due(force=self.bar.tty and self.done >= self.total):
            self.bar.show(*self.state())

    def state(self) -> tuple[float, str]:
        """(fraction done, the text): episodes, episodes per second, recent CoM, time left."""
        el = time.perf_counter() - self.t0
        rate = (self.done - self.first) / el if el > 0 else 0.0
        left = (self.total - self.done) / rate if rate > 0 else float("nan")
        frac = min(1.0, self.done / self.total) if self.total else 1.0
        com = f"  CoM(last {len(self.recent)})={sum(self.recent) / len(self.recent):+.2f}" \
            if self.recent else ""
        return frac, (f"{self.done}/{self.total} episodes  {rate:.1f} ep/s{com}  "
                      f"left {fmt_time(left)}")

    def print(self, line: str) -> None:
        """``line`` above the bar."""
        self.bar.print(line)

    def close(self) -> None:
        self.bar.close(*self.state())
