"""The wire in a live swarm: what zenoh-cli shows of it with the observer's credentials,
and the swarm commands' arguments (tests/test_bus.py has the wire without a swarm)."""
import json
import os
import re
import shlex
import shutil
import signal
import socket
import subprocess
import threading

import pytest
import zenoh

from agreeswarm import bus
from swarmutil import SMALL, Group, free_port, swarm_cmd, unique_name, wait_for


@pytest.mark.swarm
def test_the_observer_command_shows_a_live_swarm_and_may_not_publish(tmp_path):
    """The command swarm run prints, zenoh-cli with the observer's read-only credentials,
    shows decoded messages; what the observer publishes reaches nobody.

    The junk goes from a session of the observer's own config file, in this process: a
    `zenoh put` process takes seconds to start on a loaded machine, and could miss the
    run it is meant to disturb."""
    name, ep = unique_name("cli"), f"tcp/127.0.0.1:{free_port()}"
    out = tmp_path / "swarm"
    with Group() as g:
        run = g.start(swarm_cmd("run", *SMALL, "--episodes", "200", "--condition",
                                "agree-reward", "--quiet", "--out", str(out), "--listen", ep,
                                "--name", name),
                      stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        first = run.stderr.readline() + run.stderr.readline()
        command = next(ln.strip() for ln in first.splitlines() if ln.strip().startswith("zenoh "))
        argv = shlex.split(command)
        assert argv[:3] == ["zenoh", "--mode", "client"] and "--decoder" in argv
        assert shutil.which("zenoh"), "zenoh-cli is not installed (pip install -e '.[test]')"
        cli = g.start([shutil.which("zenoh"), *argv[1:], "--line", "{key} {value}"],
                      stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        kinds = {}
        want = {"obs", "act", "end", "relay", "done"}  # relay: the default scheme, flood

        def read():
            for line in cli.stdout:  # zenoh-cli flushes every line it prints
                key, value = line.rstrip("\n").split(" ", 1)
                msg = json.loads(value)
                assert key.startswith(f"swarm/{name}/") and "error" not in msg, line
                kinds.setdefault(msg["kind"], msg)

        reader = threading.Thread(target=read, daemon=True)
        reader.start()
        wait_for(lambda: kinds or not reader.is_alive(), 90, "zenoh-cli to show a message")
        with zenoh.open(zenoh.Config.from_file(argv[argv.index("--config") + 1])) as observer:
            for key in (f"swarm/{name}/module/3/obs", f"swarm/{name}/world/act/2"):
                observer.put(key, b"junk")  # it is sent, and dropped by the router
            assert run.poll() is None, "the run ended before the observer's junk was sent"
            wait_for(lambda: want <= set(kinds) or not reader.is_alive(), 90,
                     f"zenoh-cli to show every kind of message (so far {sorted(kinds)})")
            _, err = run.communicate(timeout=240)
        assert run.returncode == 0, err
        os.killpg(cli.pid, signal.SIGKILL)
        reader.join(timeout=10)
    assert want <= set(kinds), sorted(kinds)
    assert 0 <= kinds["act"]["a"] <= 8 and 0 <= kinds["obs"]["o"] <= 255
    s = json.loads((out / "summary.json").read_text())
    assert s["bad_messages"]["total"] == 0  # nobody heard the observer's junk


def _sockets(port: int, listening: bool) -> set[int]:
    """Pids with a TCP socket on loopback ``port``: listening on it, or connected to it."""
    filt = f"sport = :{port}" if listening else f"dport = :{port}"
    out = subprocess.run(["ss", "-Htnp", *(["-l"] if listening else ["state", "established"]),
                          filt], capture_output=True, text=True, timeout=30).stdout
    return {int(p) for p in re.findall(r"pid=(\d+)", out)}


@pytest.mark.swarm
def test_the_world_is_the_router_one_hop_from_each_module(tmp_path):
    """swarm run's router is the world's session: the world listens on --listen, and
    every module holds its link to the world itself; the launcher has neither."""
    name, port = unique_name("hop"), free_port()
    out = tmp_path / "swarm"
    with Group() as g:
        run = g.start(swarm_cmd("run", *SMALL, "--episodes", "400", "--quiet", "--out",
                                str(out), "--listen", f"tcp/127.0.0.1:{port}", "--name", name),
                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        pids = [out / "modules" / str(i) / "pid" for i in range(6)]
        wait_for(lambda: all(p.exists() for p in pids) and len(_sockets(port, False)) >= 6,
                 90, "the modules to connect")
        modules = {int(p.read_text()) for p in pids}
        (world,) = _sockets(port, True)
        assert open(f"/proc/{world}/cmdline").read().startswith(f"swarm world [{name}]")
        assert _sockets(port, False) == modules
        assert run.pid not in _sockets(port, True) | _sockets(port, False)
        assert run.poll() is None, "the run ended before it was looked at"


def test_a_taken_listen_endpoint_fails_swarm_run_before_anything_starts(tmp_path):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        r = subprocess.run(swarm_cmd("run", *SMALL, "--out", str(tmp_path / "r"), "--listen",
                                     f"tcp/127.0.0.1:{port}"),
                           capture_output=True, text=True, timeout=60)
    assert r.returncode == 1
    assert f"something is listening at tcp/127.0.0.1:{port} already" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr and not (tmp_path / "r" / "credentials").exists()


@pytest.mark.parametrize("args,why", [
    (["run", "--listen", "nowhere"], "--listen must look like tcp/HOST:PORT"),
    (["run", "--name", "a/b"], "--name must be"),
    (["run", "--deadline", "0"], "--deadline must be a positive"),
    (["run", "--modules", "7"], "--modules 7 has no default setup"),
    (["world", "--listen", "tcp/127.0.0.1:1", "--connect", "tcp/127.0.0.1:2"], "not both"),
    (["module", "--id", "-1"], "--id must be"),
])
def test_bad_arguments_exit_2_with_one_line(args, why):
    r = subprocess.run(swarm_cmd(*args), capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1 and why in r.stderr, r.stderr


def test_launch_files_resolve():
    from pathlib import Path

    from agreeswarm.rules.config import RunConfig, load_toml
    from agreeswarm.swarm.swarm_settings import LAUNCH_KEYS
    files = sorted((Path(__file__).parent.parent / "launch").glob("*.toml"))
    assert {f.stem for f in files} >= {"fig2a-dgaps", "fig2b-agree-all-x10", "fig4a-agree-all",
                                       "fig4b-centralized"}
    for f in files:
        data = load_toml(f)
        cfg = RunConfig.from_dict({k: v for k, v in data.items() if k not in LAUNCH_KEYS},
                                  str(f)).resolved()
        assert cfg.modules in (15, 20)
        assert bus.check_name(data.get("name", bus.DEFAULT_NAME))


# every condition, and every scheme, in as few live runs as cover them: which kinds of
# agreement message each sends (the rest of a clean run's kinds every one sends), and
# episodes enough for zenoh-cli to start while the run goes on (the kinds come every
# episode, but for theta and bye at the end)
LIVE = [("dgaps", None, set(), 150), ("common-reward", None, set(), 150),
        ("centralized", None, {"counts"}, 150),
        ("agree-reward-step", "pairwise", {"agree"}, 50),
        ("agree-reward", "flood-mean", {"relay"}, 80),
        ("agree-all", "neighbour-average", {"agree"}, 30),
        ("agree-all", "flood", {"relay"}, 80), ("average-theta", None, {"consensus"}, 150)]
# what a clean run sends from its first episode to its end (hello, ping and ready come
# before the observer's command is printed; abort and report only when something fails)
EVERY_RUN = {"obs", "act", "end", "ended", "done", "theta", "bye", "frame", "episode",
             "status"}


@pytest.mark.swarm
@pytest.mark.parametrize("condition,scheme,agreement,episodes", LIVE,
                         ids=[f"{c}-{s}" if s else c for c, s, *_ in LIVE])
def test_zenoh_cli_decodes_every_message_of_a_live_run(tmp_path, condition, scheme,
                                                       agreement, episodes):
    """zenoh-cli's own `--decoder swarm`, run as swarm run's printed command says, on a
    whole run: not one decoder failure, no message it cannot read, every kind that the
    condition and scheme send seen."""
    name, ep = unique_name("dec"), f"tcp/127.0.0.1:{free_port()}"
    out = tmp_path / "swarm"
    flags = ["--agreement", scheme] if scheme else []
    with Group() as g:
        run = g.start(swarm_cmd("run", *SMALL, "--episodes", str(episodes), "--condition", condition,
                                *flags, "--quiet", "--out", str(out), "--listen", ep,
                                "--name", name),
                      stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        first = run.stderr.readline() + run.stderr.readline()
        argv = shlex.split(next(ln.strip() for ln in first.splitlines()
                                if ln.strip().startswith("zenoh ")))
        shown, errors = tmp_path / "shown.txt", tmp_path / "errors.txt"
        with open(shown, "w") as so, open(errors, "w") as se:
            cli = g.start([shutil.which("zenoh"), *argv[1:], "--line", "{key} {value}"],
                          stdout=so, stderr=se)
        _, err = run.communicate(timeout=300)
        assert run.returncode == 0, err
        assert shown.read_text(), "the run ended before zenoh-cli showed a message"
        wait_for(lambda: '"kind":"bye"' in shown.read_text() or cli.poll() is not None, 30,
                 "zenoh-cli to show the run's bye")
        os.killpg(cli.pid, signal.SIGKILL)
        cli.wait(timeout=10)
    lines = shown.read_text().splitlines()
    assert "failed" not in errors.read_text(), errors.read_text()[-3000:]
    kinds = {}
    for line in lines:
        key, value = line.split(" ", 1)
        msg = json.loads(value)
        assert key.startswith(f"swarm/{name}/") and "error" not in msg, line
        kinds[msg["kind"]] = kinds.get(msg["kind"], 0) + 1
    assert EVERY_RUN | agreement <= set(kinds), sorted(kinds)
    others = {"agree", "relay", "counts", "consensus"} - agreement
    assert not others & set(kinds), kinds  # what the condition does not send, nobody sent
