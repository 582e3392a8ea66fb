"""The screen of ``swarm watch``, drawn with ``rich`` from what the watcher has seen.

The lattice is ``render.text_frame``'s text, the one drawing ``swarm render --text``
prints: module ids, an arrow after a module that moved, ``.`` for an empty cell and
``#`` for the wall. Its panel's title names the episode, the time and the x of its
first column, so that a reader (or a test) can map the text back to cells."""
from __future__ import annotations

import numpy as np
from rich.console import Group
from rich.panel import Panel
from rich.table import Table
from rich.text import Text

from ...rules.lattice import local_rewards, start_positions
from ...files.outputs import smooth
from ...files.progress import fmt_time
from ...engine.render import text_frame
from .seen import Seen

CURVE_HEIGHT = 9
CURVE_WIDTH = 56
MODULES_PER_TABLE = 20


def extent(seen: Seen) -> tuple[int, int, int]:
    """(first x, last x, top y) of the lattice drawn: the start rectangle and a margin,
    widened to hold every module of the frame."""
    w, h = seen.config["shape"]
    x0, x1, y1 = -1, w + 1, h
    f = seen.frame
    if f is not None:
        x0 = min(x0, int(f.positions[:, 0].min()))
        x1 = max(x1, int(f.positions[:, 0].max()) + 1)
        y1 = max(y1, int(f.positions[:, 1].max()))
    return x0, x1, y1


def lattice(seen: Seen) -> Panel:
    f = seen.frame
    if f is None:
        return Panel(Text("waiting for the first step ...", style="dim"), title="lattice",
                     title_align="left")
    x0, x1, y1 = extent(seen)
    art = text_frame(f.positions, f.moved, f.actions, extent=(x0, x1, y1))
    text = Text("\n").join(Text(line, "grey50" if line.startswith("#") else "")
                           for line in art.splitlines())
    text.highlight_regex(r"\d+[↑↗→↘↓↙←↖]", "bold dark_orange")
    com = float(local_rewards(f.positions, start_positions(*seen.config["shape"])).mean())
    return Panel(text, title=f"episode {f.e} · t {f.t}/{seen.steps} · x from {x0}",
                 subtitle=f"CoM {com:+.2f}", title_align="left", subtitle_align="left")


def curve_rows(com: np.ndarray, width: int = CURVE_WIDTH,
               height: int = CURVE_HEIGHT) -> tuple[list[str], float, float]:
    """The curve as text: each column a bin of episodes, ``·`` their mean CoM and ``•``
    the 100-episode mean at the bin's last episode. (rows top first, low, high)."""
    mean = smooth(com)
    bins = np.array_split(np.arange(len(com)), min(width, len(com)))
    raw = np.array([com[b].mean() for b in bins])
    line = np.array([mean[b[-1]] for b in bins])
    low, high = float(min(raw.min(), line.min(), 0.0)), float(max(raw.max(), line.max()))
    span = high - low or 1.0

    def row(v):
        return np.clip(np.round((high - v) / span * (height - 1)), 0, height - 1).astype(int)

    grid = [[" "] * len(bins) for _ in range(height)]
    zero = int(row(np.array([0.0]))[0])
    for c in range(len(bins)):
        grid[zero][c] = "─"
    for c, (r1, r2) in enumerate(zip(row(raw), row(line))):
        grid[r1][c] = "·"
        grid[r2][c] = "•"
    return ["".join(r) for r in grid], low, high


def curve(seen: Seen) -> Panel:
    episodes, com = seen.curve_arrays()
    if len(com) == 0:
        return Panel(Text("waiting for the first episode ...", style="dim"),
                     title="learning curve", title_align="left")
    rows, low, high = curve_rows(com)
    text = Text()
    for k, r in enumerate(rows):
        label = f"{high:+6.2f} " if k == 0 else f"{low:+6.2f} " if k == len(rows) - 1 \
            else " " * 7
        text.append(label, style="dim")
        for ch in r:
            text.append(ch, style={"•": "bold cyan", "·": "grey62", "─": "grey30"}.get(ch))
        text.append("\n")
    text.append(f"        episodes {episodes[0]}..{episodes[-1]}", style="dim")
    mean = float(smooth(com)[-1])
    return Panel(text, title=f"learning curve · CoM displacement · 100-episode mean "
                             f"{mean:+.2f}", subtitle="· per episode  • 100-episode mean",
                 title_align="left", subtitle_align="left")


def modules(seen: Seen) -> Table:
    """Each module's books, MODULES_PER_TABLE to a column."""
    ids = list(range(seen.n))
    return _side_by_side([_module_table(seen, ids[k:k + MODULES_PER_TABLE])
                          for k in range(0, len(ids), MODULES_PER_TABLE)])


def _module_table(seen: Seen, ids: list[int]) -> Table:
    t = Table(box=None, header_style="bold", pad_edge=False, padding=(0, 1))
    for name in ("id", "alive", "restarts", "bad", "late", "resent", "rounds"):
        t.add_column(name, justify="right")
    for i in ids:
        b = seen.modules[i]
        t.add_row(str(i), Text("yes", "green") if b.alive else Text("no", "bold red"),
                  str(b.restarts), Text(str(b.bad), "red" if b.bad else ""), str(b.late),
                  str(b.resent), "-" if b.rounds is None else str(b.rounds))
    return t


def _side_by_side(parts: list) -> Table:
    grid = Table.grid(padding=(0, 3))
    for _ in parts:
        grid.add_column()
    grid.add_row(*parts)
    return grid


def header(seen: Seen, name: str) -> Text:
    c = seen.config
    rate = seen.rate()
    text = Text(f"swarm {name} · {c['condition']} ({c['agreement']}) · {seen.n} modules · "
                f"episode {seen.done()}/{seen.episodes} · ", style="bold")
    text.append(f"{rate:.2f} ep/s" if rate else "- ep/s")
    left = seen.left()
    text.append(f" · left {'-' if left is None else fmt_time(left)}")
    if seen.last:
        text.append(f" · step {seen.last.step_ms:.1f} ms")
    if not seen.world_alive:
        text.append(" · the world has gone", style="bold red")
    return text


def screen(seen: Seen, name: str, keys: str) -> Group:
    """The whole view; ``keys`` says what the keys do."""
    left = Group(lattice(seen), curve(seen))
    body = Table.grid(padding=(0, 2))
    body.add_column()
    body.add_column()
    body.add_row(left, Panel(modules(seen), title="modules", title_align="left"))
    foot = Text(keys, style="dim")
    if seen.bad:
        foot.append(f" · {seen.bad} messages unreadable", style="red")
    said = [Text(line, "bold yellow" if line.startswith("swarm run: ") else "yellow",
                 overflow="ellipsis", no_wrap=True) for line in seen.messages]
    return Group(header(seen, name), body, *said, foot)
