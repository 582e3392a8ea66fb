"""Two run folders compared: the same run, or what differs."""
import json

import numpy as np

from agreeswarm import RunConfig, simulate
from agreeswarm.files.compare import differences

CFG = dict(modules=6, shape=(3, 2), steps=8, episodes=5, condition="agree-all")


def test_the_same_seed_is_the_same_run_and_another_differs(tmp_path):
    for name, seed in (("a", 1), ("b", 1), ("c", 2)):
        simulate(RunConfig(**CFG, seed=seed), out=tmp_path / name, trace=True)
    assert differences(tmp_path / "a", tmp_path / "b") == []
    diff = differences(tmp_path / "a", tmp_path / "c")
    assert diff and diff[0].startswith("trace.jsonl, episode 0 step 0")


def test_rounds_and_theta_are_compared(tmp_path):
    for name in ("a", "b"):
        simulate(RunConfig(**CFG, seed=1), out=tmp_path / name, trace=True)
    curve = (tmp_path / "b" / "curve.csv").read_text().splitlines()
    head, first = curve[0].split(","), curve[1].split(",")
    first[head.index("agreement_rounds")] = "999"
    curve[1] = ",".join(first)
    (tmp_path / "b" / "curve.csv").write_text("\n".join(curve) + "\n")
    assert differences(tmp_path / "a", tmp_path / "b") == ["curve.csv: agreement_rounds"]
    assert differences(tmp_path / "a", tmp_path / "b", rounds=False) == []
    theta = np.load(tmp_path / "b" / "policies.npz")["theta"]
    np.savez_compressed(tmp_path / "b" / "policies.npz", theta=theta + 1e-6)
    assert "policies.npz: theta" in differences(tmp_path / "a", tmp_path / "b", rounds=False)
    assert json.loads((tmp_path / "a" / "summary.json").read_text())["episodes"] == 5
