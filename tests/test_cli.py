"""The `swarm sim` command: its outputs, its errors, its help."""
import csv
import json
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from agreeswarm.cli import build_parser, main
from agreeswarm.files.outputs import CURVE_COLUMNS, read_trace

SMALL = ["--modules", "6", "--shape", "3x2", "--steps", "10", "--episodes", "25", "--quiet"]


def swarm(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "agreeswarm.cli", *args], capture_output=True,
                          text=True, cwd=cwd, timeout=300)


def test_sim_writes_every_output_well_formed(tmp_path):
    out = tmp_path / "run"
    r = swarm("sim", *SMALL, "--condition", "agree-all", "--seed", "3", "--trace",
              "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert {p.name for p in out.iterdir()} == {"config.json", "summary.json", "curve.csv",
                                               "curve.png", "policies.npz", "trace.jsonl",
                                               "checkpoint.npz"}
    conf = json.loads((out / "config.json").read_text())
    assert conf["modules"] == 6 and conf["shape"] == [3, 2] and conf["steps"] == 10
    assert conf["seed"] == 3 and conf["condition"] == "agree-all"
    prov = conf["provenance"]
    for k in ("version", "git_commit", "numpy", "numba", "zenoh", "python"):
        assert k in prov
    summary = json.loads((out / "summary.json").read_text())
    for k in ("episodes", "final_com_displacement", "agreement_rounds_mean", "wall_time_s",
              "episodes_per_second"):
        assert k in summary
    assert summary["episodes"] == 25
    with open(out / "curve.csv") as f:
        rows = list(csv.DictReader(f))
    assert tuple(rows[0]) == CURVE_COLUMNS and len(rows) == 25
    assert [int(r["episode"]) for r in rows] == list(range(25))
    assert all(int(r["agreement_rounds"]) >= 1 for r in rows)
    assert (out / "curve.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    theta = np.load(out / "policies.npz")["theta"]
    assert theta.shape == (6, 256, 9) and np.isfinite(theta).all()
    trace = read_trace(out / "trace.jsonl")
    assert len(trace) == 25 * (10 + 1)
    step, end = trace[0], trace[10]
    assert set(step) == {"episode", "t", "positions", "observations", "actions", "order", "moved"}
    assert step["episode"] == 0 and step["t"] == 0 and len(step["positions"]) == 6
    assert sorted(step["order"]) == list(range(6))
    assert end["end"] is True and set(end) == {"episode", "end", "positions", "local_rewards",
                                               "rewards"}
    com = np.mean(end["local_rewards"])
    assert float(rows[0]["com_displacement"]) == pytest.approx(com)
    # moved is true exactly when the module's cell changed
    for a, b in zip(trace[:9], trace[1:10]):
        changed = [pa != pb for pa, pb in zip(a["positions"], b["positions"])]
        assert changed == a["moved"]


def test_same_seed_gives_identical_curve_and_trace(tmp_path):
    for name in ("a", "b", "c"):
        seed = "9" if name != "c" else "10"
        assert main(["sim", *SMALL, "--condition", "agree-reward", "--seed", seed, "--trace",
                     "--out", str(tmp_path / name)]) == 0
    read = lambda n, f: (tmp_path / n / f).read_text()  # noqa: E731
    assert read("a", "curve.csv") == read("b", "curve.csv")
    assert read("a", "trace.jsonl") == read("b", "trace.jsonl")
    assert read("a", "trace.jsonl") != read("c", "trace.jsonl")


def test_config_file_and_flags_override_it(tmp_path):
    conf = tmp_path / "c.toml"
    conf.write_text('condition = "dgaps"\nepisodes = 12\nseed = 4\nalpha-start = 0.5\n')
    assert main(["sim", *SMALL[:6], "--quiet", "--config", str(conf), "--seed", "8",
                 "--out", str(tmp_path / "r")]) == 0
    c = json.loads((tmp_path / "r" / "config.json").read_text())
    assert (c["condition"], c["episodes"], c["seed"], c["alpha_start"]) == ("dgaps", 12, 8, 0.5)


LAUNCH_FILES = sorted((Path(__file__).parent.parent / "launch").glob("*.toml"))


@pytest.mark.parametrize("launch", LAUNCH_FILES, ids=[f.stem for f in LAUNCH_FILES])
def test_sim_reads_every_launch_file_passing_over_the_swarm_keys(tmp_path, launch):
    assert main(["sim", "--config", str(launch), "--episodes", "2", "--quiet", "--out",
                 str(tmp_path / "r")]) == 0
    c = json.loads((tmp_path / "r" / "config.json").read_text())
    toml = tomllib.loads(launch.read_text())
    assert c["condition"] == toml["condition"] and c["agreement"] == toml["agreement"]
    assert "name" not in c


@pytest.mark.parametrize("args, needle", [
    (["--modules", "7", "--shape", "5x3"], "--modules 7 does not match --shape 5x3"),
    (["--modules", "16"], "--modules 16 has no default setup"),
    (["--condition", "telepathy"], "unknown condition 'telepathy'"),
    (["--agreement", "gossip"], "unknown agreement 'gossip'"),
    (["--steps", "0"], "--steps (T) must be at least 1"),
    (["--shape", "5by3"], "--shape must look like 5x3"),
    (["--config", "/nonexistent/x.toml"], "cannot read config /nonexistent/x.toml"),
    (["--seed", "-1"], "--seed (numpy seeds are non-negative) must be at least 0"),
    (["--beta-start", "nan"], "--beta-start must be finite"),
    (["--modules", "abc"], "argument --modules: --modules must be an integer, got 'abc'"),
    (["--episodes", "100000000000000"], "--episodes must be at most"),
])
def test_bad_arguments_exit_2_with_one_line(capsys, tmp_path, args, needle):
    try:
        code = main(["sim", "--quiet", "--episodes", "2", *args, "--out", str(tmp_path / "o")])
    except SystemExit as e:  # argparse's own checks exit from parse_args
        code = e.code
    err = capsys.readouterr().err
    assert code == 2 and needle in err and err.count("\n") == 1
    assert not (tmp_path / "o").exists()  # nothing written


@pytest.mark.parametrize("toml, needle", [
    ("shape = 5", "setting shape must be"),
    ("modules = true", "setting modules must be int, got True"),
    ("beta-start = nan", "--beta-start must be a finite number"),
])
def test_bad_toml_values_exit_2(capsys, tmp_path, toml, needle):
    conf = tmp_path / "c.toml"
    conf.write_text(toml + "\n")
    assert main(["sim", "--quiet", "--config", str(conf), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert needle in err and err.count("\n") == 1 and not (tmp_path / "o").exists()


def test_unwritable_out_exits_2(capsys, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert main(["sim", *SMALL, "--out", str(blocker / "run")]) == 2
    assert "cannot be written" in capsys.readouterr().err


def test_force_leaves_no_stale_trace(tmp_path):
    out = tmp_path / "r"
    assert main(["sim", *SMALL, "--trace", "--out", str(out)]) == 0
    assert (out / "trace.jsonl").exists()
    assert main(["sim", *SMALL, "--out", str(out), "--force"]) == 0
    assert not (out / "trace.jsonl").exists() and (out / "summary.json").exists()


def test_bad_toml_and_unknown_setting(capsys, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("condition = \n")
    assert main(["sim", "--config", str(bad)]) == 2
    assert "is not valid TOML" in capsys.readouterr().err
    unk = tmp_path / "unk.toml"
    unk.write_text("colour = 'red'\n")
    assert main(["sim", "--config", str(unk)]) == 2
    assert "unknown setting(s) colour" in capsys.readouterr().err


def test_non_empty_out_is_refused_without_force(capsys, tmp_path):
    out = tmp_path / "r"
    out.mkdir()
    (out / "keep.txt").write_text("precious")
    assert main(["sim", *SMALL, "--out", str(out)]) == 2
    assert "not empty" in capsys.readouterr().err
    assert (out / "keep.txt").read_text() == "precious" and len(list(out.iterdir())) == 1
    assert main(["sim", *SMALL, "--out", str(out), "--force"]) == 0
    assert (out / "summary.json").exists()


def test_every_command_has_help(capsys):
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    assert "sim" in sub.choices
    for name in sub.choices:  # in this process: a Python per command costs seconds
        with pytest.raises(SystemExit) as done:
            main([name, "--help"])
        assert done.value.code == 0, name
        assert "usage: swarm " + name in capsys.readouterr().out, name
    r = swarm("--help")  # and once through the installed entry point
    assert r.returncode == 0 and "usage: swarm" in r.stdout


@pytest.mark.parametrize("command", ["module", "world"])
def test_ctrl_c_is_said_by_a_part_alone_and_left_to_swarm_run_by_its_children(
        capsys, monkeypatch, command):
    """Interrupted, a swarm world or module says so; one of swarm run's (--parent) leaves
    the one line to the launcher. Both exit 130."""
    from agreeswarm.cli import parts as swarm_cli
    from agreeswarm.args import OneLineParser

    def interrupted(args):
        raise KeyboardInterrupt
    monkeypatch.setattr(swarm_cli, f"cmd_{command}", interrupted)
    parser = OneLineParser(prog="swarm")
    swarm_cli.register(parser.add_subparsers(dest="command"))
    ids = ["--id", "0"] if command == "module" else []
    assert main([command, *ids], parser) == 130
    assert capsys.readouterr().err == f"swarm {command}: interrupted\n"
    assert main([command, *ids, "--parent", "4242"], parser) == 130
    assert capsys.readouterr().err == ""


def test_swarm_run_in_this_process_gives_back_the_signal_handlers_it_found(tmp_path):
    """swarm run takes SIGTERM and SIGINT as Ctrl-C while it runs; called in a process
    that goes on after it (a test, a script's own main), it leaves them as they were."""
    import signal

    def mine(signum, frame):
        pass
    old = {s: signal.signal(s, mine) for s in (signal.SIGTERM, signal.SIGINT)}
    try:
        assert main(["run", "--listen", "nowhere", "--out", str(tmp_path / "o")]) == 2
        assert {s: signal.getsignal(s) for s in old} == {s: mine for s in old}
    finally:
        for s, h in old.items():
            signal.signal(s, h)


@pytest.mark.parametrize("stop", ["says 130", "fails"])
def test_an_interrupted_swarm_run_leaves_a_second_signal_ignored_while_it_exits(
        tmp_path, monkeypatch, stop):
    """Interrupted, swarm run is on its way out: a second Ctrl-C or SIGTERM (the one a
    child's going sends, a user's impatience) stays ignored, not a traceback, however
    its stop ends."""
    import os
    import signal
    import time

    from agreeswarm import exits
    from agreeswarm.cli import launcher

    def interrupted_run(launch, entry):  # as the launcher does: it stops, and says 130
        try:
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(5)
        except KeyboardInterrupt:
            if stop == "fails":
                raise exits.StartError("swarm run: the stop failed")
            return exits.INTERRUPTED
        raise AssertionError("the Ctrl-C did not interrupt the run")
    monkeypatch.setattr(launcher, "cmd_run", interrupted_run)
    old = {s: signal.getsignal(s) for s in (signal.SIGTERM, signal.SIGINT)}
    try:
        assert main(["run", "--out", str(tmp_path / "o")]) == \
            (exits.INTERRUPTED if stop == "says 130" else exits.FAILED)
        assert {s: signal.getsignal(s) for s in old} == {s: signal.SIG_IGN for s in old}
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def test_a_signal_while_the_compiled_rules_load_comes_after_they_have_loaded():
    """Raised inside Numba's callbacks (ctypes), a KeyboardInterrupt is printed and lost:
    a process of the swarm holds SIGTERM while it loads them, and takes it after, once (a
    second, while it stops, would be raised in the middle of handling the first)."""
    import os
    import signal

    from agreeswarm.cli.parts import signals_held, sigterm_is_interrupt
    old = {s: signal.getsignal(s) for s in (signal.SIGTERM, signal.SIGINT)}
    sigterm_is_interrupt()
    loaded = False
    try:
        with pytest.raises(KeyboardInterrupt):
            with signals_held():
                os.kill(os.getpid(), signal.SIGTERM)
                loaded = True  # not interrupted in the middle
        assert loaded
        os.kill(os.getpid(), signal.SIGTERM)  # a second, while it stops: nothing raised
    finally:
        for s, h in old.items():
            signal.signal(s, h)
