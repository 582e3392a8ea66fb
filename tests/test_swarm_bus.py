"""The wire: key expressions, the msgpack schema and its checks, the zenoh-cli decoder,
and what zenoh-cli shows of a live swarm."""
import json
import os
import shlex
import shutil
import signal
import subprocess
import sys
import threading

import msgpack
import pytest
import zenoh

from agreeswarm import bus
from agreeswarm.bus import BadMessage, Keys, decode, encode
from swarmutil import SMALL, Group, free_port, swarm_cmd, unique_name, wait_for

RUN = "0123456789abcdef"


def test_keys_name_each_kind_and_parse_back():
    k = Keys("lab")
    assert k.obs(3) == "swarm/lab/module/3/obs"
    assert k.agree(4, 7) == "swarm/lab/module/4/agree/7"
    assert k.to_world("act", 2) == "swarm/lab/world/act/2"
    assert k.parse(k.obs(3)) == ("obs", "3", None)
    assert k.parse(k.agree(4, 7)) == ("agree", "4", 7)
    assert k.parse(k.relay(4, 7)) == ("relay", "4", 7)
    assert k.parse(k.hello) == ("hello", "*", None)
    assert k.parse(k.counts(5)) == ("counts", "*", 5)
    assert k.parse(k.to_world("done", 9)) == ("done", "world", 9)
    assert k.module_of_token(k.alive_module(12)) == 12 and k.module_of_token(k.alive_world) is None
    for key in ("swarm/other/world/act/1", "swarm/lab/world/act/x", "swarm/lab/world/nope/1",
                "swarm/lab/world/agree/1", "swarm/lab/module/3/agreed",
                "swarm/lab/module/3/obs/extra", "swarm/lab/module/3/agree", "swarm/lab/**"):
        with pytest.raises(BadMessage):
            k.parse(key)
    with pytest.raises(ValueError):
        Keys("a/b")


def test_every_kind_round_trips():
    samples = {
        "obs": dict(e=1, g=0, t=2, o=255, dx=-1, missed=False, links=[0, 4]),
        "end": dict(e=1, g=2, R=2.0, mean=None, dx=0, missed=True, links=[-1, 2, -1, 3]),
        "agree": dict(src=2, e=0, g=0, stage="end", t=8, round=3, phase=0, R=0.5,
                      rows=bytes([3, 9]), vals=b"\0" * 160, quiet=b"\x05"),
        "relay": dict(src=2, e=0, g=1, round=1, complete=False, have=b"\x04", ids=[1, 2],
                      Rs=[1.0, 0.0], ws=[3.0, 2.0], rows=[b"", b""], vals=[b"", b""]),
        "act": dict(src=1, e=0, g=0, t=0, a=8),
        "done": dict(src=1, e=0, g=0, R=0.5, rounds=12),
        "hello": dict(e=3, g=1),
        "ready": dict(src=1, e=3, g=1, cause=""),
    }
    for kind, fields in samples.items():
        msg = decode(kind, encode(kind, RUN, **fields), RUN, 6, fields.get("src"))
        assert {k: msg[k] for k in fields} == fields


def pack(kind, run, **fields):
    """A payload in the wire's layout with the fields given (junk: some left out, some
    extra, some of the wrong type)."""
    values = [bus.PROTOCOL, run]
    for name in bus.NAMES[kind][2:]:
        if name in fields:
            values.append(fields.pop(name))
        else:
            break
    return msgpack.packb([*values, *fields.values()])


