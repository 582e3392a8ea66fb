"""swarm watch's parts without a swarm: frames on the wire, what a watcher keeps, the
lattice it draws (checked cell for cell against trace.jsonl), a publisher's matching
status, and the messages for a run that is not live."""
from __future__ import annotations

import numpy as np
import pytest
from rich.console import Console

from agreeswarm import RunConfig, simulate
from agreeswarm.bus import (BadMessage, Join, Keys, connect, decode, encode, frame_arrays,
                            frame_fields, observer)
from agreeswarm.cli import main
from agreeswarm.files.outputs import read_trace
from agreeswarm.cli.watch.seen import Seen
from agreeswarm.cli.watch.view import curve_rows, screen
from screen import drawn_cells
from swarmutil import free_port


def _frame(e, t, pos, moved, acts, g=0):
    return decode("frame", encode("frame", "r", e=e, g=g, t=t, **frame_fields(pos, moved, acts)),
                  "r", len(pos))


def test_a_frame_carries_cells_moves_and_actions_as_they_are():
    rng = np.random.default_rng(3)
    pos = rng.integers(-300, 300, size=(40, 2))
    moved = rng.random(40) < 0.3
    acts = rng.integers(-1, 9, size=40)
    p, m, a = frame_arrays(_frame(2, 7, pos, moved, acts))
    assert (p == pos).all() and (m == moved).all() and (a == acts).all()


def test_a_frame_whose_positions_do_not_fit_the_swarm_is_refused():
    payload = encode("frame", "r", e=0, g=0, t=1, **frame_fields(np.zeros((14, 2)),
                                                                 np.zeros(14), np.zeros(14)))
    with pytest.raises(BadMessage, match="positions must hold 2 int16 per module"):
        decode("frame", payload, "r", 15)


def test_the_watcher_keeps_the_newest_frame_and_a_new_generation_replaces_it():
    seen = Seen(RunConfig(episodes=10).resolved().to_dict())
    pos = np.zeros((15, 2), dtype=np.int64)
    none = np.zeros(15)
    seen.on("frame", _frame(3, 20, pos, none, none))
    seen.on("frame", _frame(3, 19, pos, none, none))  # older: kept out
    assert (seen.frame.e, seen.frame.t) == (3, 20)
    seen.on("frame", _frame(3, 1, pos, none, none, g=1))  # episode 3 again, generation 1
    assert (seen.frame.g, seen.frame.t) == (1, 1)


def test_every_k_shows_every_kth_step_and_the_last():
    seen = Seen(RunConfig(episodes=10).resolved().to_dict(), every=7)
    none, pos = np.zeros(15), np.zeros((15, 2))
    shown = []
    for t in range(1, 51):
        seen.on("frame", _frame(0, t, pos, none, none))
        shown.append(seen.frame.t if seen.frame else None)
    assert sorted({s for s in shown if s}) == [7, 14, 21, 28, 35, 42, 49, 50]


