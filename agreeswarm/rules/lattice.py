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

from .codes import ACTION_NAMES  # noqa: F401 (and imported from here)
from .state import DEFAULT_PHYSICS, Physics, inlined_leaf, leaf

# Neighbourhood cells numbered clockwise from north (MODEL.md table); index 0 is "stay".
OFFSETS = np.array(
    [[0, 0], [0, 1], [1, 1], [1, 0], [1, -1], [0, -1], [-1, -1], [-1, 0], [-1, 1]],
    dtype=np.int64,
)
N_OBS = 256
N_ACT = 9


@njit(cache=True, inline='always')
def occupant(grid, ox, x, y):
    """Module id in cell (x, y), or -1. The wall (y < 0) holds no module."""
    gx = x + ox
    if y < 0 or gx < 0 or gx >= grid.shape[0] or y >= grid.shape[1]:
        return -1
    return grid[gx, y] - 1


@njit(cache=True, inline='always')
def occupied(grid, ox, x, y):
    return occupant(grid, ox, x, y) >= 0


@njit(cache=True, inline='always')
def held(grid, ox, x, y, wall_support):
    """Can a module hold on to cell (x, y)? A module there, or the wall if it supports."""
    return occupied(grid, ox, x, y) or (wall_support and y < 0)


@inlined_leaf
def observation(grid, ox, x, y, true_corners):
    """o = sum b_k 2**(k-1). A corner counts only when a face next to it is occupied,
    unless ``true_corners`` (the corners seen as they are)."""
    n, e = occupied(grid, ox, x, y + 1), occupied(grid, ox, x + 1, y)
    s, w = occupied(grid, ox, x, y - 1), occupied(grid, ox, x - 1, y)
    # corner k counts when faces k - 1 or k + 1 confirm it (scalars: this runs every
    # module-step, and an array here would be allocated each time)
    ne = occupied(grid, ox, x + 1, y + 1) and (true_corners or n or e)
    se = occupied(grid, ox, x + 1, y - 1) and (true_corners or e or s)
    sw = occupied(grid, ox, x - 1, y - 1) and (true_corners or s or w)
    nw = occupied(grid, ox, x - 1, y + 1) and (true_corners or w or n)
    return (n * 1 + ne * 2 + e * 4 + se * 8 + s * 16 + sw * 32 + w * 64 + nw * 128)


@leaf
def observe_all(grid, ox, pos, phys, out):
    for i in range(pos.shape[0]):
        out[i] = observation(grid, ox, pos[i, 0], pos[i, 1], phys.true_corners)


def _ring_tables() -> np.ndarray:
    """(2, 256) bool: for each occupancy of the 8 cells around a module (bit k - 1 for
    cell k), are the module's neighbours (faces; [1]: faces and corners) joined to each
    other through occupied cells of that ring alone?"""
    out = np.zeros((2, 256), dtype=np.bool_)
    for d, diag in enumerate((False, True)):
        for mask in range(256):
            ring = [k for k in range(1, 9) if mask >> (k - 1) & 1]
            nbrs = [k for k in ring if diag or k % 2 == 1]
            todo, seen = nbrs[:1], set(nbrs[:1])
            while todo:
                a = todo.pop()
                for b in ring:
                    dx, dy = abs(OFFSETS[a] - OFFSETS[b])
                    if b not in seen and (max(dx, dy) == 1 if diag else dx + dy == 1):
                        seen.add(b)
                        todo.append(b)
            out[d, mask] = all(k in seen for k in nbrs)
    return out


RING_JOINED = _ring_tables()


@inlined_leaf
def ring_mask(grid, ox, x, y):
    """The occupancy of the 8 cells around (x, y): bit k - 1 for cell k."""
    m = 0
    for k in range(1, 9):
        if occupied(grid, ox, x + OFFSETS[k, 0], y + OFFSETS[k, 1]):
            m |= 1 << (k - 1)
    return m


