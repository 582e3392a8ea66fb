"""The swarm's Rerun recording read back against its curve.csv and trace.jsonl, and its
web viewer, live: headless Chromium opens swarm run --web's URL and a screenshot shows
the lattice; swarm watch RUN --web serves the viewer until the run ends.

Every process is started in a session of its own and ended by its group's id (the
browser too), whatever the outcome."""
from __future__ import annotations

import subprocess
import threading
import time
import urllib.request
from urllib.parse import unquote

import numpy as np
import pytest

pytest.importorskip("rerun", reason="needs the viewer extra: pip install -e '.[viewer]'")

from agreeswarm.files.outputs import read_curve  # noqa: E402
from agreeswarm.files.rerunlog import COLOURS, START  # noqa: E402
from agreeswarm.cli.watch.web import viewers  # noqa: E402
from browser import Browser, chromium  # noqa: E402
from rrdutil import check_curve, check_lattice, read, scalars  # noqa: E402
from swarmutil import SMALL, Group, free_port, run, swarm_cmd, unique_name, wait_for  # noqa: E402

pytestmark = pytest.mark.swarm
N = 6


def test_swarm_run_rerun_reads_back_as_its_curve_and_trace(tmp_path):
    out, port, name = tmp_path / "run", free_port(), unique_name()
    with Group() as g:
        code, _, err = run(g, swarm_cmd("run", *SMALL, "--episodes", "6", "--trace", "--rerun",
                                        "2", "--out", str(out), "--listen",
                                        f"tcp/127.0.0.1:{port}", "--name", name, "--quiet"),
                           timeout=240)
    assert code == 0, err
    rows = read(out / "run.rrd")
    assert check_curve(rows, out, swarm=True) == 6
    check_lattice(rows, out / "trace.jsonl", 8, {0, 1, 3, 5})
    curve = read_curve(out / "curve.csv")
    rounds = np.array([scalars(rows, f"modules/{i}/rounds")[1] for i in range(N)])
    assert np.array_equal(rounds.max(axis=0), curve["agreement_rounds"])  # the last to finish
    for i in range(N):
        assert scalars(rows, f"modules/{i}/restarts")[1].tolist() == [0] * 6
        for books in ("bad", "late", "resent"):  # as each module reported them
            e, v = scalars(rows, f"modules/{i}/{books}")
            assert len(e) and set(e.tolist()) <= set(range(6)) and (v >= 0).all()


class Lines:
    """A pipe's lines as they come, read by a thread of its own."""

    def __init__(self, pipe):
        self.lines: list[str] = []
        threading.Thread(target=self._read, args=(pipe,), daemon=True).start()

    def _read(self, pipe) -> None:
        try:
            for line in pipe:
                self.lines.append(line)
        except (ValueError, OSError):  # the pipe closed under it, at the test's end
            pass

    def url(self) -> str | None:
        found = [w for line in self.lines for w in line.split() if w.startswith("http://")]
        return found[0] if found else None


def lattice_pixels(png) -> dict[int, int]:
    """Pixels of each action's colour (and the start's) in the top half of a screenshot,
    where the blueprint puts the lattice: the modules' boxes, by class."""
    from PIL import Image
    with Image.open(png) as im:
        a = np.asarray(im.convert("RGB"), dtype=np.int16)
    top = a[: a.shape[0] // 2]
    return {k: int((np.abs(top - np.array(COLOURS[k])).max(axis=2) <= 6).sum())
            for k in (*range(1, 9), START)}


@pytest.mark.skipif(chromium() is None, reason="needs Debian's chromium (apt-get install "
                                                "chromium): .ci/run installs it")
def test_headless_chromium_shows_the_lattice_of_swarm_run_web(tmp_path):
    out, port, web, name = tmp_path / "run", free_port(), free_port(), unique_name()
    with Group() as g:
        p = g.start(swarm_cmd("run", *SMALL, "--episodes", "3000", "--web", str(web), "--out",
                              str(out), "--listen", f"tcp/127.0.0.1:{port}", "--name", name,
                              "--quiet"), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                    text=True)
        lines = Lines(p.stderr)
        wait_for(lambda: lines.url() is not None or p.poll() is not None, 120, "the URL")
        url = lines.url()
        assert url and url.startswith(f"http://127.0.0.1:{web}/?url="), lines.lines
        grpc_port = int(unquote(url).rsplit(":", 1)[1].split("/")[0])
        shot = tmp_path / "viewer.png"
        with Browser() as b:
            b.open(url)
            wait_for(lambda: viewers(grpc_port), 180, "the viewer to connect")
            limit, seen = time.monotonic() + 300, {}
            while time.monotonic() < limit and p.poll() is None:
                time.sleep(2)  # a look every 2 s: the lattice is seen soon after it is drawn
                b.screenshot(shot)
                seen = lattice_pixels(shot)
                if drawn(seen):
                    break
        assert p.poll() is None, f"the run ended early: {lines.lines}"
    assert drawn(seen), f"no lattice in {shot}: pixels by class {seen}"


def drawn(pixels: dict[int, int]) -> bool:
    """Boxes of two actions' colours at least, some 20 pixels a side each (the window is
    1000 pixels wide, the lattice a third of it)."""
    colours = {k: v for k, v in pixels.items() if v > 150}
    return len(colours) >= 2 and sum(colours.values()) > 800


def test_swarm_watch_web_serves_the_viewer_until_the_run_ends(tmp_path):
    out, port, web, name = tmp_path / "run", free_port(), free_port(), unique_name()
    with Group() as g:
        swarm = g.start(swarm_cmd("run", *SMALL, "--episodes", "40", "--out", str(out),
                                  "--listen", f"tcp/127.0.0.1:{port}", "--name", name,
                                  "--quiet"), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                        text=True)
        wait_for((out / "credentials" / "observer.json5").exists, 60, "the credentials")
        w = g.start(swarm_cmd("watch", str(out), "--web", str(web)), stdout=subprocess.PIPE,
                    stderr=subprocess.PIPE, text=True)
        said = Lines(w.stdout)
        wait_for(lambda: said.url() is not None or w.poll() is not None, 120, "the URL")
        assert said.url(), (said.lines, w.stderr.read() if w.poll() is not None else "")
        with urllib.request.urlopen(f"http://127.0.0.1:{web}/", timeout=30) as r:
            assert r.status == 200 and b"rerun" in r.read().lower()
        assert swarm.wait(timeout=240) == 0, swarm.stderr.read()
        assert w.wait(timeout=60) == 0
        err = w.stderr.read()
    assert "the world has gone" in err, err
