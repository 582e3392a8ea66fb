"""--rerun, --web and --rrd without the viewer extra: one line saying what to install, exit
2, before anything starts; and nothing imports rerun-sdk unless one of them is given."""
from __future__ import annotations

import subprocess
import sys
import types

import pytest

from agreeswarm.cli import main

SMALL = ["--modules", "6", "--shape", "3x2", "--steps", "8", "--episodes", "2"]


@pytest.fixture
def no_rerun(monkeypatch):
    monkeypatch.setitem(sys.modules, "rerun", None)  # import rerun: ImportError


@pytest.mark.parametrize("argv, option", [
    (["sim", *SMALL, "--rerun"], "--rerun"),
    (["sim", *SMALL, "--rerun", "5"], "--rerun"),
    (["run", *SMALL, "--web"], "--web"),
    (["run", *SMALL, "--rerun"], "--rerun"),
    (["watch", "--web", "9999"], "--web"),
])
def test_without_the_extra_one_line_and_exit_2(no_rerun, tmp_path, capsys, argv, option):
    assert main([*argv, "--out", str(tmp_path / "run")] if argv[0] != "watch" else argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"swarm {argv[0]}: error: {option} needs pip install 'agreeswarm[viewer]'"]
    assert not (tmp_path / "run").exists()  # refused before anything was written


def test_render_rrd_without_the_extra(no_rerun, tmp_path, capsys):
    from agreeswarm import RunConfig, simulate
    simulate(RunConfig(modules=6, shape=(3, 2), steps=4, episodes=1), tmp_path / "run",
             trace=True)
    assert main(["render", str(tmp_path / "run"), "--rrd", str(tmp_path / "x.rrd")]) == 2
    assert capsys.readouterr().err.strip() == \
        "swarm render: error: --rrd needs pip install 'agreeswarm[viewer]'"


def test_another_minor_version_of_rerun_is_refused_by_name(monkeypatch, tmp_path, capsys):
    monkeypatch.setitem(sys.modules, "rerun", types.SimpleNamespace(__version__="0.51.2"))
    assert main(["sim", *SMALL, "--rerun", "--out", str(tmp_path / "run")]) == 2
    assert "--rerun needs rerun-sdk 0.46, not 0.51.2" in capsys.readouterr().err


def test_watch_and_web_together_are_refused(tmp_path, capsys):
    pytest.importorskip("rerun", reason="needs the viewer extra: pip install -e '.[viewer]'")
    assert main(["run", *SMALL, "--watch", "--web", "--out", str(tmp_path / "run")]) == 2
    assert "give --watch (the terminal's view) or --web (a browser's), not both" in \
        capsys.readouterr().err


def test_nothing_imports_rerun_unless_asked(tmp_path):
    """The engine, the world server and the module nodes never pay rerun-sdk's import."""
    code = ("import sys\n"
            "from agreeswarm.cli import build_parser, main\n"
            "import agreeswarm.world_server.server, agreeswarm.module_node.node\n"
            "import agreeswarm.cli.watch.command, agreeswarm.cli.watch.web\n"
            "import agreeswarm.files.rerunlog\n"
            "build_parser()\n"
            f"assert main(['sim', {', '.join(map(repr, SMALL))}, '--quiet', "
            f"'--out', {str(tmp_path / 'run')!r}]) == 0\n"
            "bad = sorted(m for m in sys.modules if m.split('.')[0] in "
            "('rerun', 'rerun_bindings', 'pyarrow'))\n"
            "assert not bad, bad\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr
