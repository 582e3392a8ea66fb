"""The world server's bookkeeping, driven without a bus: which policies it takes when.

A module that dies after the last episode sends everyone back to the end of the run
(episode E, a new generation); the policies sent then are the run's."""
import pytest

from agreeswarm.bus import BadMessage, Keys
from agreeswarm.config import RunConfig
from agreeswarm.world_server.server import WorldServer

E, T = 4, 8


class NoBus:
    keys = Keys("unit")


def world(tmp_path) -> WorldServer:
    cfg = RunConfig(modules=6, shape=(3, 2), steps=T, episodes=E)
    return WorldServer(NoBus(), cfg, tmp_path)


def theta(src, g):
    return {"src": src, "g": g, "theta": bytes(8 * 256 * 9), "bad": {}}


def test_policies_are_taken_after_the_last_episode_ends(tmp_path):
    w = world(tmp_path)
    w.e, w.t = E - 1, T  # the last episode has ended
    w._on_theta(theta(0, 0), 0)
    assert set(w.thetas) == {0}
    with pytest.raises(BadMessage, match="a second one"):
        w._on_theta(theta(0, 0), 0)


def test_policies_are_refused_during_the_run(tmp_path):
    w = world(tmp_path)
    w.e, w.t = E - 1, T - 1  # the last episode's last step
    with pytest.raises(BadMessage, match="before the end of the run"):
        w._on_theta(theta(1, 0), 1)


def test_after_going_back_to_the_end_of_the_run_the_policies_sent_again_count(tmp_path):
    w = world(tmp_path)
    w.e, w.t = E - 1, T
    w._on_theta(theta(0, 0), 0)
    # module 3 dies before sending its policy: a new generation, everyone back to E
    w.g += 1
    w.thetas.clear()
    w.e = E  # as _assemble(E, ...) sets it
    w._on_theta(theta(0, 0), 0)  # the old generation's copy: late, not taken
    assert w.thetas == {} and w.bad.late == 1
    for i in range(6):
        w._on_theta(theta(i, 1), i)
    assert set(w.thetas) == set(range(6))
