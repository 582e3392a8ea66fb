"""Reading swarm watch's screen back: the cells its lattice panel draws."""
from __future__ import annotations

import re

import numpy as np

TITLE = re.compile(r"episode (\d+) · t (\d+)/(\d+) · x from (-?\d+)")


def drawn_cells(lines: list[str], n: int) -> tuple[int, int, np.ndarray] | None:
    """(episode, t, positions (n, 2)) of the lattice panel on a screen, read from its
    text alone: the title gives the x of the first column, the wall row is y = -1. None
    when the screen shows no whole lattice."""
    at = next((k for k, line in enumerate(lines) if TITLE.search(line)), None)
    if at is None:
        return None
    m = TITLE.search(lines[at])
    e, t, x0 = int(m.group(1)), int(m.group(2)), int(m.group(4))
    rows = []
    for line in lines[at + 1:]:
        inside = line.split("│")
        if len(inside) < 3:
            return None  # the panel ended before its wall
        body = inside[1][1:]  # the panel's padding
        if body.startswith("#"):
            break
        rows.append(body)
    width = max(2, len(str(n - 1))) + 1
    pos = np.full((n, 2), -999, dtype=np.int64)
    for r, body in enumerate(rows):
        y = len(rows) - 1 - r
        for k in range(0, len(body), width):
            cell = body[k:k + width - 1].strip()
            if cell.isdigit() and int(cell) < n:
                pos[int(cell)] = (x0 + k // width, y)
    return (e, t, pos) if (pos != -999).all() else None