@inlined_leaf
def connected_without(grid, ox, pos, mover, diag, work):
    """Are all modules but ``mover`` (-1: none left out) connected to each other, through
    faces, or faces and corners when ``diag``? ``work``: int64 scratch of 2 N (a step
    of the world asks this for many moves: one allocation per step, not per search).

    With a mover, the robot must be connected on entry (MODEL.md's invariant): every other
    module then reaches one of the mover's neighbours, so the rest is connected when they
    are joined without the mover. Its ring of 8 cells decides that for most moves; for
    the others, a search from one neighbour that stops when it has met them all.
    """
    n = pos.shape[0]
    if n - (mover >= 0) <= 1:
        return True
    step = 1 if diag else 2  # faces only (1, 3, 5, 7), or corners too
    start, wanted = 0 if mover != 0 else 1, n - (mover >= 0)  # the modules to meet
    px, py = pos[max(mover, 0), 0], pos[max(mover, 0), 1]
    if mover >= 0 and RING_JOINED[1 if diag else 0, ring_mask(grid, ox, px, py)]:
        return True
    if mover >= 0:
        wanted = 0
        for k in range(1, 9, step):
            m = occupant(grid, ox, px + OFFSETS[k, 0], py + OFFSETS[k, 1])
            if m >= 0:
                start = m
                wanted += 1
    for j in range(n):  # work[j]: j was seen; work[n + t]: the stack
        work[j] = 0
    work[start] = 1
    work[n] = start
    top = met = 1  # the stack's size, the modules met
    while top > 0 and met < wanted:
        top -= 1
        j = work[n + top]
        for k in range(1, 9, step):
            m = occupant(grid, ox, pos[j, 0] + OFFSETS[k, 0], pos[j, 1] + OFFSETS[k, 1])
            if m >= 0 and m != mover and work[m] == 0:
                work[m] = 1
                work[n + top] = m
                top += 1
                dx, dy = abs(pos[m, 0] - px), abs(pos[m, 1] - py)  # a neighbour of the mover?
                if mover < 0 or (max(dx, dy) == 1 and (diag or dx + dy == 1)):
                    met += 1
    return met == wanted


@inlined_leaf
def tethered(pos, mover, qy):
    """Does some module touch the wall, ``mover`` counted at height ``qy``?"""
    if qy == 0:
        return True
    for j in range(pos.shape[0]):
        if j != mover and pos[j, 1] == 0:
            return True
    return False


@inlined_leaf
def _touches_another(grid, ox, i, x, y, diag):
    for k in range(1, 9, 1 if diag else 2):
        m = occupant(grid, ox, x + OFFSETS[k, 0], y + OFFSETS[k, 1])
        if m >= 0 and m != i:
            return True
    return False


@inlined_leaf
def move_is_legal(grid, ox, pos, i, k, phys, work):
    """MODEL.md's three conditions for module ``i`` moving into its cell ``k`` (1..8),
    under the world's choices ``phys`` (wall support, connectivity); ``work`` is
    connected_without's scratch."""
    px, py = pos[i, 0], pos[i, 1]
    qx, qy = px + OFFSETS[k, 0], py + OFFSETS[k, 1]
    wall = phys.wall_support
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
            if held(grid, ox, px + sx, py + sy, wall) and held(grid, ox, qx + sx, qy + sy, wall):
                ok = True
        if not ok:
            return False
    else:
        # convex transition around exactly one pivot; the other face cell is swept
        u = k - 1
        v = k + 1 if k < 8 else 1
        pu = held(grid, ox, px + OFFSETS[u, 0], py + OFFSETS[u, 1], wall)
        pv = held(grid, ox, px + OFFSETS[v, 0], py + OFFSETS[v, 1], wall)
        if pu == pv:
            return False
    # 3. the robot stays tethered to the wall, and (unless only the tether is kept) the
    #    rest stays connected while the mover holds on to its support or pivot
    if not tethered(pos, i, qy):
        return False
    if phys.connectivity == 0:
        return True
    diag = phys.connectivity == 8
    if wall and not _touches_another(grid, ox, i, qx, qy, diag):
        return False  # it held on to the wall only, and would arrive alone
    return connected_without(grid, ox, pos, i, diag, work)


@inlined_leaf
def _place(grid, ox, pos, i, x, y):
    grid[pos[i, 0] + ox, pos[i, 1]] = 0
    pos[i, 0], pos[i, 1] = x, y
    grid[x + ox, y] = i + 1


