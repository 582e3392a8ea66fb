"""swarm run's process group: the zygote that forks the modules, and which exits the
launcher starts again. Real processes, no swarm."""
import os
import signal
import sys
import time

from agreeswarm import exits
from agreeswarm.cli.launcher import WORLD, Forked, Swarm, _supervise
from agreeswarm.cli.parts import MODULE_ENTRY
from agreeswarm.swarm.launch_record import Launch
from agreeswarm.swarm.zygote import Zygote


def wait(p, seconds=30.0):
    limit = time.monotonic() + seconds
    while p.poll() is None and time.monotonic() < limit:
        time.sleep(0.02)
    return p.returncode


def test_a_module_that_exits_at_once_is_heard_even_before_it_is_registered():
    """Its exit may reach the launcher before it has noted the pid: it is kept by pid."""
    z = Zygote(sys.executable, "test", MODULE_ENTRY, None)
    try:
        pids = [z.fork(f"module {k}", ["--id", "-1"]) for k in range(5)]  # exit 2 at once
        assert [wait(Forked(pid, z)) for pid in pids] == [exits.USAGE] * 5
    finally:
        z.proc.kill()
        z.proc.wait()
        z.close()


def test_the_modules_of_a_zygote_that_dies_are_seen_to_exit(tmp_path):
    z = Zygote(sys.executable, "test", MODULE_ENTRY, 0)  # a group of its own, killed whole at the end
    try:
        pid = z.fork("module 0", ["--id", "0", "--connect", "tcp/127.0.0.1:9", "--timeout",
                                  "60", "--state", str(tmp_path / "state"),
                                  "--parent", str(z.proc.pid)])  # as swarm run forks them
        f = Forked(pid, z)
        time.sleep(0.5)
        assert f.poll() is None  # trying to reach a router that is not there
        z.proc.kill()  # the zygote dies; its child dies with it (PR_SET_PDEATHSIG)
        assert wait(f) is not None
    finally:
        try:
            os.killpg(z.proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        z.proc.wait()
        z.close()


def test_ps_shows_each_process_by_role_id_and_swarm(tmp_path):
    """What ps and top show: `swarm module 3 [net7]`, `swarm zygote [net7]`, not python."""
    z = Zygote(sys.executable, "net7", MODULE_ENTRY, 0)
    try:
        pid = z.fork("module 3", ["--id", "3", "--name", "net7", "--connect",
                                  "tcp/127.0.0.1:9", "--timeout", "60", "--state",
                                  str(tmp_path / "state")])
        cmdline = f"/proc/{pid}/cmdline"
        limit = time.monotonic() + 20
        while "swarm module" not in open(cmdline).read() and time.monotonic() < limit:
            time.sleep(0.05)  # the title is set as the module starts
        assert open(cmdline).read().rstrip("\0") == "swarm module 3 [net7]"
        assert open(f"/proc/{z.proc.pid}/cmdline").read().rstrip("\0") == \
            "swarm zygote [net7]"
    finally:
        os.killpg(z.proc.pid, signal.SIGKILL)
        z.proc.wait()
        z.close()


def test_a_world_that_fails_between_two_looks_fails_the_run(tmp_path):
    """The world exits with 1 just after the launcher last saw it running, when every
    module has exited already: the run failed, not finished."""
    class Late:  # running for its first two polls, then exited with 1
        pid, returncode, polls = 1, None, 0

        def poll(self):
            self.polls += 1
            self.returncode = 1 if self.polls > 2 else None
            return self.returncode

    class Stopped:  # a module the world stopped
        pid, returncode = 2, exits.STOPPED

        def poll(self):
            return self.returncode
    sw = Swarm()
    sw.procs = {WORLD: Late(), "module 0": Stopped()}
    assert _supervise(sw, tmp_path, restarts=1, timeout=10) == exits.FAILED


def test_a_module_that_cannot_run_is_not_started_again(tmp_path, capsys):
    """Exit code 4 (its settings or its state folder): it would fail the same way again."""
    sw = Swarm()
    sw.start("the world server", [sys.executable, "-c", "import time; time.sleep(2)"])
    sw.start("module 0", [sys.executable, "-c", f"import sys; sys.exit({exits.UNUSABLE})"])
    sw.modules["module 0"] = Launch("module")
    try:
        assert _supervise(sw, tmp_path, restarts=3, timeout=10) == exits.OK
    finally:
        sw.stop()
    err = capsys.readouterr().err
    assert "cannot run with this run's settings or its state folder" in err
    assert "starting it again" not in err


def test_a_ctrl_c_while_swarm_run_stops_its_children_comes_after_they_are_stopped(
        tmp_path, monkeypatch, capsys):
    """A run that has ended stops its children (SIGTERM, then SIGKILL after a grace, every
    one reaped). A Ctrl-C in the middle of that waits until it is done, then stops swarm
    run as a Ctrl-C does; it does not cut the stop short and leave children unkilled."""
    from agreeswarm.cli import launcher, main

    stops = []

    class Children:  # what _launch starts, without a process
        def __init__(self, log):
            self.procs = {}

        def start(self, *a, **kw):
            pass

        start_zygote = start_modules = start

        def stop(self):
            stops.append("begun")
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.05)  # a KeyboardInterrupt now would leave the stop cut short
            stops.append("whole")

    def run(launch, entry):  # the launcher's cmd_run, on a plan of no module
        return launcher._launch(launch, entry, launcher.Plan(launch.swarm.listen, {}))
    monkeypatch.setattr(launcher, "Swarm", Children)
    monkeypatch.setattr(launcher, "_supervise", lambda *a: exits.FAILED)  # the run failed
    monkeypatch.setattr(launcher, "cmd_run", run)
    old = {s: signal.getsignal(s) for s in (signal.SIGTERM, signal.SIGINT)}
    try:
        assert main(["run", "--out", str(tmp_path / "o")]) == exits.INTERRUPTED
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    assert stops == ["begun", "whole"]
    assert capsys.readouterr().err.strip().endswith("interrupted")
