"""MODEL.md's open choices as settings: each variant of the moves and observations on
hand-drawn configurations, and a property test that every variant keeps its own
invariants. The defaults are the rules of test_lattice.py."""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agreeswarm import RunConfig
from agreeswarm.rules.config import ConfigError
from agreeswarm.rules.lattice import (OFFSETS, SIMULTANEOUS, SIMULTANEOUS_GREEDY, Lattice,
                                      is_connected, is_tethered)
from agreeswarm.rules.state import Physics

N, NE, E, SE, S, SW, W, NW = range(1, 9)
WALL = Physics(wall_support=True)
CORNERS = Physics(true_corners=True)
EIGHT = Physics(connectivity=8)
TETHER = Physics(connectivity=0)
SIM = Physics(arbitration=SIMULTANEOUS)
GREEDY = Physics(arbitration=SIMULTANEOUS_GREEDY)


def legal(cells, mover, k, phys=Physics()):
    return Lattice(cells, steps=2, phys=phys).is_legal(mover, k)


# --- wall support: slides along the wall ------------------------------------------------

# module 0 at (1,0) under an arch from (0,0) to (3,0); (1,1) and (2,1) are empty
ARCH = [(1, 0), (0, 0), (0, 1), (0, 2), (1, 2), (2, 2), (3, 2), (3, 1), (3, 0)]


def test_the_wall_holds_a_slide_only_when_it_supports():
    # sliding E to (2,0): nothing above the path, the wall below; it arrives beside (3,0)
    assert not legal(ARCH, 0, E)
    assert legal(ARCH, 0, E, WALL)


def test_a_slide_along_the_wall_may_not_leave_the_robot():
    row = [(0, 0), (1, 0), (2, 0)]  # the east end slides E along the wall, to nobody
    assert not legal(row, 2, E) and not legal(row, 2, E, WALL)


# --- corners seen as they are -----------------------------------------------------------

def test_true_corners_see_an_unconfirmed_corner():
    cells = [(0, 0), (1, 1)]  # NE of module 0, with neither face next to it occupied
    assert Lattice(cells, 2).observation(0) == 0
    assert Lattice(cells, 2, CORNERS).observation(0) == 2  # NE: 2**1
    four = [(1, 1), (0, 0), (2, 2), (0, 2), (2, 0)]
    assert Lattice(four, 2, CORNERS).observation(0) == 2 + 8 + 32 + 128


# --- connectivity: through corners, or the tether only ---------------------------------

def test_eight_connectivity_joins_modules_at_a_corner():
    cells = [(1, 1), (1, 0), (2, 0), (2, 2)]  # (2,2) touches (1,1) at a corner only
    assert not Lattice(cells, 2).valid() and Lattice(cells, 2, EIGHT).valid()
    # (1,0) turns NE around (1,1): (0,0) and (1,1) are left touching at a corner
    stair = [(0, 0), (1, 0), (1, 1)]
    assert not legal(stair, 1, NE) and legal(stair, 1, NE, EIGHT)


def test_eight_connectivity_makes_corner_neighbours_agreement_neighbours():
    cells = [(0, 0), (1, 0), (1, 1), (2, 2)]
    assert Lattice(cells, 2).neighbours(2) == [1]
    assert Lattice(cells, 2, EIGHT).neighbours(2) == [0, 1, 3]
    assert len(Lattice(cells, 2).partners(0)) == 4
    partners = Lattice(cells, 2, EIGHT).partners(2)  # (1,1): NE edge from odd x is phase 5
    assert len(partners) == 8 and partners[5] == 3 and partners[4] == 0


def test_the_tether_alone_lets_the_robot_split():
    cells = [(1, 1), (1, 0), (2, 0), (0, 1)]  # module 0 holds (0,1) to the rest
    assert not legal(cells, 0, E)
    assert legal(cells, 0, E, TETHER)
    assert not legal([(0, 0), (0, 1), (1, 1)], 0, NW, TETHER)  # it would untether


def test_tether_is_refused_for_conditions_that_agree():
    RunConfig(condition="dgaps", connectivity="tether").resolved()
    RunConfig(condition="centralized", connectivity="tether").resolved()
    for cond in ("agree-reward", "agree-all", "agree-reward-step"):
        with pytest.raises(ConfigError, match="tether may split the robot"):
            RunConfig(condition=cond, connectivity="tether").resolved()