@inlined_leaf
def move(grid, ox, pos, i, k, phys, work):
    """Try module ``i``'s action ``k``; return True when its cell changed."""
    if k <= 0 or not move_is_legal(grid, ox, pos, i, k, phys, work):
        return False
    _place(grid, ox, pos, i, pos[i, 0] + OFFSETS[k, 0], pos[i, 1] + OFFSETS[k, 1])
    return True


@leaf
def valid(grid, ox, pos, phys, work):
    """The invariants of the whole configuration: tethered, and connected unless only the
    tether is kept (``work``: connected_without's scratch)."""
    if not tethered(pos, -1, -1):
        return False
    return phys.connectivity == 0 or connected_without(grid, ox, pos, -1,
                                                       phys.connectivity == 8, work)


SEQUENTIAL, SIMULTANEOUS, SIMULTANEOUS_GREEDY = 0, 1, 2  # Physics.arbitration


@njit(cache=True)
def arbitrate(grid, ox, pos, actions, order, moved, phys):
    """Apply one timestep's actions (MODEL.md, a timestep). An action < 1 (stay, or a
    missed deadline) leaves the module where it is.

    sequential: one module at a time in ``order``, each move checked at its turn.
    simultaneous: every move checked against the configuration at the start of the
    step; moves into the same cell fail; if the moves together break an invariant,
    every move of the step fails. simultaneous-greedy: the same checks, then the moves
    are made one by one in ``order`` while the configuration stays valid.
    """
    n = pos.shape[0]
    arbitrate_into(grid, ox, pos, actions, order, moved, phys, np.empty(2 * n, np.int64),
                   np.empty(n, np.bool_), np.empty((n, 2), np.int64), np.empty(n, np.bool_),
                   np.empty((n, 2), np.int64))


@leaf
def arbitrate_into(grid, ox, pos, actions, order, moved, phys, work, go, to, clash, start):
    """arbitrate, given its scratch: ``work`` and what arbitrate allocates beside it."""
    n = pos.shape[0]
    if phys.arbitration == SEQUENTIAL:
        for t in range(order.shape[0]):
            i = order[t]
            moved[i] = move(grid, ox, pos, i, actions[i], phys, work)
        return
    for i in range(n):
        moved[i] = go[i] = clash[i] = False
        start[i, 0], start[i, 1] = pos[i, 0], pos[i, 1]
        k = actions[i]
        if k > 0 and move_is_legal(grid, ox, pos, i, k, phys, work):
            go[i] = True
            to[i, 0], to[i, 1] = pos[i, 0] + OFFSETS[k, 0], pos[i, 1] + OFFSETS[k, 1]
    for i in range(n):
        for j in range(i + 1, n):
            if go[i] and go[j] and to[i, 0] == to[j, 0] and to[i, 1] == to[j, 1]:
                clash[i] = clash[j] = True
    if phys.arbitration == SIMULTANEOUS:
        for i in range(n):  # targets were empty at the start: no mover meets another
            if go[i] and not clash[i]:
                _place(grid, ox, pos, i, to[i, 0], to[i, 1])
                moved[i] = True
        if not valid(grid, ox, pos, phys, work):
            for i in range(n):
                if moved[i]:
                    _place(grid, ox, pos, i, start[i, 0], start[i, 1])
                    moved[i] = False
        return
    for t in range(order.shape[0]):
        i = order[t]
        if go[i] and not clash[i]:
            _place(grid, ox, pos, i, to[i, 0], to[i, 1])
            if valid(grid, ox, pos, phys, work):
                moved[i] = True
            else:
                _place(grid, ox, pos, i, start[i, 0], start[i, 1])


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


@leaf
def neighbours(grid, ox, pos, i, out, diag):
    """Write the ids of ``i``'s neighbours (face, or face and corner when ``diag``) into
    ``out`` in ascending order; return how many."""
    n = 0
    for k in range(1, 9, 1 if diag else 2):
        m = occupant(grid, ox, pos[i, 0] + OFFSETS[k, 0], pos[i, 1] + OFFSETS[k, 1])
        if m >= 0:
            out[n] = m
            n += 1
    # insertion sort of at most 8 ids
    for a in range(1, n):
        v = out[a]
        b = a - 1
        while b >= 0 and out[b] > v:
            out[b + 1] = out[b]
            b -= 1
        out[b + 1] = v
    return n


