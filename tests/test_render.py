"""swarm render: PNG frames, an animated GIF and text for a short trace."""
import numpy as np
import pytest
from PIL import Image

from agreeswarm import RunConfig, simulate
from agreeswarm.cli import main
from agreeswarm.files.outputs import read_trace
from agreeswarm.engine.render import Episode, episode_from_trace, text_frame


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("render") / "run"
    simulate(RunConfig(modules=6, shape=(3, 2), steps=6, episodes=2, condition="dgaps", seed=4,
                       alpha_start=2.0, alpha_end=2.0, beta_start=3.0, beta_end=3.0),
             out=d, trace=True)
    return d


def _is_png(p):
    return p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_render_trace_writes_valid_png_and_gif(short_run, tmp_path, capsys):
    out = tmp_path / "pics"
    assert main(["render", str(short_run / "trace.jsonl"), "--episode", "0", "--out", str(out),
                 "--snapshots", "1,3,5"]) == 0
    frames = sorted((out / "frames").glob("frame_*.png"))
    assert len(frames) == 7  # t = 0..T
    for p in frames:
        assert _is_png(p)
        with Image.open(p) as im:
            im.verify()
    gif = out / "episode.gif"
    assert gif.read_bytes()[:6] in (b"GIF89a", b"GIF87a")
    with Image.open(gif) as im:
        assert im.n_frames == 7
    assert _is_png(out / "snapshots.png")
    assert "7 PNG frames" in capsys.readouterr().out


def test_render_run_folder_prints_text(short_run, capsys):
    before = sorted(p.relative_to(short_run) for p in short_run.rglob("*"))
    assert main(["render", str(short_run), "--text", "--no-images"]) == 0
    out = capsys.readouterr().out
    assert "t = 0" in out and "t = 6" in out
    assert "######" in out  # the wall
    # --no-images writes nothing, whichever tests ran before
    assert sorted(p.relative_to(short_run) for p in short_run.rglob("*")) == before


def test_render_test_episode_of_learned_policies(short_run, capsys):
    assert main(["render", str(short_run), "--test", "1", "--length", "4", "--every", "2"]) == 0
    out_dir = short_run / "render" / "test1"
    assert len(list((out_dir / "frames").glob("*.png"))) == 3  # t = 0, 2, 4
    with Image.open(out_dir / "episode.gif") as im:
        assert im.n_frames == 3


def test_trace_episode_matches_the_trace(short_run):
    recs = read_trace(short_run / "trace.jsonl")
    ep = episode_from_trace(recs)  # the last episode
    assert ep.title.endswith("episode 1")
    steps = [r for r in recs if r["episode"] == 1 and not r.get("end")]
    end = [r for r in recs if r["episode"] == 1 and r.get("end")][0]
    assert ep.positions.shape == (7, 6, 2)
    assert np.array_equal(ep.positions[0], steps[0]["positions"])
    assert np.array_equal(ep.positions[-1], end["positions"])
    assert ep.moved.tolist() == [r["moved"] for r in steps]


def test_text_frame_layout():
    pos = np.array([[0, 0], [1, 0], [1, 1]])
    txt = text_frame(pos, moved=np.array([False, False, True]), actions=np.array([0, 0, 2]))
    assert txt.splitlines() == [" .  2↗", " 0  1", "######"]
    assert text_frame(pos, show_ids=False).splitlines()[0] == ". o"


def test_render_bad_arguments_exit_2(short_run, tmp_path, capsys):
    assert main(["render", str(tmp_path / "missing")]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert main(["render", str(short_run / "trace.jsonl"), "--episode", "9"]) == 2
    assert "no episode 9" in capsys.readouterr().err
    assert main(["render", str(short_run / "trace.jsonl"), "--test", "0"]) == 2
    assert main(["render", str(tmp_path)]) == 2
    with pytest.raises(SystemExit) as e:
        main(["render", str(short_run), "--every", "0"])
    assert e.value.code == 2


def test_episode_com():
    pos = np.zeros((3, 2, 2), dtype=np.int64)
    pos[2, :, 0] = [1, 2]
    ep = Episode(pos, np.zeros((2, 2), int), np.zeros((2, 2), bool), "x")
    assert ep.com(2) == 1.5 and ep.steps == 2
