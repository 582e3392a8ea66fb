"""swarm eval: test episodes, the gait/stuck criterion, the Fig. 3a measurement."""
import json

import numpy as np
import pytest

from agreeswarm import RunConfig
from agreeswarm.rules.agreement import limit_weights
from agreeswarm.cli import main
from agreeswarm.engine.evaluate import (agreed_reward, classify, episode_draws, evaluate_policies,
                                        mean_face_neighbours, run_test_episode)
from agreeswarm.rules.lattice import Lattice, start_positions
from agreeswarm.files.outputs import write_config, write_json, write_policies
from agreeswarm.rules import streams


def rule(o):
    """A hand-written eastward gait: climb the back face, slide over the top, go down
    the front. Bits of o: N, NE, E, SE, S, SW, W, NW (MODEL.md numbering)."""
    n, ne, e, se, s, sw, w, nw = [(o >> b) & 1 for b in range(8)]
    if not w and e and not n:
        return 1 if ne else 2  # slide north along the east neighbour, or roll over it
    if not n and s and not e:
        return 3 if se else 4  # slide east along the top, or roll down the front corner
    if not e and w and not s and sw:
        return 5  # slide down the front face
    return 0


def policy(modules, action_of, strength=20.0):
    th = np.zeros((256, 9))
    for o in range(256):
        th[o, action_of(o)] = strength
    return np.repeat(th[None], modules, axis=0)


CFG = RunConfig(modules=15, condition="centralized", episodes=100, seed=0)


def test_a_robot_that_stays_put_is_stuck():
    res = evaluate_policies(policy(15, lambda o: 0), CFG, tests=3)
    assert res["stuck"] == 3 and res["gaits"] == 0
    for t in res["per_test"]:
        assert t["com_final"] == 0.0 and t["advance_last_window"] == 0.0
        assert t["reward_T"] == 0.0 and t["agreed_T"] == 0.0


def test_a_policy_that_walks_is_a_gait():
    res = evaluate_policies(policy(15, rule), CFG, tests=3)
    assert res["gaits"] == 3 and res["stuck"] == 0
    assert res["length"] == 150 and res["window"] == 50
    for t in res["per_test"]:
        assert t["advance_last_window"] >= 1.0
        assert t["com_final"] > 10


def test_walker_that_stops_is_stuck_and_options_change_the_verdict():
    # walks for a while, then every module stays: stuck over the last T, but a gait when
    # the window covers the walking part
    com = np.concatenate([np.linspace(0, 8, 101), np.full(50, 8.0)])
    assert classify(com, 50) is True
    assert classify(com, 100) is False
    assert classify(com, 50, min_advance=0.0) is False
    assert classify(np.linspace(0, 0.99, 51), 50) is True
    assert classify(np.linspace(0, 1.0, 51), 50) is False


def test_test_draws_follow_the_stream_docstring():
    u, order = episode_draws(7, 2, 15, 4)
    rng = streams.test_episode(7, 2)
    for t in range(4):
        assert np.array_equal(order[t], rng.permutation(15))
        assert np.array_equal(u[t], rng.random(15))


def test_rollout_matches_the_lattice_rules_step_by_step():
    rng = np.random.default_rng(0)
    theta = rng.normal(size=(15, 256, 9))
    ep = run_test_episode(theta, CFG, 1, length=30, beta=1.0)
    u, order = episode_draws(CFG.seed, 1, 15, 30)
    lat = Lattice(start_positions(5, 3), steps=30)
    for t in range(30):
        assert np.array_equal(lat.pos, ep.positions[t])
        obs = lat.observations()
        assert np.array_equal(obs, ep.observations[t])
        acts = []
        for i in range(15):  # MODEL.md: the first a with u < cumsum(pi)
            z = theta[i, obs[i]] - theta[i, obs[i]].max()
            p = np.exp(z) / np.exp(z).sum()
            acts.append(int(np.argmax(u[t, i] < np.cumsum(p))))
        assert acts == ep.actions[t].tolist()
        moved = lat.step(acts, order[t])
        assert np.array_equal(moved, ep.moved[t])
    assert np.array_equal(lat.pos, ep.positions[30])


def test_agreed_reward_is_the_neighbour_weighted_mean():
    # an arm: modules 0-3 in a row on the wall, 4-5 standing up from module 3
    pos = np.array([[0, 0], [1, 0], [2, 0], [3, 0], [3, 1], [3, 2]])
    R = np.array([0.0, 0.0, 0.0, 0.0, 3.0, 5.0])
    value, rounds = agreed_reward(pos, R, tol=1e-12, max_rounds=5000)
    lat = Lattice(pos)
    w = limit_weights([len(lat.neighbours(i)) for i in range(6)])
    assert value == pytest.approx(float(w @ R), abs=1e-9)
    assert value < R.mean()  # the weakly connected, rewarded modules count least
    assert rounds > 1


def test_mean_face_neighbours():
    pos = start_positions(5, 3)[None]
    # 5x3: 2 * (4 * 3 + 5 * 2) = 44 neighbour links seen from both sides, / 15 modules
    assert mean_face_neighbours(pos)[0] == pytest.approx(44 / 15)


def _hand_run(tmp_path, theta, cfg):
    d = tmp_path / "run"
    d.mkdir()
    write_config(d, cfg.resolved().to_dict(), engine="hand-built")
    write_policies(d, theta)
    write_json(d / "summary.json", {"episodes": cfg.episodes})
    return d


def test_eval_command_writes_json_and_prints_summary(tmp_path, capsys):
    d = _hand_run(tmp_path, policy(15, rule), CFG)
    assert main(["eval", str(d), "--tests", "2"]) == 0
    out = capsys.readouterr().out
    assert "0 stuck, 2 gaits" in out
    res = json.loads((d / "eval.json").read_text())
    assert res["tests"] == 2 and res["gaits"] == 2 and len(res["per_test"]) == 2
    assert res["beta"] == pytest.approx(1.0 + 2.0 * 99 / CFG.beta_episodes)  # the final beta
    assert main(["eval", str(d), "--tests", "1", "--length", "20", "--window", "5",
                 "--min-advance", "100", "--beta", "3", "--json", str(tmp_path / "e.json"),
                 "--quiet"]) == 0
    res = json.loads((tmp_path / "e.json").read_text())
    assert res["stuck"] == 1 and res["length"] == 20 and res["beta"] == 3.0


def test_eval_bad_arguments_exit_2(tmp_path, capsys):
    assert main(["eval", str(tmp_path / "nope")]) == 2
    assert "is not a folder" in capsys.readouterr().err
    assert main(["eval", str(tmp_path)]) == 2
    assert "not a finished run folder" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:
        main(["eval", str(tmp_path), "--tests", "0"])
    assert e.value.code == 2


def test_eval_help_states_the_criterion(capsys):
    with pytest.raises(SystemExit):
        main(["eval", "--help"])
    out = " ".join(capsys.readouterr().out.split())
    assert "3T steps" in out and "less than 1 cell" in out and "last T steps" in out
