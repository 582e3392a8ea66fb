"""No module speaks for another, even through the flood: a dishonest module (tests/
dishonest.py), with its own real credentials, relays false records of module 3. Each is
caught by its signature, dropped, counted and reported, and the run stays the engine's;
without signatures the same lie changes the run. A liar that is the only path between
two modules stalls the flood, and the run fails naming it."""
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from agreeswarm.files.compare import differences
from swarmutil import (SMALL, Group, assert_same_run, free_port, run, sim, summary, swarm_cmd,
                       unique_name)

pytestmark = pytest.mark.swarm  # every test here starts a swarm

DISHONEST = Path(__file__).parent / "dishonest.py"


def swarm(tmp_path, args, how, liar=5, victim=3, closed=True, world_args=(), always=False):
    """A hand-started swarm on loopback, closed with swarm keys' certificates (or open):
    modules 0..N-1, the liar among them; (exit code, stderr, the world's output)."""
    n = int(args[args.index("--modules") + 1])
    name, port = unique_name("sig"), free_port()
    proto = "tls" if closed else "tcp"
    keys = tmp_path / "keys"
    if closed:
        r = subprocess.run(swarm_cmd("keys", str(keys), "--modules", str(n), "--name", name),
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == 0, r.stderr
    out = tmp_path / "swarm"
    logs = [tmp_path / f"module-{i}.err" for i in range(n)]
    with Group() as g:
        for i in range(n):
            argv = ["module", "--id", str(i), "--connect", f"{proto}/127.0.0.1:{port}",
                    "--name", name, "--state", str(tmp_path / "states" / str(i)),
                    "--timeout", "60"]
            argv += ["--credentials", str(keys / f"module-{i}.json")] if closed else []
            cmd = [sys.executable, str(DISHONEST), "--victim", str(victim), "--how", how,
                   *(["--always"] if always else []), *argv[1:]] if i == liar \
                else swarm_cmd(*argv)
            with logs[i].open("w") as log:
                g.start(cmd, stdout=subprocess.DEVNULL, stderr=log)
        code, _, err = run(g, swarm_cmd(
            "world", *args, "--trace", "--quiet", "--listen", f"{proto}/127.0.0.1:{port}",
            "--name", name, "--out", str(out), *world_args,
            *(["--credentials", str(keys / "world.json")] if closed else [])), timeout=170)
    said = "".join(f"module {i}: {f.read_text()}" for i, f in enumerate(logs))
    return code, err + said, out


ARGS = [*SMALL, "--episodes", "5", "--condition", "agree-all", "--agreement", "flood",
        "--seed", "71"]


@pytest.mark.parametrize("how", ["forge", "weight", "replay", "foreign"])
def test_a_false_record_is_caught_by_its_signature_and_the_run_is_the_engines(tmp_path, how):
    sim(tmp_path / "sim", ARGS)
    code, err, out = swarm(tmp_path, ARGS, how)
    assert code == 0, err
    # the same run as the engine's; the flood may take more rounds around the liar
    assert_same_run(out, tmp_path / "sim", rounds=False)
    s = summary(out)
    assert s["forgeries"] and all(f["forger"] == 5 and f["origin"] == 3
                                  for f in s["forgeries"]), s["forgeries"]
    reasons = [r for m in s["bad_messages"]["modules"].values() for r in m]
    assert any(r.startswith("a forged record") for r in reasons), reasons
    assert "module 5 sent a record of module 3 that module 3 did not sign" in err


def test_without_signatures_the_same_lie_changes_the_run(tmp_path):
    """An open swarm signs nothing: honest modules take the forged record, and their theta
    is not the engine's. (So the test above can fail.)"""
    sim(tmp_path / "sim", ARGS)
    code, err, out = swarm(tmp_path, ARGS, "forge", closed=False)
    assert code == 0, err
    assert differences(out, tmp_path / "sim", rounds=False)
    got, want = (np.load(d / "policies.npz")["theta"] for d in (out, tmp_path / "sim"))
    fooled = [i for i in range(6) if i != 5 and not np.allclose(got[i], want[i])]
    assert fooled, "no honest module took the forgery"


def test_a_liar_that_is_the_only_path_stalls_the_flood_and_the_run_fails_naming_it(tmp_path):
    """Three modules in a line: module 1, in the middle, forges module 0's record to
    module 2, which can get the true one through module 1 only. The flood cannot end:
    the world runs the episode again, three times, then fails, naming module 1."""
    args = ["--modules", "3", "--shape", "3x1", "--steps", "1", "--episodes", "2",
            "--condition", "agree-reward", "--agreement", "flood", "--seed", "72"]
    code, err, out = swarm(tmp_path, args, "forge", liar=1, victim=0, always=True,
                           world_args=["--timeout", "3"])
    assert code == 1, err
    assert "module 1 sent records of module 0 that module 0 did not sign (3 times)" in err, err
    s = summary(out)
    assert s["status"].startswith("failed") and "module 1 sent records of module 0" in \
        s["status"]
    assert s["episodes"] == 0  # no result was made from the forged record


def test_a_liar_that_signs_its_own_record_badly_is_named_not_its_neighbour(tmp_path):
    """Module 0, at the end of a line, sends its own record with a signature of another
    run. Module 1 checks it too, though it came from its origin, and drops it: module 2
    never sees it through module 1, so module 1 is never blamed. The run fails naming
    module 0."""
    args = ["--modules", "3", "--shape", "3x1", "--steps", "1", "--episodes", "2",
            "--condition", "agree-reward", "--agreement", "flood", "--seed", "73"]
    code, err, out = swarm(tmp_path, args, "own", liar=0, victim=0,
                           world_args=["--timeout", "3"])
    assert code == 1, err
    assert "module 0 sent its own record under a signature not its own" in err, err
    assert "module 1 sent" not in err, err
    assert summary(out)["episodes"] == 0
