"""Rerun recordings read back: run.rrd of swarm sim --rerun equals curve.csv, and
trace.jsonl at every step it drew, also across a resume; swarm render --rrd; and the live
feed of swarm watch --web, fed what a watcher hears, draws the same."""
from __future__ import annotations

import socket

import numpy as np
import pytest

pytest.importorskip("rerun", reason="needs the viewer extra: pip install -e '.[viewer]'")

from agreeswarm import RunConfig, simulate  # noqa: E402
from agreeswarm.bus import decode, encode, frame_fields  # noqa: E402
from agreeswarm.cli import main  # noqa: E402
from agreeswarm.files.outputs import read_curve, read_trace  # noqa: E402
from agreeswarm.engine.render import episode_from_test  # noqa: E402
from agreeswarm.files.rerunlog import Recording, lattice_episode  # noqa: E402
from agreeswarm.cli.watch.web import Feed, viewers  # noqa: E402
from rrdutil import check_curve, check_lattice, frames, read, scalars  # noqa: E402

SMALL = ["--modules", "6", "--shape", "3x2", "--steps", "8"]
CFG = dict(modules=6, shape=(3, 2), steps=8, condition="agree-all", seed=3)


def test_swarm_sim_rerun_reads_back_as_curve_csv_and_the_trace(tmp_path):
    out = tmp_path / "run"
    assert main(["sim", *SMALL, "--seed", "3", "--episodes", "30", "--trace", "--rerun", "5",
                 "--quiet", "--out", str(out)]) == 0
    rows = read(out / "run.rrd")
    assert check_curve(rows, out) == 30
    drawn = {0, 4, 9, 14, 19, 24, 29}
    assert {e for e in range(30) if lattice_episode(e, 5)} == drawn
    assert check_lattice(rows, out / "trace.jsonl", 8, drawn) == 7 * 9
    assert not any(k.startswith("modules/") for k in rows)  # the swarm's only


def test_rerun_0_records_the_curve_and_no_lattice(tmp_path):
    simulate(RunConfig(**CFG, episodes=5), tmp_path / "run", rerun=0)
    rows = read(tmp_path / "run" / "run.rrd")
    assert check_curve(rows, tmp_path / "run") == 5
    assert not any(k.startswith("lattice") for k in rows)


def test_a_resumed_run_records_each_episode_once(tmp_path):
    cfg = RunConfig(**CFG, episodes=40)
    asked = []

    def stop():  # after two blocks of 10 episodes
        asked.append(1)
        return len(asked) >= 2
    out = tmp_path / "run"
    first = simulate(cfg, out, trace=True, rerun=10, checkpoint_every=10, should_stop=stop)
    assert first.summary["status"] == "interrupted" and first.summary["episodes"] == 20
    simulate(cfg, out, resume=True, rerun=10, checkpoint_every=10)
    rows = read(out / "run.rrd")
    assert check_curve(rows, out) == 40
    check_lattice(rows, out / "trace.jsonl", 8, {0, 9, 19, 29, 39})
    whole = simulate(cfg, tmp_path / "whole", rerun=10)  # the same run, made at once
    assert np.array_equal(scalars(rows, "curve/com_displacement")[1],
                          whole.curve["com_displacement"])


def test_render_rrd_writes_the_trace_with_its_curve_and_a_test_episode(tmp_path, capsys):
    out = tmp_path / "run"
    simulate(RunConfig(**CFG, episodes=4), out, trace=True)
    assert main(["render", str(out), "--rrd", str(tmp_path / "trace.rrd")]) == 0
    assert "4 episodes" in capsys.readouterr().out
    rows = read(tmp_path / "trace.rrd")
    check_curve(rows, out)
    check_lattice(rows, out / "trace.jsonl", 8, {0, 1, 2, 3})
    assert main(["render", str(out), "--test", "2", "--length", "5", "--rrd",
                 str(tmp_path / "test.rrd")]) == 0
    ep = episode_from_test(out, 2, 5)
    got = frames(read(tmp_path / "test.rrd"), timeline="test")
    assert sorted(got) == [(2, 2 * 6 + t) for t in range(6)]
    for t in range(6):
        assert np.array_equal(got[(2, 12 + t)][0], ep.positions[t])
    assert main(["render", str(out), "--episode", "9", "--rrd", str(tmp_path / "x.rrd")]) == 2
    assert "has no episode 9" in capsys.readouterr().err


def test_the_live_feed_draws_what_a_watcher_hears(tmp_path):
    """The world's messages for watchers, made from a sim's trace as the world makes them,
    through the feed: its recording is the trace's lattice and curve.csv's curve."""
    out = tmp_path / "run"
    cfg = RunConfig(**CFG, episodes=3).resolved()
    simulate(cfg, out, trace=True)
    rec = Recording(cfg.shape, cfg.steps, every=1, swarm=True)
    rec.save(tmp_path / "live.rrd")
    curve = {}
    feed = Feed(rec, cfg.to_dict(), curve)
    run, c = "0123456789abcdef", read_curve(out / "curve.csv")
    trace = read_trace(out / "trace.jsonl")
    for k, r in enumerate(trace):
        if r.get("end"):
            e = r["episode"]
            curve[e] = c["com_displacement"][e]
            msg = dict(e=e, g=0, com=curve[e], used=c["reward_used"][e], alpha=c["alpha"][e],
                       beta=c["beta"][e], rounds=int(c["agreement_rounds"][e]), step_ms=2.5,
                       episodes=3, wall=1.0 + e, restarts=[0] * 6)
            feed.heard("episode", decode("episode", encode("episode", run, **msg), run), None)
            for i in range(6):
                status = dict(src=i, e=e, g=0, bad=i, late=e, resent=1, rounds=4)
                feed.heard("status", decode("status", encode("status", run, **status), run,
                                            6, i), i)
            continue
        after = trace[k + 1]["positions"]  # the next step's start, or the episode's end
        fields = frame_fields(np.array(after), r["moved"], np.array(r["actions"]))
        msg = encode("frame", run, e=r["episode"], g=0, t=r["t"] + 1, **fields)
        feed.heard("frame", decode("frame", msg, run), None)
    feed.close()
    rows = read(tmp_path / "live.rrd")
    check_curve(rows, out, swarm=True)
    check_lattice(rows, out / "trace.jsonl", 8, {0, 1, 2})
    assert scalars(rows, "modules/4/bad")[1].tolist() == [4, 4, 4]
    assert scalars(rows, "modules/4/late")[1].tolist() == [0, 1, 2]
    assert scalars(rows, "modules/0/restarts")[1].tolist() == [0, 0, 0]


def test_viewers_counts_the_connections_to_a_port():
    with socket.socket() as server:
        server.bind(("127.0.0.1", 0))
        server.listen()
        port = server.getsockname()[1]
        assert viewers(port) == 0
        with socket.create_connection(("127.0.0.1", port)):
            conn, _ = server.accept()
            assert viewers(port) == 1
            conn.close()
