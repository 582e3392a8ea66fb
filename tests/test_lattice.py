"""Moves, observations and the connected/tethered invariants (MODEL.md)."""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agreeswarm.rules.lattice import (OFFSETS, Lattice, is_connected, is_tethered, start_positions)

N, NE, E, SE, S, SW, W, NW = range(1, 9)


def legal(cells, mover, k):
    """Is the move of module ``mover`` (an index into ``cells``) into cell k legal?"""
    return Lattice(cells, steps=2).is_legal(mover, k)


# --- slides (face moves) -------------------------------------------------------------

def test_slide_along_a_module_below():
    # mover at (0,1) slides east over (0,0)-(1,0)
    assert legal([(0, 1), (0, 0), (1, 0)], 0, E)


def test_slide_along_modules_above():
    # mover at (0,0) slides east under (0,1)-(1,1): support on the other side
    assert legal([(0, 0), (0, 1), (1, 1)], 0, E)


def test_slide_needs_support_at_both_ends():
    # (1,0) missing: the mover would arrive touching nothing on that side
    assert not legal([(0, 1), (0, 0)], 0, E)


def test_wall_gives_no_support():
    # only the wall lies below the mover's path
    assert not legal([(0, 0), (0, 1)], 0, E)
    assert not legal([(0, 0), (1, 0)], 1, E)


def test_vertical_slide():
    # mover (1,0) slides north along (0,0)-(0,1)
    assert legal([(1, 0), (0, 0), (0, 1)], 0, N)
    assert legal([(0, 0), (1, 0), (1, 1)], 0, N)


# --- convex transitions (corner moves) ----------------------------------------------

def test_convex_move_around_north_pivot():
    # mover (0,0) turns NE around (0,1); the swept cell (1,0) is empty
    cells = [(0, 0), (0, 1), (-1, 1), (-1, 0)]
    assert legal(cells, 0, NE)


def test_convex_move_around_east_pivot():
    # mover (0,0) turns NE around (1,0); the swept cell (0,1) is empty
    assert legal([(0, 0), (1, 0)], 0, NE)


def test_convex_move_needs_exactly_one_pivot():
    assert not legal([(0, 0), (1, 0), (0, 1)], 0, NE)  # both faces full: swept cell blocked
    assert not legal([(0, 0), (-1, 0)], 0, NE)  # no pivot at all


def test_convex_moves_in_every_corner():
    # a single pivot east of the mover allows NE and SE (if above the wall)
    assert legal([(0, 1), (1, 1), (1, 0)], 0, NE)
    assert not legal([(0, 1), (1, 1), (1, 0)], 0, SE)  # SE target (1,0) occupied
    assert legal([(0, 1), (1, 1), (2, 1), (2, 0)], 0, SE)  # pivot E, swept S
    assert legal([(1, 1), (0, 1), (0, 0)], 0, NW)  # pivot W, swept N
    assert legal([(1, 1), (1, 0), (2, 0)], 0, SW)  # pivot S, swept W


# --- blocked, wall, connectivity, tether ---------------------------------------------

def test_blocked_target():
    assert not legal([(0, 1), (0, 0), (1, 0), (1, 1)], 0, E)


def test_wall_is_not_a_target():
    assert not legal([(0, 0), (1, 0)], 0, S)
    assert not legal([(0, 0), (1, 0)], 0, SE)


def test_move_that_disconnects_is_illegal():
    # the mover (1,1) holds (0,1) to the rest; sliding east would strand it
    assert not legal([(1, 1), (1, 0), (2, 0), (0, 1)], 0, E)
    # the same slide with nothing hanging on is legal
    assert legal([(1, 1), (1, 0), (2, 0)], 0, E)


def test_move_that_untethers_is_illegal():
    # mover (0,0) is the only module on the wall; NW around (0,1) leaves none there
    assert not legal([(0, 0), (0, 1), (1, 1)], 0, NW)
    # with (1,0) also on the wall, the same move is legal
    assert legal([(0, 0), (0, 1), (1, 1), (1, 0)], 0, NW)


def test_failed_move_stays_and_step_reports_moved():
    lat = Lattice([(0, 1), (0, 0), (1, 0)], steps=2)
    moved = lat.step([W, 0, 0], [0, 1, 2])  # W of (0,1): no support -> fails
    assert not moved.any() and lat.pos[0].tolist() == [0, 1]
    moved = lat.step([E, 0, 0], [0, 1, 2])
    assert moved.tolist() == [True, False, False] and lat.pos[0].tolist() == [1, 1]


