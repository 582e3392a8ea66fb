"""The swarm and the engine are one learner: `swarm run` (a process per module, over
Zenoh) and `swarm sim` (one process) give the same run for every condition.

The integer fields of the traces are identical, rewards and theta agree within
1e-9 and the agreement rounds are the same, on every run; and what the engine predicts
the swarm sends (agreeswarm/engine/traffic.py) is what its processes counted.
"""
import numpy as np
import pytest

from swarmutil import SMALL, Group, assert_same_run, assert_same_traffic, free_port, run, sim, \
    summary, swarm_cmd, unique_name

pytestmark = pytest.mark.swarm  # every test here starts a swarm

CASES = [
    ("dgaps", "neighbour-average", 1, []),
    ("common-reward", "neighbour-average", 2, []),
    ("agree-reward-step", "neighbour-average", 3, []),
    ("agree-reward", "neighbour-average", 4, []),
    ("agree-all", "neighbour-average", 5, []),
    ("centralized", "neighbour-average", 6, []),
    # pairwise agreement: four phases a round, partners by edge class; the Eq. 6 setup
    ("agree-all", "pairwise", 7, ["--shared-init", "--alpha-scale", "1"]),
    ("agree-reward-step", "pairwise", 8, []),
    ("centralized", "neighbour-average", 9, ["--central-form", "sum"]),
    # flooding: exact agreement in a diameter of rounds, ended by the modules themselves
    # (agree-reward's flood: below, with MODEL.md's choices)
    ("agree-all", "flood", 11, []),
    ("agree-all", "flood-mean", 13, ["--shared-init", "--alpha-scale", "1"]),
    # MODEL.md's open choices, in the world server as in the engine
    ("agree-all", "neighbour-average", 14, ["--arbitration", "simultaneous", "--wall-support"]),
    ("agree-all", "pairwise", 15, ["--arbitration", "simultaneous-greedy", "--connectivity",
                                   "8", "--corners", "true"]),
    ("agree-reward", "flood", 16, ["--connectivity", "8", "--wall-support"]),
    ("dgaps", "neighbour-average", 17, ["--connectivity", "tether", "--init-scale", "0.5"]),
    # parameter averaging with the neighbours after the update (decentralized SGD): bit for
    # bit; its links are the lattice neighbours whatever the scheme
    ("average-theta", "flood", 18, []),
    ("average-theta", "pairwise", 19, ["--theta-weights", "mean", "--connectivity", "8"]),
]


@pytest.mark.parametrize("condition,agreement,seed,extra", CASES,
                         ids=[f"{c}-{a}{''.join(x[:1])}-{s}" for c, a, s, x in CASES])
def test_swarm_run_equals_sim(tmp_path, condition, agreement, seed, extra):
    args = [*SMALL, "--episodes", "4", "--condition", condition, "--agreement", agreement,
            "--seed", str(seed), *extra]
    sim(tmp_path / "sim", args)
    with Group() as g:
        code, out, err = run(g, swarm_cmd(
            "run", *args, "--trace", "--quiet", "--out", str(tmp_path / "swarm"),
            "--listen", f"tcp/127.0.0.1:{free_port()}", "--name", unique_name()), timeout=120)
    assert code == 0, err
    assert "4 episodes" in out
    assert_same_run(tmp_path / "swarm", tmp_path / "sim")
    assert_same_traffic(tmp_path / "swarm", tmp_path / "sim")
    if condition == "average-theta":  # the same arithmetic in the same order: no tolerance
        swarm, engine = (np.load(tmp_path / d / "policies.npz")["theta"] for d in ("swarm", "sim"))
        assert np.array_equal(swarm, engine)
    s = summary(tmp_path / "swarm")
    assert s["engine"] == "swarm" and s["status"] == "complete"
    assert s["bad_messages"]["total"] == 0 and s["missed_actions"] == 0
