"""Checkpoints and resume in one process: a run stopped anywhere, by a signal or by
kill -9, and resumed, is the same run as one never stopped, file for file; bad resumes
are refused by name and touch nothing."""
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from agreeswarm import RunConfig
from agreeswarm.files.checkpoint import NAME, Checkpoint, CheckpointError
from agreeswarm.engine.engine import Engine
from agreeswarm.engine.sim import simulate

SMALL = ["--modules", "6", "--shape", "3x2", "--steps", "8"]


def swarm(*args):
    """``swarm ARGS`` in this process (a second Python would spend a second loading Numba):
    its exit code and what it printed, as subprocess.run gives them."""
    import contextlib
    import io

    from agreeswarm.cli import main
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(list(args))
    return subprocess.CompletedProcess(args, code, out.getvalue(), err.getvalue())


def same_files(a, b):
    for f in ("curve.csv", "trace.jsonl"):
        assert (a / f).read_bytes() == (b / f).read_bytes(), f
    assert np.array_equal(np.load(a / "policies.npz")["theta"],
                          np.load(b / "policies.npz")["theta"])


@pytest.mark.parametrize("condition,agreement", [("agree-all", "neighbour-average"),
                                                 ("agree-all", "flood"),
                                                 ("centralized", "neighbour-average"),
                                                 ("agree-reward-step", "pairwise")])
def test_a_snapshot_inside_a_block_of_draws_goes_on_bit_for_bit(condition, agreement):
    cfg = RunConfig(modules=6, shape=(3, 2), steps=8, episodes=150, condition=condition,
                    agreement=agreement, seed=4)
    whole = [r.actions.copy() for r in Engine(cfg).episodes()]
    first = Engine(cfg)
    for r in first.episodes():
        if r.episode == 99:  # inside the block of episodes 64..127
            break
    state, arrays = first.snapshot()
    assert state["episode"] == 100 and state["block"] == 64
    second = Engine(cfg)
    second.restore(state, arrays)
    rest = [r.actions.copy() for r in second.episodes()]
    assert len(rest) == 50 and all(np.array_equal(a, b) for a, b in zip(whole[100:], rest))
    assert np.array_equal(second.theta, Engine(cfg).theta) is False  # it learned


def test_extending_a_finished_run_is_the_longer_run(tmp_path):
    cfg = dict(modules=6, shape=(3, 2), steps=8, condition="agree-all", seed=2)
    simulate(RunConfig(**cfg, episodes=300), tmp_path / "whole", trace=True)
    simulate(RunConfig(**cfg, episodes=130), tmp_path / "part", trace=True,
             checkpoint_every=50)
    res = simulate(RunConfig(**cfg, episodes=300), tmp_path / "part", resume=True)
    assert res.summary["episodes"] == 300 and res.summary["status"] == "complete"
    same_files(tmp_path / "whole", tmp_path / "part")