# a pairwise phase per class of lattice edge: (dx, dy) of the edge, the coordinate whose
# parity names the lower end (0: x, 1: y), and that parity
PAIR_CLASSES = np.array([[1, 0, 0, 0], [1, 0, 0, 1], [0, 1, 1, 0], [0, 1, 1, 1],
                         [1, 1, 0, 0], [1, 1, 0, 1], [1, -1, 0, 0], [1, -1, 0, 1]],
                        dtype=np.int64)


@leaf
def pair_partner(grid, ox, pos, i, phase):
    """Partner of ``i`` in a phase of a pairwise round, or -1 (MODEL.md, pairwise).

    Phases 0-3: horizontal edges from even x, from odd x, vertical from even y, from
    odd y; with 8-connectivity also 4-7: the diagonal edges to the north-east from even
    x, from odd x, and to the south-east likewise. Python's floor modulo (Numba keeps
    it) makes -1 odd.
    """
    dx, dy, axis, parity = PAIR_CLASSES[phase]
    lower = pos[i, axis] % 2 == parity  # i is the lower end of an edge of this class
    if lower:
        return occupant(grid, ox, pos[i, 0] + dx, pos[i, 1] + dy)
    return occupant(grid, ox, pos[i, 0] - dx, pos[i, 1] - dy)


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


def is_connected(pos: np.ndarray, diag: bool = False) -> bool:
    """4-connectivity (8 with ``diag``) of a whole configuration (for checks and tests)."""
    cells = {tuple(map(int, p)) for p in pos}
    if not cells:
        return True
    todo = [next(iter(cells))]
    seen = set(todo)
    steps = [tuple(OFFSETS[k]) for k in range(1, 9, 1 if diag else 2)]
    while todo:
        x, y = todo.pop()
        for c in ((x + dx, y + dy) for dx, dy in steps):
            if c in cells and c not in seen:
                seen.add(c)
                todo.append(c)
    return len(seen) == len(cells)


def is_tethered(pos: np.ndarray) -> bool:
    return bool((np.asarray(pos)[:, 1] == 0).any())


class Lattice:
    """A robot configuration with the rules above, for the world server and tests."""

    def __init__(self, pos, steps: int = 0, phys: Physics = DEFAULT_PHYSICS):
        self.pos = np.array(pos, dtype=np.int64).reshape(-1, 2)
        if len({tuple(p) for p in self.pos.tolist()}) != len(self.pos):
            raise ValueError("two modules share a cell")
        if (self.pos[:, 1] < 0).any():
            raise ValueError("a module is inside the wall (y < 0)")
        self.grid, self.ox = grid_for(self.pos, steps)
        self.phys = phys
        self._nbr = np.empty(8, dtype=np.int64)

    @property
    def n(self) -> int:
        return len(self.pos)

    def observations(self) -> np.ndarray:
        out = np.empty(self.n, dtype=np.int64)
        observe_all(self.grid, self.ox, self.pos, self.phys, out)
        return out

    def observation(self, i: int) -> int:
        return int(observation(self.grid, self.ox, self.pos[i, 0], self.pos[i, 1],
                               self.phys.true_corners))

    def is_legal(self, i: int, k: int) -> bool:
        return k == 0 or bool(move_is_legal(self.grid, self.ox, self.pos, i, k, self.phys,
                                            np.empty(2 * self.n, np.int64)))

    def step(self, actions, order) -> np.ndarray:
        """Arbitrate one timestep; return which modules moved."""
        moved = np.zeros(self.n, dtype=np.bool_)
        arbitrate(self.grid, self.ox, self.pos, np.asarray(actions, dtype=np.int64),
                  np.asarray(order, dtype=np.int64), moved, self.phys)
        return moved

    def valid(self) -> bool:
        return bool(valid(self.grid, self.ox, self.pos, self.phys, np.empty(2 * self.n, np.int64)))

    def neighbours(self, i: int) -> list[int]:
        n = neighbours(self.grid, self.ox, self.pos, i, self._nbr, self.phys.connectivity == 8)
        return [int(v) for v in self._nbr[:n]]

    def partners(self, i: int) -> list[int]:
        phases = 8 if self.phys.connectivity == 8 else 4
        return [int(pair_partner(self.grid, self.ox, self.pos, i, ph)) for ph in range(phases)]
