"""The lattice robot: cells, observations, moves and the timestep (MODEL.md).

Every rule here is written once, as a Numba function over plain arrays, so the
in-process engine (inside its compiled loop), the world server and the tests all
run the very same code. No I/O happens in this module.

State is two arrays:
- ``pos``: int64 (N, 2), the cell ``(x, y)`` of each module id;
- ``grid``: int64 (X, Y), ``id + 1`` of the module in cell ``(x - ox, y)`` or 0.
  ``ox`` shifts x so that a robot that walks left or right stays inside.
"""
from __future__ import annotations

import numpy as np
from numba import njit

# Neighbourhood cells numbered clockwise from north (MODEL.md table); index 0 is "stay".
OFFSETS = np.array(
    [[0, 0], [0, 1], [1, 1], [1, 0], [1, -1], [0, -1], [-1, -1], [-1, 0], [-1, 1]],
    dtype=np.int64,
)
ACTION_NAMES = ("stay", "N", "NE", "E", "SE", "S", "SW", "W", "NW")
N_OBS = 256
N_ACT = 9


@njit(cache=True)
def occupant(grid, ox, x, y):
    """Module id in cell (x, y), or -1. The wall (y < 0) holds no module."""
    gx = x + ox
    if y < 0 or gx < 0 or gx >= grid.shape[0] or y >= grid.shape[1]:
        return -1
    return grid[gx, y] - 1


@njit(cache=True)
def occupied(grid, ox, x, y):
    return occupant(grid, ox, x, y) >= 0


@njit(cache=True)
def observation(grid, ox, x, y):
    """o = sum b_k 2**(k-1); a corner counts only when a face next to it is occupied."""
    face = np.zeros(10, dtype=np.bool_)
    for k in (1, 3, 5, 7):
        face[k] = occupied(grid, ox, x + OFFSETS[k, 0], y + OFFSETS[k, 1])
    face[9] = face[1]  # k = 8 is followed by k = 1
    o = 0
    for k in range(1, 9):
        if k % 2 == 1:
            b = face[k]
        else:
            b = occupied(grid, ox, x + OFFSETS[k, 0], y + OFFSETS[k, 1]) and (
                face[k - 1] or face[k + 1]
            )
        if b:
            o += 1 << (k - 1)
    return o


@njit(cache=True)
def observe_all(grid, ox, pos, out):
    for i in range(pos.shape[0]):
        out[i] = observation(grid, ox, pos[i, 0], pos[i, 1])


@njit(cache=True)
def _others_connected(grid, ox, pos, mover):
    """Are all modules but ``mover`` 4-connected to each other?"""
    n = pos.shape[0]
    if n <= 2:
        return True
    seen = np.zeros(n, dtype=np.bool_)
    stack = np.empty(n, dtype=np.int64)
    start = 0 if mover != 0 else 1
    seen[start] = True
    stack[0] = start
    top = 1
    count = 1
    while top > 0:
        top -= 1
        j = stack[top]
        for k in (1, 3, 5, 7):
            m = occupant(grid, ox, pos[j, 0] + OFFSETS[k, 0], pos[j, 1] + OFFSETS[k, 1])
            if m >= 0 and m != mover and not seen[m]:
                seen[m] = True
                stack[top] = m
                top += 1
                count += 1
    return count == n - 1


@njit(cache=True)
def move_is_legal(grid, ox, pos, i, k):
    """MODEL.md's three conditions for module ``i`` moving into its cell ``k`` (1..8)."""
    px, py = pos[i, 0], pos[i, 1]
    qx, qy = px + OFFSETS[k, 0], py + OFFSETS[k, 1]
    # 1. the target is free lattice above the wall, inside the grid
    if qy < 0 or qx + ox < 0 or qx + ox >= grid.shape[0] or qy >= grid.shape[1]:
        return False
    if occupied(grid, ox, qx, qy):
        return False
    # 2. the kind of move allows it
    if k % 2 == 1:
        # slide: the two sides perpendicular to the direction of travel
        s1 = 3 if (k == 1 or k == 5) else 1
        s2 = s1 + 4
        ok = False
        for s in (s1, s2):
            sx, sy = OFFSETS[s, 0], OFFSETS[s, 1]
            if occupied(grid, ox, px + sx, py + sy) and occupied(grid, ox, qx + sx, qy + sy):
                ok = True
        if not ok:
            return False
    else:
        # convex transition around exactly one pivot; the other face cell is swept
        u = k - 1
        v = k + 1 if k < 8 else 1
        pu = occupied(grid, ox, px + OFFSETS[u, 0], py + OFFSETS[u, 1])
        pv = occupied(grid, ox, px + OFFSETS[v, 0], py + OFFSETS[v, 1])
        if pu == pv:
            return False
    # 3. the rest stays connected while the mover holds on to its support or pivot,
    #    and the robot stays tethered to the wall
    tethered = qy == 0
    for j in range(pos.shape[0]):
        if j != i and pos[j, 1] == 0:
            tethered = True
            break
    if not tethered:
        return False
    return _others_connected(grid, ox, pos, i)


@njit(cache=True)
def move(grid, ox, pos, i, k):
    """Try module ``i``'s action ``k``; return True when its cell changed."""
    if k <= 0 or not move_is_legal(grid, ox, pos, i, k):
        return False
    grid[pos[i, 0] + ox, pos[i, 1]] = 0
    pos[i, 0] += OFFSETS[k, 0]
    pos[i, 1] += OFFSETS[k, 1]
    grid[pos[i, 0] + ox, pos[i, 1]] = i + 1
    return True