# --- simultaneous arbitration -----------------------------------------------------------

def test_simultaneous_moves_into_one_cell_all_fail():
    cells = [(0, 1), (2, 1), (0, 0), (1, 0), (2, 0)]  # both top modules slide to (1,1)
    assert legal(cells, 0, E) and legal(cells, 1, W)
    for phys in (SIM, GREEDY):
        lat = Lattice(cells, 2, phys)
        assert not lat.step([E, W, 0, 0, 0], [0, 1, 2, 3, 4]).any()
        assert lat.pos.tolist() == [list(c) for c in cells]


# A at (0,2) slides E along (0,1)-B; B at (1,1) slides E along (1,0)-(2,0)
PAIR = [(0, 2), (1, 1), (0, 0), (1, 0), (2, 0), (0, 1)]
BRIDGE = PAIR + [(3, 0), (3, 1), (3, 2), (2, 2)]  # and (2,2) waits beside A's target
BOTH = [E, E] + [0] * 8


def test_simultaneous_moves_are_checked_against_the_start():
    seq = Lattice(BRIDGE, 2)
    moved = seq.step(BOTH, [1, 0, *range(2, 10)])  # B first: A has lost its support
    assert moved[1] and not moved[0]
    sim = Lattice(BRIDGE, 2, SIM)
    moved = sim.step(BOTH, [1, 0, *range(2, 10)])
    assert moved[0] and moved[1] and sim.pos[0].tolist() == [1, 2] and sim.valid()


def test_simultaneous_moves_that_break_the_robot_together_all_fail():
    lat = Lattice(PAIR, 2)
    assert lat.is_legal(0, E) and lat.is_legal(1, E)  # each is legal alone
    sim = Lattice(PAIR, 2, SIM)
    assert not sim.step(BOTH[:6], [0, 1, 2, 3, 4, 5]).any()  # A would end alone


def test_greedy_keeps_the_moves_that_stay_valid_in_its_order():
    a_first = Lattice(PAIR, 2, GREEDY)
    assert a_first.step(BOTH[:6], [0, 1, 2, 3, 4, 5]).tolist()[:2] == [True, False]
    b_first = Lattice(PAIR, 2, GREEDY)
    assert b_first.step(BOTH[:6], [1, 0, 2, 3, 4, 5]).tolist()[:2] == [False, True]
    assert a_first.valid() and b_first.valid()


# --- every variant keeps its own invariants ---------------------------------------------

@st.composite
def robots(draw):
    n = draw(st.integers(2, 12))
    cells = [(0, 0)]
    while len(cells) < n:
        x, y = draw(st.sampled_from(cells))
        dx, dy = draw(st.sampled_from([(1, 0), (-1, 0), (0, 1), (0, -1)]))
        c = (x + dx, y + dy)
        if c[1] >= 0 and c not in cells:
            cells.append(c)
    return cells


PHYSICS = [Physics(arbitration=a, wall_support=w, true_corners=c, connectivity=k)
           for a in (0, 1, 2) for w in (False, True) for c in (False, True) for k in (4, 8, 0)]


@settings(max_examples=100, deadline=None)
@given(robots(), st.integers(0, 2**32 - 1), st.sampled_from(PHYSICS))
def test_every_variant_keeps_its_invariants(cells, seed, phys):
    rng = np.random.default_rng(seed)
    lat = Lattice(cells, steps=20, phys=phys)
    for _ in range(20):
        before = lat.pos.copy()
        actions = rng.integers(0, 9, len(cells))
        moved = lat.step(actions, rng.permutation(len(cells)))
        assert is_tethered(lat.pos)
        if phys.connectivity:
            assert is_connected(lat.pos, diag=phys.connectivity == 8)
        assert len({tuple(p) for p in lat.pos.tolist()}) == len(cells)
        assert (lat.pos[:, 1] >= 0).all()
        assert ((lat.pos != before).any(axis=1) == moved).all()
        for i in np.nonzero(moved)[0]:
            assert (lat.pos[i] - before[i]).tolist() == OFFSETS[actions[i]].tolist()
        for i, (x, y) in enumerate(lat.pos):
            assert lat.grid[x + lat.ox, y] == i + 1
        assert (lat.grid > 0).sum() == len(cells)
