"""The swarm's memory: the sum of every process's PSS, sampled through a run, and its peak.

    python benchmarks/memory.py [--modules 100] [--shape 10x10] [--steps 100]
                                [--episodes 3] [--hosts 8] [--arms plain,hosts]
                                [--pairs 1] [--every 0.5]

Arms, in turns (``benchmarks/harness.py``): ``plain``, a `swarm run` on this machine;
``hosts``, the same run with ``--hosts K`` (network namespaces, a Zenoh router per host:
root only; left out, and said so, without root) (the swarm's sessions have Zenoh's
shared memory off: before, with Zenoh's default, 100 modules held 5.0 to 6.1 GB; see the
commit that turned it off). Every ``--every`` seconds it sums the PSS (proportional set
size: a page shared by n processes counts 1/n in each, so the sum is what the swarm
holds) of every process in the run's session (the launcher, the world, the zygote, the
modules, the host routers), read from ``/proc/<pid>/smaps_rollup``. It prints each run's
peak and the processes then, the share of each kind of process at the peak, and the
command's wall time, with a 20-million-iteration Python loop's time before and after.
Memory does not drift with the machine's speed as time does; the turns are for the wall
time beside it.

A report, not a test: it asserts nothing.
"""
from __future__ import annotations

import argparse
import os
import sys
import threading
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import harness  # noqa: E402

THIS = harness.Build("this", sys.executable)
KINDS = ("swarm module", "swarm world", "swarm router", "swarm zygote")


def pss_kb(pid: int) -> int | None:
    """The process's PSS in kB, or None if it is gone (or not ours to read)."""
    try:
        with open(f"/proc/{pid}/smaps_rollup") as f:
            for line in f:
                if line.startswith("Pss:"):
                    return int(line.split()[1])
    except OSError:
        return None
    return None


def kind_of(pid: int) -> str:
    """The process's role, from its title (set by each swarm process), else "other"."""
    try:
        cmd = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return "other"
    return next((k for k in KINDS if cmd.startswith(k)), "launcher" if "run" in cmd
                else "other")


def session_pids(sid: int) -> list[int]:
    out = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                if os.getsid(int(d)) == sid:
                    out.append(int(d))
            except OSError:
                continue
    return out


class Sampler:
    """A thread that sums the PSS of session ``sid``'s processes every ``every`` s and
    keeps the peak: (kB, processes, kB by kind)."""

    def __init__(self, sid: int, every: float):
        self.sid, self.every = sid, every
        self.peak: tuple[int, int, Counter] = (0, 0, Counter())
        self.samples = 0
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            total, by_kind, n = 0, Counter(), 0
            for pid in session_pids(self.sid):
                kb = pss_kb(pid)
                if kb is not None:
                    total, n = total + kb, n + 1
                    by_kind[kind_of(pid)] += kb
            self.samples += 1
            if total > self.peak[0]:
                self.peak = (total, n, by_kind)
            self._stop.wait(self.every)

    def stop(self) -> tuple[int, int, Counter]:
        self._stop.set()
        self._t.join()
        return self.peak


def one_run(report: harness.Report, arm: str, args, options: list[str]) -> None:
    extra = ["--hosts", str(args.hosts)] if arm == "hosts" else []
    with harness.Swarm(THIS, [*options, *extra]) as run:
        sampler = Sampler(run.proc.pid, args.every)  # the run's session is its pid's
        try:
            s = run.summary()
        finally:
            kb, n, by_kind = sampler.stop()
    report.add(arm, "peak PSS GB", kb / 1e6, ".2f")
    report.add(arm, "processes", n, ".0f")
    for k in ("swarm module", "swarm zygote", "swarm world", "swarm router"):
        if by_kind.get(k):
            report.add(arm, f"{k.split()[1]}s GB", by_kind[k] / 1e6, ".3f")
    report.add(arm, "per module MB", by_kind.get("swarm module", 0) / 1e3 / args.modules,
               ".1f")
    report.add(arm, "command s", s["command_s"], ".1f")
    print(f"  {arm}: peak {kb / 1e6:.2f} GB over {n} processes ({sampler.samples} samples); "
          + ", ".join(f"{k} {v / 1e6:.3f} GB" for k, v in by_kind.most_common())
          + f"; {s['command_s']:.1f} s", flush=True)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--modules", type=int, default=100)
    p.add_argument("--shape", default="10x10")
    p.add_argument("--steps", type=int, default=100)
    p.add_argument("--episodes", type=int, default=3)
    p.add_argument("--condition", default="agree-all")
    p.add_argument("--hosts", type=int, default=8, help="K of the hosts arm")
    p.add_argument("--arms", default="plain,hosts", help="of plain, hosts")
    p.add_argument("--pairs", type=int, default=1, help="turns of both arms")
    p.add_argument("--every", type=float, default=0.5, help="seconds between samples")
    args = p.parse_args()
    options = ["--modules", str(args.modules), "--shape", args.shape, "--steps",
               str(args.steps), "--episodes", str(args.episodes), "--condition",
               args.condition, "--timeout", "300"]
    arms = [a for a in args.arms.split(",") if a]
    if "hosts" in arms and os.geteuid() != 0:
        arms.remove("hosts")
        print("memory: not root: no hosts arm (swarm run --hosts needs root)", flush=True)
    report = harness.Report(f"the swarm's memory: {args.modules} modules, {args.shape}, "
                            f"T = {args.steps}, {args.episodes} episodes of "
                            f"{args.condition}; arms {', '.join(arms)}, {args.pairs} turns")
    for turn, order in harness.turns(arms, args.pairs):
        print(f"turn {turn + 1}: {', '.join(order)}", flush=True)
        for arm in order:
            one_run(report, arm, args, options)
    report.end()


if __name__ == "__main__":
    main()
