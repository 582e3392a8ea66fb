"""Extending the tables: a new condition made of existing kinds runs in the engine and
in the swarm alike, and a kind that no code handles is refused when a run is
configured, by name."""
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

from agreeswarm.rules import conditions, schemes
from agreeswarm.rules.conditions import Condition
from agreeswarm.rules.config import ConfigError, RunConfig
from agreeswarm.rules.schemes import Family, Scheme
from swarmutil import SMALL, Group, assert_same_run, free_port, run, swarm_cmd, unique_name

PLUGINS = Path(__file__).parent / "plugins"
NAME = "common-reward-agreed-counts"


@pytest.fixture
def plugin_env(monkeypatch):
    """AGREESWARM_PLUGINS naming the throw-away condition, for this process and its
    children; the table is restored afterwards."""
    path = os.pathsep.join([str(PLUGINS), os.environ.get("PYTHONPATH", "")])
    monkeypatch.setenv("PYTHONPATH", path)
    monkeypatch.setenv("AGREESWARM_PLUGINS", "throwaway_condition")
    monkeypatch.syspath_prepend(str(PLUGINS))
    monkeypatch.setattr(conditions, "TABLE", dict(conditions.TABLE))
    monkeypatch.setattr(conditions, "_plugins", [])
    yield dict(os.environ)


@pytest.mark.swarm
def test_a_new_condition_runs_in_the_engine_and_the_swarm_alike(tmp_path, plugin_env):
    assert NAME in conditions.names()
    args = [*SMALL, "--episodes", "4", "--condition", NAME, "--seed", "21"]
    r = subprocess.run(swarm_cmd("sim", *args, "--trace", "--quiet", "--out",
                                 str(tmp_path / "sim")),
                       capture_output=True, text=True, timeout=300, env=plugin_env)
    assert r.returncode == 0, r.stderr
    with Group() as g:
        code, out, err = run(g, swarm_cmd(
            "run", *args, "--trace", "--quiet", "--out", str(tmp_path / "swarm"),
            "--listen", f"tcp/127.0.0.1:{free_port()}", "--name", unique_name()), timeout=120)
    assert code == 0, err
    assert_same_run(tmp_path / "swarm", tmp_path / "sim")
    # the row did what it says: every module's update used the true mean reward, and
    # the counts were agreed on (rounds ran), unlike common-reward
    from agreeswarm.files.outputs import read_curve, read_trace
    ends = [x for x in read_trace(tmp_path / "sim" / "trace.jsonl") if "end" in x]
    curve = read_curve(tmp_path / "sim" / "curve.csv")
    assert len(ends) == 4
    for x, used in zip(ends, curve["reward_used"]):
        assert np.isclose(used, np.mean(x["local_rewards"]), atol=1e-12)
    assert (curve["agreement_rounds"] > 0).all()


def test_a_reward_kind_without_code_is_refused_at_configuration(monkeypatch):
    monkeypatch.setattr(conditions, "REWARDS", (*conditions.REWARDS, "median"))
    monkeypatch.setattr(conditions, "TABLE", dict(conditions.TABLE))
    conditions.register(Condition("median-reward", "median", "own"))
    with pytest.raises(ConfigError, match=r"condition 'median-reward': reward 'median' has "
                                          r"no code in the engine"):
        RunConfig(condition="median-reward").resolved()


def test_a_counts_kind_without_code_is_refused_at_configuration(monkeypatch):
    monkeypatch.setattr(conditions, "COUNTS", (*conditions.COUNTS, "sampled"))
    monkeypatch.setattr(conditions, "TABLE", dict(conditions.TABLE))
    conditions.register(Condition("sampled-counts", "own", "sampled"))
    with pytest.raises(ConfigError, match=r"counts 'sampled' has no code in the engine"):
        RunConfig(condition="sampled-counts").resolved()


def test_a_scheme_family_without_code_is_refused_at_configuration(monkeypatch):
    monkeypatch.setitem(schemes.FAMILIES, "gossip", Family("gossip", "agree", None, None,
                                                           in_steps=False))
    monkeypatch.setattr(schemes, "TABLE", dict(schemes.TABLE))
    schemes.register(Scheme("push-sum", "gossip"))
    with pytest.raises(ConfigError, match=r"agreement 'push-sum': family 'gossip' has no "
                                          r"code in the engine"):
        RunConfig(agreement="push-sum").resolved()


def test_a_kind_the_engine_has_but_the_node_lacks_is_refused(monkeypatch):
    from agreeswarm.rules import inputs
    monkeypatch.delitem(inputs.COUNTS, "central")
    with pytest.raises(ConfigError, match=r"counts 'central' has no code in the module node"):
        RunConfig(condition="centralized").resolved()


def test_a_row_of_unknown_kinds_is_refused_where_it_is_written():
    with pytest.raises(conditions.ConditionError, match="reward 'median' is not one of"):
        Condition("x", "median", "own")
    with pytest.raises(schemes.SchemeError, match="family 'gossip' is not one of"):
        Scheme("x", "gossip")


def test_a_row_that_averages_theta_agrees_on_nothing_else():
    """An episode's end carries one list of links: an agreement's, or the lattice
    neighbours of the consensus step; and one shared table has nobody to average with."""
    for row in (dict(reward="agreed"), dict(counts="agreed", reward="agreed"),
                dict(reward="running", step_exchanges=2),
                dict(reward="mean", counts="central", shared_theta=True)):
        with pytest.raises(conditions.ConditionError, match="averaging theta takes neither"):
            Condition("x", **{"reward": "own", "counts": "own", **row}, average_theta=True)
    assert Condition("x", "mean", "own", average_theta=True).average_theta
    with pytest.raises(ConfigError, match="--theta-weights must be one of metropolis, mean"):
        RunConfig(condition="average-theta", theta_weights="median").resolved()


def test_unknown_names_are_refused_naming_the_choices():
    with pytest.raises(ConfigError, match="unknown condition 'agree-most'; choose one of "
                                          "dgaps, common-reward"):
        RunConfig(condition="agree-most").resolved()
    with pytest.raises(ConfigError, match="unknown agreement 'gossip'; choose one of "
                                          "neighbour-average"):
        RunConfig(agreement="gossip").resolved()


def test_a_plugin_that_cannot_be_imported_is_a_clear_error(tmp_path):
    env = {**os.environ, "AGREESWARM_PLUGINS": "no_such_plugin_here"}
    r = subprocess.run(swarm_cmd("sim", "--episodes", "2", "--out", str(tmp_path / "o")),
                       capture_output=True, text=True, timeout=120, env=env)
    assert r.returncode == 2
    assert "AGREESWARM_PLUGINS: cannot import 'no_such_plugin_here'" in r.stderr
    assert "Traceback" not in r.stderr
    assert not (tmp_path / "o").exists()
