"""Where a sweep's runs go: the local pool of processes, or a Dask cluster.

``swarm reproduce --scheduler ADDRESS`` sends each run to a Dask cluster: ``tcp://HOST:PORT``
(or ``tls://``) is a scheduler that is running already, ``local:N`` a cluster of N
worker processes on this machine. Without it, runs go to a process pool, as always.

Workers share no file system with the driver. A remote run writes into a temporary
folder on its worker and returns the folder's files; the driver writes them into the
sweep's folder, atomically (``sweep.py``). A worker that dies mid-run has its run
started again elsewhere by the scheduler. Every worker must import the driver's
build of the package: a digest of its source is compared, and a worker with
another is refused by name.
"""
from __future__ import annotations

import concurrent.futures as cf
import hashlib
import multiprocessing
import re
import shutil
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

EXTRA = "pip install 'agreeswarm[cluster]' (in a clone: pip install -e '.[cluster]')"
CONNECT_TIMEOUT = 10.0  # seconds to reach a scheduler
ADDRESS_RE = re.compile(r"^(?:(tcp|tls)://\[?[^\s/\]]+\]?:\d+|local:(\d+))$")


class ClusterError(RuntimeError):
    """A cluster that cannot run this sweep; the message names what and why."""


def pool(jobs: int) -> cf.ProcessPoolExecutor:
    """The local pool: ``jobs`` processes forked from this one."""
    return cf.ProcessPoolExecutor(max_workers=jobs, mp_context=multiprocessing.get_context("fork"))


def check_address(text: str) -> str:
    """``--scheduler``'s value: tcp://HOST:PORT, tls://HOST:PORT or local:N (N >= 1)."""
    m = ADDRESS_RE.match(text or "")
    if not m or (m.group(2) is not None and int(m.group(2)) < 1):
        raise ValueError(f"--scheduler must be tcp://HOST:PORT, tls://HOST:PORT or local:N "
                         f"(N >= 1), got {text!r}")
    return text


def build_digest() -> str:
    """The version and a digest of every source file of this build of the package (the
    version alone does not change from one commit to the next)."""
    import agreeswarm
    import agreeswarm.module_node
    import agreeswarm.world_server
    h = hashlib.sha256(agreeswarm.__version__.encode())
    subs = ("world_server", "module_node")  # inside agreeswarm/ when installed, beside it
    for pkg in (agreeswarm, agreeswarm.world_server, agreeswarm.module_node):
        root = Path(pkg.__file__).parent
        for f in sorted(root.rglob("*.py")):
            rel = f.relative_to(root)
            if pkg is agreeswarm and rel.parts[0] in subs:
                continue  # hashed as its own package, wherever it lies
            h.update(f"{pkg.__name__}/{rel.as_posix()}\0".encode() + f.read_bytes())
    return f"{agreeswarm.__version__}+{h.hexdigest()[:16]}"


def run_remote(cfg_dict: dict, tensorboard: int | None = None,
               rerun: int | None = None) -> dict[str, bytes]:
    """On a worker: one learning run in a temporary folder; its files, by relative path."""
    from ...rules.config import RunConfig
    from ...engine.sim import simulate
    with tempfile.TemporaryDirectory(prefix="agreeswarm-run-") as d:
        out = Path(d) / "run"
        simulate(RunConfig.from_dict(cfg_dict), out=out, force=True, plot=False,
                 tensorboard=tensorboard, rerun=rerun)
        return {f.relative_to(out).as_posix(): f.read_bytes()
                for f in sorted(out.rglob("*")) if f.is_file()}


def write_files(files: dict[str, bytes], tmp: Path, final: Path) -> None:
    """A remote run's files into ``tmp``, renamed to ``final`` when all are written."""
    if tmp.exists():
        shutil.rmtree(tmp)
    for rel, data in files.items():
        p = tmp / rel
        if Path(rel).is_absolute() or ".." in Path(rel).parts:
            raise ClusterError(f"a worker returned a file outside its run folder: {rel!r}")
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(data)
    if final.exists():
        shutil.rmtree(final)
    tmp.rename(final)


class Runner:
    """An executor for the sweep's runs, and what the progress line says of it."""

    def __init__(self, executor: cf.Executor, label: str, client=None):
        self.executor, self.label, self.client = executor, label, client

    @property
    def remote(self) -> bool:
        """Do the runs go to other processes' folders (a Dask cluster's workers)?"""
        return self.client is not None

    def status(self) -> str:
        """Workers and the runs under way, for the progress line (remote only)."""
        if self.client is None:
            return ""
        try:
            busy, threads = self.client.processing(), self.client.nthreads()
        except Exception:  # the scheduler is busy or away: say nothing this time
            return ""
        # a worker holds more runs than it has threads: the others wait there
        under_way = sum(min(len(v), threads.get(w, 1)) for w, v in busy.items())
        return f"  {len(busy)} workers, {under_way} runs under way"


@contextmanager
def runner(scheduler: str | None, jobs: int) -> Iterator[Runner]:
    """The local pool of ``jobs`` processes, or the Dask cluster at ``scheduler``."""
    if not scheduler:
        ex = pool(jobs)
        try:
            yield Runner(ex, f"{jobs} processes")
        except BaseException:  # Ctrl-C: the runs under way are not waited for
            ex.shutdown(wait=False, cancel_futures=True)
            raise
        ex.shutdown(wait=True)
        return
    check_address(scheduler)
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError:
        raise ClusterError(f"--scheduler needs Dask, which is not installed: {EXTRA}") from None
    cluster = None
    try:
        if scheduler.startswith("local:"):
            n = int(scheduler.split(":", 1)[1])
            cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                   dashboard_address=None)
            address = cluster.scheduler_address
        else:
            address = scheduler
        try:
            client = Client(address, timeout=CONNECT_TIMEOUT)
        except (OSError, TimeoutError) as e:
            raise ClusterError(f"cannot reach the Dask scheduler at {address} within "
                               f"{CONNECT_TIMEOUT:g} s: {e}") from None
        with client:
            check_workers(client, address)
            yield Runner(client.get_executor(pure=False),
                         f"the Dask cluster at {scheduler} "
                         f"({len(client.scheduler_info()['workers'])} workers)", client)
    finally:
        if cluster is not None:
            cluster.close()


def check_workers(client, address: str) -> None:
    """Every worker there runs this build of the package; none is an error too."""
    if not client.scheduler_info()["workers"]:
        try:
            client.wait_for_workers(1, timeout=CONNECT_TIMEOUT)
        except (TimeoutError, OSError):
            raise ClusterError(f"the Dask scheduler at {address} has no workers (waited "
                               f"{CONNECT_TIMEOUT:g} s)") from None
    mine = build_digest()
    try:
        theirs = client.run(build_digest)
    except Exception as e:  # a worker without the package cannot even unpickle the call
        raise ClusterError(f"a worker of {address} cannot import agreeswarm ({type(e).__name__}: "
                           f"{e}); install this build on every worker: {EXTRA}") from None
    wrong = {w: v for w, v in theirs.items() if v != mine}
    if wrong:
        names = "; ".join(f"{w} runs {v}" for w, v in sorted(wrong.items()))
        raise ClusterError(f"workers of {address} run another build of agreeswarm than this "
                           f"one ({mine}): {names}. Install this build on them, or stop them")