@pytest.mark.parametrize("kind,payload,why", [
    ("act", b"\xc1", "not msgpack"),
    ("act", msgpack.packb({"v": 4}), "not a msgpack array"),
    ("act", msgpack.packb([99, RUN]), "protocol version"),
    ("act", pack("act", RUN, src=1, e=0, g=0, t=0), "missing field 'a'"),
    ("act", pack("act", RUN, src=1, e=0, g=0, t=0, a=True), "field 'a' must be int"),
    ("act", pack("act", RUN, src=1, e=0, g=0, t=0, a=9), "outside 0..8"),
    ("act", pack("act", RUN, src=1, e=0, g=0, t=0, a=-1), "outside 0..8"),
    ("act", pack("act", RUN, src=2, e=0, g=0, t=0, a=1), "does not match the key"),
    ("act", pack("act", RUN, src=1, e=-1, g=0, t=0, a=1), "negative"),
    ("act", pack("act", "other", src=1, e=0, g=0, t=0, a=1), "another run"),
    ("act", pack("act", RUN, src=1, e=0, g=0, t=0, a=1, x=1), "unknown field"),
    ("done", pack("done", RUN, src=1, e=0, g=0, R=float("nan"), rounds=0), "field 'R' must be float"),
    ("obs", pack("obs", RUN, e=0, g=0, t=0, o=256, dx=0, missed=False, links=[]),
     "outside 0..255"),
    ("obs", pack("obs", RUN, e=0, g=0, t=0, o=1, dx=0, missed=False, links=list(range(9))),
     "at most 8"),
    ("obs", pack("obs", RUN, e=0, g=0, t=0, o=1, dx=0, missed=False, links=[9]),
     "not a module id"),
    ("agree", pack("agree", RUN, src=1, e=0, g=0, stage="end", t=8, round=1, phase=0, R=0.0,
                     rows=bytes([1]), vals=b"\0" * 8, quiet=b""), "vals holds"),
    ("agree", pack("agree", RUN, src=1, e=0, g=0, stage="end", t=8, round=1, phase=0, R=0.0,
                     rows=bytes([5, 2]), vals=b"\0" * 160, quiet=b""), "ascending"),
    ("agree", pack("agree", RUN, src=1, e=0, g=0, stage="later", t=8, round=1, phase=0, R=0.0,
                     rows=b"", vals=b"", quiet=b""), "stage"),
    ("relay", pack("relay", RUN, src=1, e=0, g=0, round=1, complete=True, have=b"", ids=[0, 2],
                     Rs=[1.0], ws=[1.0], rows=[b""], vals=[b""]), "lists of one length"),
    ("relay", pack("relay", RUN, src=1, e=0, g=0, round=1, complete=True, have=b"", ids=[2, 0],
                     Rs=[1.0, 1.0], ws=[1.0, 1.0], rows=[b"", b""], vals=[b"", b""]),
     "ascending"),
    ("relay", pack("relay", RUN, src=1, e=0, g=0, round=1, complete=True, have=b"", ids=[0],
                     Rs=[1.0], ws=[0.0], rows=[b""], vals=[b""]), "not positive"),
])
def test_malformed_payloads_are_refused_with_the_reason(kind, payload, why):
    with pytest.raises(BadMessage, match=why):
        decode(kind, payload, RUN, 6, 1 if "src" in bus.SCHEMA[kind] else None)


def test_decoder_prints_one_json_line():
    out = bus.zenoh_cli_decoder("swarm/x/world/act/1", encode("act", RUN, src=1, e=0, g=0, t=3, a=4))
    assert "\n" not in out
    assert json.loads(out) == {"kind": "act", "v": bus.PROTOCOL, "run": RUN, "src": 1, "e": 0,
                               "g": 0, "t": 3, "a": 4}
    msg = json.loads(bus.zenoh_cli_decoder(
        "swarm/x/module/2/agree/1",
        encode("agree", RUN, src=1, e=0, g=0, stage="end", t=8, round=1, phase=0, R=0.5,
               rows=bytes([7]), vals=bytes(80), quiet=b"\x01")))
    assert msg["rows"] == [7] and msg["vals"] == [[0.0] * 10] and msg["quiet"][0] == 1
    bad = json.loads(bus.zenoh_cli_decoder("swarm/x/world/act/1", b"\xc1"))
    assert bad["kind"] == "act" and "not msgpack" in bad["error"]


def test_decoder_is_registered_for_zenoh_cli():
    from importlib.metadata import entry_points
    (ep,) = [e for e in entry_points(group="zenoh_cli.codecs.decoders") if e.name == "swarm"]
    assert ep.load() is bus.zenoh_cli_decoder


@pytest.mark.skipif(shutil.which("zenoh") is None, reason="zenoh-cli is not installed")
def test_the_observer_command_shows_a_live_swarm_and_may_not_publish(tmp_path):
    """The command swarm run prints, zenoh-cli with the observer's read-only credentials,
    shows decoded messages; what the observer publishes reaches nobody.

    The junk goes from a session of the observer's own config file, in this process: a
    `zenoh put` process takes seconds to start on a loaded machine, and could miss the
    run it is meant to disturb."""
    name, ep = unique_name("cli"), f"tcp/127.0.0.1:{free_port()}"
    out = tmp_path / "swarm"
    with Group() as g:
        run = g.start(swarm_cmd("run", *SMALL, "--episodes", "60", "--condition",
                                "agree-reward", "--quiet", "--out", str(out), "--listen", ep,
                                "--name", name),
                      stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        first = run.stderr.readline() + run.stderr.readline()
        command = next(ln.strip() for ln in first.splitlines() if ln.strip().startswith("zenoh "))
        argv = shlex.split(command)
        assert argv[:3] == ["zenoh", "--mode", "client"] and "--decoder" in argv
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


@pytest.mark.parametrize("command", ["run", "world", "module"])
def test_every_command_has_help(command):
    r = subprocess.run([sys.executable, "-m", "agreeswarm.cli", command, "--help"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and "--name" in r.stdout


def test_launch_files_resolve():
    from pathlib import Path

    from agreeswarm.config import RunConfig, load_toml
    from agreeswarm.config import LAUNCH_KEYS
    files = sorted((Path(__file__).parent.parent / "launch").glob("*.toml"))
    assert {f.stem for f in files} >= {"fig2a-dgaps", "fig2b-agree-all-x10", "fig4a-agree-all",
                                       "fig4b-centralized"}
    for f in files:
        data = load_toml(f)
        cfg = RunConfig.from_dict({k: v for k, v in data.items() if k not in LAUNCH_KEYS},
                                  str(f)).resolved()
        assert cfg.modules in (15, 20)
        assert bus.check_name(data.get("name", bus.DEFAULT_NAME))