@pytest.mark.swarm  # a whole run in a process of its own: the slow tier
def test_kill_9_then_resume_is_the_same_run(tmp_path):
    args = [*SMALL, "--episodes", "3000", "--condition", "agree-reward", "--seed", "5",
            "--trace", "--quiet", "--checkpoint-every", "250"]
    whole = tmp_path / "whole"
    part = tmp_path / "part"
    p = subprocess.Popen([sys.executable, "-m", "agreeswarm.cli", "sim", *args, "--out",
                          str(part)], start_new_session=True, stdout=subprocess.DEVNULL,
                         stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while not (part / NAME).exists() or Checkpoint.load(part / NAME).episode < 750:
            assert time.monotonic() < deadline and p.poll() is None
            time.sleep(0.05)
    finally:
        os.killpg(p.pid, signal.SIGKILL)
        p.wait()
    at = Checkpoint.load(part / NAME).episode
    assert 750 <= at < 3000
    r = swarm("sim", "--resume", str(part), "--quiet")
    assert r.returncode == 0, r.stderr
    r = swarm("sim", *args, "--out", str(whole))
    assert r.returncode == 0, r.stderr
    same_files(whole, part)


def test_ctrl_c_stops_cleanly_with_a_checkpoint_and_resume_finishes(tmp_path):
    common = [*SMALL, "--condition", "dgaps", "--seed", "6", "--quiet"]
    args = [*common, "--episodes", "200000", "--checkpoint-every", "0"]
    out = tmp_path / "run"
    p = subprocess.Popen([sys.executable, "-m", "agreeswarm.cli", "sim", *args, "--out",
                          str(out)], start_new_session=True, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while not (out / "curve.csv").exists() or \
                len((out / "curve.csv").read_text().splitlines()) < 500:
            assert time.monotonic() < deadline and p.poll() is None
            time.sleep(0.05)
        os.kill(p.pid, signal.SIGINT)
        _, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
    assert p.returncode == 130 and "--resume" in err, err
    stopped = Checkpoint.load(out / NAME).episode
    curve_rows = len((out / "curve.csv").read_text().splitlines()) - 1
    assert curve_rows == stopped  # the checkpoint is at the last finished episode
    import json
    assert json.loads((out / "summary.json").read_text())["status"] == "interrupted"
    r = swarm("sim", "--resume", str(out), "--episodes", str(stopped + 300), "--quiet")
    assert r.returncode == 0, r.stderr
    r = swarm("sim", *common, "--episodes", str(stopped + 300), "--out", str(tmp_path / "whole"))
    assert r.returncode == 0, r.stderr
    assert (out / "curve.csv").read_bytes() == (tmp_path / "whole" / "curve.csv").read_bytes()


def _snapshot(d):
    return {p.name: p.read_bytes() for p in d.iterdir() if p.is_file()}


def test_bad_resumes_are_refused_by_name_and_touch_nothing(tmp_path):
    out = tmp_path / "run"
    r = swarm("sim", *SMALL, "--episodes", "100", "--seed", "1", "--quiet", "--out", str(out))
    assert r.returncode == 0, r.stderr
    before = _snapshot(out)
    r = swarm("sim", "--resume", str(out), "--seed", "2", "--alpha-start", "0.3")
    assert r.returncode == 2 and "seed (1 in the run, 2 given)" in r.stderr
    assert "alpha_start (0.1 in the run, 0.3 given)" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    r = swarm("sim", "--resume", str(out), "--episodes", "50")
    assert r.returncode == 2 and "checkpoint is at episode 100" in r.stderr
    r = swarm("sim", "--resume", str(out), "--out", str(tmp_path / "x"))
    assert r.returncode == 2 and "give no --out" in r.stderr
    assert _snapshot(out) == before
    data = bytearray((out / NAME).read_bytes())
    data[len(data) // 2] ^= 0xFF  # one flipped byte
    (out / NAME).write_bytes(bytes(data))
    before = _snapshot(out)
    r = swarm("sim", "--resume", str(out), "--episodes", "200")
    assert r.returncode == 2 and "is damaged" in r.stderr, r.stderr
    assert _snapshot(out) == before
    (out / NAME).write_bytes(b"not a checkpoint")
    r = swarm("sim", "--resume", str(out), "--episodes", "200")
    assert r.returncode == 2 and "is damaged" in r.stderr
    with pytest.raises(CheckpointError, match="does not exist"):
        Checkpoint.load(tmp_path / "nowhere.npz")


def test_ctrl_c_while_a_checkpoint_is_written_comes_after_it_whole(tmp_path, monkeypatch):
    """A SIGINT that lands inside the write (a module saving its state as swarm run
    stops) is a KeyboardInterrupt once the checkpoint is whole, not a traceback from
    inside the zip file with no checkpoint."""
    import agreeswarm.files.checkpoint as ck
    real = ck.np.savez

    def interrupted_savez(*args, **kw):
        os.kill(os.getpid(), signal.SIGINT)  # handled at the next bytecode: inside savez
        return real(*args, **kw)

    monkeypatch.setattr(ck.np, "savez", interrupted_savez)
    path = tmp_path / NAME
    # Python's own SIGINT handler, whatever an earlier test in this worker left
    old = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with pytest.raises(KeyboardInterrupt):
            Checkpoint(3, {"a": 1}, {"m": 2}, {"theta": np.arange(6.0)}).save(path)
    finally:
        signal.signal(signal.SIGINT, old)
    monkeypatch.setattr(ck.np, "savez", real)
    c = Checkpoint.load(path)
    assert c.episode == 3 and c.meta == {"m": 2}
    assert np.array_equal(c.arrays["theta"], np.arange(6.0))
    assert not path.with_name(path.name + ".tmp").exists()


def test_a_checkpoint_is_replaced_atomically(tmp_path):
    path = tmp_path / NAME
    Checkpoint(3, {"seed": 1}, {"x": 1}, {"theta": np.ones(4)}).save(path)
    Checkpoint(7, {"seed": 1}, {"x": 2}, {"theta": np.zeros(4)}).save(path)
    c = Checkpoint.load(path)
    assert c.episode == 7 and c.meta == {"x": 2} and not c.arrays["theta"].any()
    assert not list(tmp_path.glob("*.tmp"))
    assert c.differences({"seed": 1, "episodes": 9}) == []
    assert c.differences({"seed": 2}) == ["seed (1 in the run, 2 given)"]


@pytest.mark.parametrize("every,kept", [(0, [11, 12]), (5, [5, 6, 7, 8, 9, 10, 11, 12]),
                                        (3, [9, 10, 11, 12])])
def test_a_module_keeps_the_states_the_world_may_go_back_to(tmp_path, every, kept):
    """The episode under way (12, or 11 if the module has finished it and saved 12), and
    the world's last two checkpoints; with --checkpoint-every 0, only the first."""
    from agreeswarm.module_node.state import ModuleStates
    cfg = RunConfig(modules=2, shape=(2, 1), steps=2).resolved().to_dict()
    states = ModuleStates(tmp_path, 0)
    rng = np.random.default_rng(0)
    for e in range(13):
        states.save(e, "run", cfg, np.full((256, 9), float(e)), rng.bit_generator.state, every)
    assert states.episodes() == kept
    theta, _ = states.load(11)
    assert theta[0, 0] == 11.0