def test_arbitration_order_decides_conflicts():
    # both top modules want (1,1)... only the first in order gets it
    cells = [(0, 1), (2, 1), (0, 0), (1, 0), (2, 0)]
    a = Lattice(cells, steps=2)
    moved = a.step([E, W, 0, 0, 0], [0, 1, 2, 3, 4])
    assert moved.tolist()[:2] == [True, False]
    b = Lattice(cells, steps=2)
    moved = b.step([E, W, 0, 0, 0], [1, 0, 2, 3, 4])
    assert moved.tolist()[:2] == [False, True]


# --- observations -------------------------------------------------------------------

def obs(cells, i=0):
    return Lattice(cells, steps=2).observation(i)


def test_observation_faces():
    assert obs([(0, 0)]) == 0  # the wall below does not show
    assert obs([(0, 0), (0, 1)]) == 1  # N: 2**0
    assert obs([(0, 1), (1, 1)]) == 4  # E: 2**2
    assert obs([(0, 1), (0, 0)]) == 16  # S: 2**4
    assert obs([(1, 0), (0, 0)]) == 64  # W: 2**6


def test_corner_confirmed_by_either_face():
    assert obs([(0, 0), (1, 0), (1, 1)]) == 4 + 2  # NE confirmed by E
    assert obs([(0, 0), (0, 1), (1, 1)]) == 1 + 2  # NE confirmed by N
    assert obs([(1, 0), (1, 1), (0, 1)]) == 1 + 128  # NW (k=8) confirmed by N (k=1)
    assert obs([(1, 1), (1, 0), (0, 0)]) == 16 + 32  # SW confirmed by S


def test_unconfirmed_corner_is_empty():
    assert obs([(0, 0), (1, 1)]) == 0
    assert obs([(1, 1), (0, 0), (2, 2), (0, 2), (2, 0)]) == 0  # four bare corners
    # a face that is not next to the corner does not confirm it
    assert obs([(1, 1), (1, 0), (0, 2)]) == 16


def test_start_rectangle_observations():
    pos = start_positions(5, 3)
    assert pos[7].tolist() == [2, 1]  # id = row * W + column
    o = Lattice(pos, steps=2).observations()
    assert o[7] == 255  # interior module sees everything
    assert o[0] == 1 + 2 + 4  # lower-left corner: N, NE, E
    assert o[14] == 16 + 32 + 64  # upper-right: S, SW, W


# --- invariants (property test) ------------------------------------------------------

@st.composite
def robots(draw):
    """A random connected, tethered configuration: grow a polyomino from the wall."""
    n = draw(st.integers(2, 12))
    cells = [(0, 0)]
    while len(cells) < n:
        x, y = draw(st.sampled_from(cells))
        dx, dy = draw(st.sampled_from([(1, 0), (-1, 0), (0, 1), (0, -1)]))
        c = (x + dx, y + dy)
        if c[1] >= 0 and c not in cells:
            cells.append(c)
    return cells


@settings(max_examples=75, deadline=None)
@given(robots(), st.integers(0, 2**32 - 1))
def test_invariants_hold_under_random_actions(cells, seed):
    rng = np.random.default_rng(seed)
    lat = Lattice(cells, steps=20)
    for _ in range(20):
        before = lat.pos.copy()
        actions = rng.integers(0, 9, len(cells))
        moved = lat.step(actions, rng.permutation(len(cells)))
        assert is_connected(lat.pos) and is_tethered(lat.pos)
        assert len({tuple(p) for p in lat.pos.tolist()}) == len(cells)
        assert (lat.pos[:, 1] >= 0).all()
        changed = (lat.pos != before).any(axis=1)
        assert (changed == moved).all()
        # a module that moved went exactly to the cell of its action
        for i in np.nonzero(moved)[0]:
            assert (lat.pos[i] - before[i]).tolist() == OFFSETS[actions[i]].tolist()
        # the grid and the positions agree
        assert (lat.grid > 0).sum() == len(cells)
        for i, (x, y) in enumerate(lat.pos):
            assert lat.grid[x + lat.ox, y] == i + 1


def test_two_modules_share_a_cell_is_refused():
    with pytest.raises(ValueError, match="share a cell"):
        Lattice([(0, 0), (0, 0)])
