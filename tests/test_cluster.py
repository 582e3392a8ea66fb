"""swarm reproduce --scheduler: the sweep on a Dask cluster of real processes (a scheduler
and workers started with Dask's own command line, on loopback ports), against the local
pool; a worker killed mid-sweep; and the errors of a cluster that cannot be used."""
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from agreeswarm.cli import main
from agreeswarm.cli.experiments import cluster
from swarmutil import Group, free_port, wait_for

dask = pytest.importorskip("dask.distributed", reason="the extra .[cluster] is not installed")
DASK = shutil.which("dask") or str(Path(sys.executable).parent / "dask")
TABLES = ("table1.csv", "comparisons.csv", "final_performance.csv", "fig3a.csv", "fig3b.csv",
          "verdicts.csv")


def start_cluster(g: Group, tmp: Path, workers: int = 2, env=None) -> tuple[str, list]:
    """A scheduler and ``workers`` single-thread workers, each a process group of its own."""
    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    g.start([DASK, "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    procs = [start_worker(g, address, tmp / f"w{k}", env) for k in range(workers)]
    return address, procs


def start_worker(g: Group, address: str, d: Path, env=None):
    d.mkdir(parents=True, exist_ok=True)
    return g.start([DASK, "worker", address, "--nthreads", "1", "--nworkers", "1",
                    "--no-dashboard", "--local-directory", str(d)],
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                   env={**os.environ, **(env or {})}, cwd=d)


def workers_up(address: str, n: int) -> None:
    from dask.distributed import Client
    wait_for(lambda: _count(Client, address) >= n, 90, f"{n} Dask workers at {address}")


def _count(Client, address) -> int:
    try:
        with Client(address, timeout=5) as c:
            return len(c.scheduler_info()["workers"])
    except OSError:
        return 0


def tables(out: Path) -> dict[str, str]:
    """The report's tables, and every run's curve (what is not a time)."""
    got = {name: (out / name).read_text() for name in TABLES if (out / name).exists()}
    got.update({str(p.relative_to(out)): p.read_text()
                for p in sorted((out / "runs").glob("*/*/seed*/curve.csv"))})
    return got


@pytest.mark.swarm
def test_a_sweep_on_a_dask_cluster_gives_the_tables_of_the_local_pool(tmp_path, tiny):
    with Group() as g:
        address, _ = start_cluster(g, tmp_path)
        workers_up(address, 2)
        out = tmp_path / "tiny"
        assert main(["reproduce", "--profile", "tiny", "--out", str(out), "--scheduler",
                     address, "--quiet"]) == 0
    assert len(tables(out)) > len(TABLES) and tables(out) == tables(tiny)
    # every file of every run came back from its worker
    assert sorted(p.relative_to(out) for p in (out / "runs").rglob("*") if p.is_file()) == \
        sorted(p.relative_to(tiny) for p in (tiny / "runs").rglob("*")
               if p.is_file())


@pytest.mark.swarm
def test_a_worker_killed_mid_sweep_changes_nothing(tmp_path, tiny):
    out = tmp_path / "tiny"
    with Group() as g:
        address, workers = start_cluster(g, tmp_path)
        workers_up(address, 2)
        sweep = g.start([sys.executable, "-m", "agreeswarm.cli", "reproduce", "--profile",
                         "tiny", "--out", str(out), "--scheduler", address, "--quiet"],
                        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        wait_for(lambda: any((out / "runs").glob("*/*/seed*/summary.json"))
                 or sweep.poll() is not None, 120, "the first run to come back")
        assert sweep.poll() is None, "the sweep ended before a worker could be killed"
        os.killpg(workers[0].pid, signal.SIGKILL)  # mid-sweep: its run goes elsewhere
        _, err = sweep.communicate(timeout=300)
    assert sweep.returncode == 0, err
    assert tables(out) == tables(tiny)


def test_an_address_with_an_unknown_scheme_is_refused_naming_it(capsys):
    with pytest.raises(SystemExit) as e:
        main(["reproduce", "--profile", "tiny", "--out", "/nonexistent/x", "--scheduler",
              "udp://127.0.0.1:8786"])
    assert e.value.code == 2
    assert "tcp://HOST:PORT" in capsys.readouterr().err
    for bad in ("tcp://nohost", "local:0", "local:x", "127.0.0.1:8786"):
        with pytest.raises(ValueError, match="--scheduler must be"):
            cluster.check_address(bad)


def test_an_unreachable_scheduler_fails_within_its_timeout(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(cluster, "CONNECT_TIMEOUT", 1.0)
    t0 = time.monotonic()
    code = main(["reproduce", "--profile", "tiny", "--out", str(tmp_path / "r"), "--scheduler",
                 f"tcp://127.0.0.1:{free_port()}", "--quiet"])
    assert code == 1 and time.monotonic() - t0 < 30
    err = capsys.readouterr().err
    assert "cannot reach the Dask scheduler at tcp://127.0.0.1:" in err and "within 1 s" in err


@pytest.mark.swarm
def test_a_worker_with_another_build_is_refused_by_name(tmp_path):
    """A worker that imports a copy of the package with one file changed."""
    import agreeswarm
    copy = tmp_path / "other"
    shutil.copytree(Path(agreeswarm.__file__).parent, copy / "agreeswarm",
                    ignore=shutil.ignore_patterns("__pycache__"))
    with (copy / "agreeswarm" / "stats.py").open("a") as f:
        f.write("\n# another build\n")
    with Group() as g:
        address, _ = start_cluster(g, tmp_path, workers=1, env={"PYTHONPATH": str(copy)})
        workers_up(address, 1)
        r = subprocess.run([sys.executable, "-m", "agreeswarm.cli", "reproduce", "--profile",
                            "tiny", "--out", str(tmp_path / "r"), "--scheduler", address,
                            "--quiet"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 1, r.stderr
    assert "run another build of agreeswarm" in r.stderr and "tcp://127.0.0.1:" in r.stderr
    assert cluster.build_digest() in r.stderr and "Traceback" not in r.stderr
    assert not any((tmp_path / "r" / "runs").glob("*/*/seed*"))


def test_without_dask_the_option_is_an_error_naming_the_extra(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "dask.distributed", None)  # import fails, as uninstalled
    code = main(["reproduce", "--profile", "tiny", "--out", str(tmp_path / "r"), "--scheduler",
                 "local:2", "--quiet"])
    assert code == 1
    assert "needs Dask" in capsys.readouterr().err and ".[cluster]" in cluster.EXTRA