@njit(cache=True)
def arbitrate(grid, ox, pos, actions, order, moved):
    """Apply the actions one module at a time, in ``order`` (MODEL.md, a timestep).

    An action < 1 (stay, or a missed deadline) leaves the module where it is.
    """
    for t in range(order.shape[0]):
        i = order[t]
        moved[i] = move(grid, ox, pos, i, actions[i])


@njit(cache=True)
def reset(grid, ox, pos, start):
    """Put the robot back in its start configuration."""
    for i in range(pos.shape[0]):
        grid[pos[i, 0] + ox, pos[i, 1]] = 0
    pos[:] = start
    for i in range(pos.shape[0]):
        grid[pos[i, 0] + ox, pos[i, 1]] = i + 1


@njit(cache=True)
def local_rewards(pos, start):
    """R^i = x_T^i - x_0^i, each module's own horizontal displacement."""
    out = np.empty(pos.shape[0])
    for i in range(pos.shape[0]):
        out[i] = float(pos[i, 0] - start[i, 0])
    return out


@njit(cache=True)
def face_neighbours(grid, ox, pos, i, out):
    """Write the ids of ``i``'s face neighbours into ``out`` in ascending order; return n."""
    n = 0
    for k in (1, 3, 5, 7):
        m = occupant(grid, ox, pos[i, 0] + OFFSETS[k, 0], pos[i, 1] + OFFSETS[k, 1])
        if m >= 0:
            out[n] = m
            n += 1
    # insertion sort of at most 4 ids
    for a in range(1, n):
        v = out[a]
        b = a - 1
        while b >= 0 and out[b] > v:
            out[b + 1] = out[b]
            b -= 1
        out[b + 1] = v
    return n


@njit(cache=True)
def pair_partner(grid, ox, pos, i, phase):
    """Partner of ``i`` in phase 0..3 of a pairwise round, or -1 (MODEL.md, pairwise).

    Phases: horizontal edges from even x, from odd x, vertical from even y, from odd y.
    Python's floor modulo (Numba keeps it) makes -1 odd.
    """
    x, y = pos[i, 0], pos[i, 1]
    if phase < 2:
        lower = x % 2 == phase  # i is the left end of an edge of this class
        return occupant(grid, ox, x + 1, y) if lower else occupant(grid, ox, x - 1, y)
    lower = y % 2 == phase - 2
    return occupant(grid, ox, x, y + 1) if lower else occupant(grid, ox, x, y - 1)


def start_positions(width: int, height: int) -> np.ndarray:
    """The W x H rectangle with lower-left cell (0, 0); id = row * W + column."""
    ids = np.arange(width * height)
    return np.stack([ids % width, ids // width], axis=1).astype(np.int64)


def grid_for(pos: np.ndarray, steps: int) -> tuple[np.ndarray, int]:
    """A grid big enough that no module leaves it within ``steps`` moves."""
    pos = np.asarray(pos, dtype=np.int64)
    margin = steps + 2
    ox = margin - int(pos[:, 0].min())
    width = int(pos[:, 0].max() - pos[:, 0].min()) + 2 * margin + 1
    height = int(pos[:, 1].max()) + margin + 1
    grid = np.zeros((width, height), dtype=np.int64)
    grid[pos[:, 0] + ox, pos[:, 1]] = np.arange(1, len(pos) + 1)
    return grid, ox


def is_connected(pos: np.ndarray) -> bool:
    """4-connectivity of a whole configuration (for checks and tests)."""
    cells = {tuple(map(int, p)) for p in pos}
    if not cells:
        return True
    todo = [next(iter(cells))]
    seen = set(todo)
    while todo:
        x, y = todo.pop()
        for c in ((x + 1, y), (x - 1, y), (x, y + 1), (x, y - 1)):
            if c in cells and c not in seen:
                seen.add(c)
                todo.append(c)
    return len(seen) == len(cells)


def is_tethered(pos: np.ndarray) -> bool:
    return bool((np.asarray(pos)[:, 1] == 0).any())


class Lattice:
    """A robot configuration with the rules above, for the world server and tests."""

    def __init__(self, pos, steps: int = 0):
        self.pos = np.array(pos, dtype=np.int64).reshape(-1, 2)
        if len({tuple(p) for p in self.pos.tolist()}) != len(self.pos):
            raise ValueError("two modules share a cell")
        if (self.pos[:, 1] < 0).any():
            raise ValueError("a module is inside the wall (y < 0)")
        self.grid, self.ox = grid_for(self.pos, steps)
        self._nbr = np.empty(4, dtype=np.int64)

    @property
    def n(self) -> int:
        return len(self.pos)

    def observations(self) -> np.ndarray:
        out = np.empty(self.n, dtype=np.int64)
        observe_all(self.grid, self.ox, self.pos, out)
        return out

    def observation(self, i: int) -> int:
        return int(observation(self.grid, self.ox, self.pos[i, 0], self.pos[i, 1]))

    def is_legal(self, i: int, k: int) -> bool:
        return k == 0 or bool(move_is_legal(self.grid, self.ox, self.pos, i, k))

    def step(self, actions, order) -> np.ndarray:
        """Arbitrate one timestep; return which modules moved."""
        moved = np.zeros(self.n, dtype=np.bool_)
        arbitrate(self.grid, self.ox, self.pos, np.asarray(actions, dtype=np.int64),
                  np.asarray(order, dtype=np.int64), moved)
        return moved

    def neighbours(self, i: int) -> list[int]:
        n = face_neighbours(self.grid, self.ox, self.pos, i, self._nbr)
        return [int(v) for v in self._nbr[:n]]

    def partners(self, i: int) -> list[int]:
        return [int(pair_partner(self.grid, self.ox, self.pos, i, ph)) for ph in range(4)]