def test_episodes_per_second_and_time_left_come_from_the_worlds_clock():
    seen = Seen(RunConfig(episodes=100).resolved().to_dict())
    for e in range(10):
        seen.on("episode", decode("episode", encode(
            "episode", "r", e=e, g=0, com=0.1 * e, used=0.0, alpha=0.1, beta=1.0, rounds=3,
            step_ms=2.0, episodes=100, wall=2.0 * e, restarts=[0] * 14 + [e // 5])))
    assert seen.rate() == pytest.approx(0.5)
    assert seen.left() == pytest.approx(90 / 0.5)
    assert seen.modules[14].restarts == 1 and seen.done() == 10


def test_the_drawn_lattice_is_trace_jsonl_cell_for_cell(tmp_path):
    """Every time of an episode, drawn as swarm watch draws it and read back from the
    screen's text alone, is the configuration trace.jsonl holds for it."""
    cfg = RunConfig(episodes=3, seed=4, condition="dgaps")
    simulate(cfg, tmp_path / "run", trace=True)
    trace = [r for r in read_trace(tmp_path / "run" / "trace.jsonl") if r["episode"] == 2]
    steps, end = trace[:-1], trace[-1]
    seen = Seen(cfg.resolved().to_dict())
    console = Console(width=140, record=True, file=open("/dev/null", "w"))
    for t in range(1, len(steps) + 1):
        after = steps[t]["positions"] if t < len(steps) else end["positions"]
        seen.on("frame", _frame(2, t, np.array(after), steps[t - 1]["moved"],
                                np.array(steps[t - 1]["actions"])))
        console.print(screen(seen, "default", "q"))
        got = drawn_cells(console.export_text().splitlines(), cfg.resolved().modules)
        assert got is not None, f"no lattice drawn at t={t}"
        assert got[:2] == (2, t)
        assert (got[2] == np.array(after)).all(), f"t={t}: drawn cells differ from the trace"


def test_the_curve_shows_the_episodes_and_their_100_episode_mean():
    com = np.r_[np.zeros(100), np.full(100, 4.0)]
    rows, low, high = curve_rows(com, width=20, height=5)
    assert (low, high) == (0.0, 4.0)
    assert rows[-1].startswith("•") and rows[0].endswith("•")  # the mean climbs to 4
    assert all(len(r) == 20 for r in rows)


def test_matching_status_says_whether_anyone_subscribes():
    """Bus.watched is false with nobody subscribed, true once someone is, and false again
    after: the world builds a frame only while it is true."""
    import time
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    key = Keys("m").of("frame")

    def until(cond):
        limit = time.monotonic() + 5
        while not cond() and time.monotonic() < limit:
            time.sleep(0.01)
        return cond()
    with connect("router", Join("m", listen=ep)), connect("world", observer("m", ep)) as world, \
            connect("observer", observer("m", ep)) as watcher:
        assert not world.watched(key)
        sub = watcher.subscribe(Keys("m").of("frame"))
        assert until(lambda: world.watched(key))
        watcher.unsubscribe(sub)
        assert until(lambda: not world.watched(key))


def test_a_finished_run_is_pointed_to_swarm_render(tmp_path, capsys):
    run = tmp_path / "run"
    (run).mkdir()
    (run / "config.json").write_text('{"engine": "swarm", "swarm": "default"}')
    (run / "summary.json").write_text("{}")
    assert main(["watch", str(run)]) == 2
    err = capsys.readouterr().err
    assert "is a finished run: nothing live to watch" in err and f"swarm render {run}" in err


def test_a_sim_run_has_nothing_live_to_watch(tmp_path, capsys):
    simulate(RunConfig(episodes=2), tmp_path / "sim")
    assert main(["watch", str(tmp_path / "sim")]) == 2
    assert "swarm render" in capsys.readouterr().err


def test_no_swarm_at_the_endpoint_is_said_plainly(capsys):
    ep = f"tcp/127.0.0.1:{free_port()}"
    assert main(["watch", "--connect", ep, "--timeout", "1"]) == 1
    err = capsys.readouterr().err
    assert "swarm watch: cannot reach" in err and ep in err


def test_a_burst_of_module_lines_leaves_the_launchers_on_screen():
    from agreeswarm.cli.watch.command import Shown
    lines = ["module 1: joined", "swarm run: module 3 (pid 9) was killed by SIGKILL; starting "
             "it again (1 of 3)"] + [f"module {i}: back to episode 5 (generation 1)"
                                     for i in range(15)]
    kept = Shown()
    kept.add(lines)
    shown = kept.on_screen()
    assert shown[0].startswith("swarm run: module 3") and len(shown) == 4
    assert shown[1:] == lines[-3:]


def test_an_svg_that_cannot_be_written_is_said_and_nothing_else_fails(tmp_path, capsys):
    from agreeswarm.cli.watch.command import save_svg

    class W:
        seen = Seen(RunConfig(episodes=10).resolved().to_dict())
        name = "default"
    save_svg(W, "q", str(tmp_path / "no" / "such" / "dir" / "x.svg"))
    assert "cannot write --svg" in capsys.readouterr().err
    save_svg(W, "q", str(tmp_path / "x.svg"))
    assert (tmp_path / "x.svg").read_text().startswith("<svg")


def test_a_watcher_ends_only_when_the_worlds_token_stays_gone():
    """The world's token gone for a blink (a reconnect) ends no watcher; gone for more than
    GONE_AFTER seconds, it does; back again, the clock starts afresh."""
    from agreeswarm.cli.watch.seen import GONE_AFTER, Gone
    g = Gone()
    assert not g.over(True, 0.0)
    assert not g.over(False, 1.0) and not g.over(False, 1.0 + GONE_AFTER)
    assert not g.over(True, 2.0 + GONE_AFTER)  # back: the blink is forgotten
    assert not g.over(False, 10.0) and not g.over(False, 10.0 + GONE_AFTER / 2)
    assert g.over(False, 10.1 + GONE_AFTER)
