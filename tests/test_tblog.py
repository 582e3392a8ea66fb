"""TensorBoard event files: the compiled encoder writes what tensorboardX would, and
TensorBoard's own reader gives back curve.csv, episode by episode."""
from __future__ import annotations

import struct
import sys

import numpy as np
import pytest

from agreeswarm import RunConfig, simulate
from agreeswarm.cli import main
from agreeswarm.files.outputs import CURVE_COLUMNS, read_curve
from agreeswarm.files.tblog import IMAGE_TAG, TAGS, encode_scalars, frame, lattice_image

tbx = pytest.importorskip("tensorboardX")
from tensorboardX.proto import event_pb2, summary_pb2  # noqa: E402
from tensorboardX.record_writer import masked_crc32c  # noqa: E402


def _reference(tags, steps, wall, columns) -> bytes:
    out = b""
    for b, step in enumerate(steps):
        values = [summary_pb2.Summary.Value(tag=t, simple_value=float(np.float32(c[b])))
                  for t, c in zip(tags, columns)]
        data = event_pb2.Event(wall_time=wall, step=int(step),
                               summary=summary_pb2.Summary(value=values)).SerializeToString()
        head = struct.pack("<Q", len(data))
        out += head + struct.pack("<I", masked_crc32c(head)) + data + \
            struct.pack("<I", masked_crc32c(data))
    return out


def test_scalar_events_are_tensorboardx_bytes_for_bytes():
    rng = np.random.default_rng(5)
    steps = np.r_[0, 1, 127, 128, 16383, 16384, rng.integers(0, 10**9, 50)]  # varint sizes
    columns = [rng.normal(size=len(steps)) * 10 ** k for k in range(len(TAGS))]
    wall = 1797550616.25
    assert encode_scalars(TAGS, steps, wall, columns) == _reference(TAGS, steps, wall, columns)


def test_a_framed_record_has_the_crcs_tensorboard_checks():
    data = bytes(range(256)) * 3
    rec = frame(data)
    assert rec[:8] == struct.pack("<Q", len(data))
    assert rec[8:12] == struct.pack("<I", masked_crc32c(rec[:8]))
    assert rec[12:-4] == data and rec[-4:] == struct.pack("<I", masked_crc32c(data))


def _accumulator(folder):
    pytest.importorskip("tensorboard")
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
    acc = EventAccumulator(str(folder), size_guidance={"scalars": 0, "images": 0})
    acc.Reload()
    return acc


def test_tensorboard_reads_back_curve_csv_and_the_end_configurations(tmp_path):
    cfg = RunConfig(condition="agree-reward", episodes=150, seed=2)
    res = simulate(cfg, tmp_path / "run", tensorboard=50)
    acc = _accumulator(tmp_path / "run")
    curve = read_curve(tmp_path / "run" / "curve.csv")
    assert set(acc.Tags()["scalars"]) == set(TAGS) == set(CURVE_COLUMNS[1:])
    for tag in TAGS:
        events = acc.Scalars(tag)
        assert [e.step for e in events] == list(range(150))
        assert np.array_equal(np.float32([e.value for e in events]),
                              np.float32(curve[tag])), tag
    images = acc.Images(IMAGE_TAG)
    assert [im.step for im in images] == [49, 99, 149]
    from io import BytesIO
    from PIL import Image
    last = Image.open(BytesIO(images[-1].encoded_image_string))
    assert (last.width, last.height) == (images[-1].width, images[-1].height)
    assert res.summary["episodes"] == 150


def test_the_image_shows_each_module_in_its_cell():
    pos = np.array([[0, 0], [1, 0], [3, 2]])
    img = lattice_image(pos, (2, 1))
    blue = (img == (60, 110, 190)).all(axis=2)
    from agreeswarm.files.tblog import CELL
    x0, y1 = -1, 3  # the picture's first column, and its top row's y
    for x, y in pos:
        r, c = (y1 - y) * CELL + CELL // 2, (x - x0) * CELL + CELL // 2
        assert blue[r, c]
    assert blue.sum() == len(pos) * (CELL - 1) ** 2


def test_without_tensorboardx_the_flag_says_what_to_install(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "tensorboardX.proto.event_pb2", None)
    assert main(["sim", "--episodes", "2", "--out", str(tmp_path / "r"), "--tensorboard"]) == 2
    assert "pip install 'agreeswarm[tb]'" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


def test_a_resumed_run_replaces_the_episodes_it_runs_again(tmp_path):
    """The world resumes from its last checkpoint, behind the last episode its first
    event file holds: the new file's SessionLog START makes TensorBoard drop the old
    file's episodes from there on."""
    import time
    from agreeswarm.files.tblog import EventWriter
    first = EventWriter(tmp_path, TAGS)
    first.episodes(0, [np.zeros(100)] * len(TAGS))
    first.close()
    time.sleep(1.1)  # a later file name, as a later process has
    again = EventWriter(tmp_path, TAGS, first=60)
    again.episodes(60, [np.ones(40)] * len(TAGS))
    again.close()
    events = _accumulator(tmp_path).Scalars("com_displacement")
    assert [e.step for e in events] == list(range(100))
    assert [e.value for e in events] == [0.0] * 60 + [1.0] * 40


def test_swarm_reproduce_writes_an_event_file_into_every_run(tmp_path):
    out = tmp_path / "repro"
    assert main(["reproduce", "--profile", "tiny", "--out", str(out), "--jobs", "2", "--quiet",
                 "--tensorboard", "0"]) == 0
    runs = sorted(p.parent for p in (out / "runs").glob("*/*/seed*/curve.csv"))
    assert runs
    for run in runs:
        assert len(list(run.glob("events.out.tfevents.*"))) == 1, run
    for run in runs[:3]:
        acc = _accumulator(run)
        curve = read_curve(run / "curve.csv")
        assert np.array_equal(np.float32([e.value for e in acc.Scalars("com_displacement")]),
                              np.float32(curve["com_displacement"])), run
        assert acc.Tags()["images"] == []  # --tensorboard 0: no images
