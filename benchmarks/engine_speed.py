"""Episodes per second of ``swarm sim`` on one core, for every condition, beside an
earlier build of the engine measured in the same run.

    git worktree add /tmp/base <earlier commit>
    python benchmarks/engine_speed.py --baseline /tmp/base [--episodes 3000] [--pairs 3]
    python benchmarks/engine_speed.py --baseline /tmp/base --modules 100 --shape 10x10 \
        --steps 100 --episodes 300 --conditions dgaps,agree-all,centralized

Each figure is ``simulate()`` itself, as ``swarm sim`` runs it: the compiled engine, the
curve written to a run folder, the checkpoint and the policies at the end (no plot).
15 modules, T = 50, the default rates (or ``--modules``, ``--shape``, ``--steps``). Every
condition (or those of ``--conditions``) is run with ``neighbour-average``, and every
one that accepts it with ``flood``.

The machine's speed drifts, so the two builds run in turns: a process of the earlier
build runs every condition, then one of this build, ``--pairs`` times. Each row gives
both medians and the median ratio with its range over the turns. The first call of
each condition in a process compiles (or loads Numba's cache) and is not timed. The time
of a 20-million-iteration Python loop is printed before and after.

A report, not a test: it asserts nothing. The goal (issue 21) is 3,000 episodes/s for
every row, and three times the earlier build.
"""
from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(Path(__file__).resolve().parent))
from floors import python_loop_s  # noqa: E402

# a child: put the build's source first on sys.path, then time simulate() per spec
CHILD = r"""
import json, sys, tempfile, time
src, episodes, specs = sys.argv[1], int(sys.argv[2]), json.loads(sys.argv[3])
setup = json.loads(sys.argv[4]) if len(sys.argv) > 4 else {}
sys.path.insert(0, src)
import agreeswarm
assert agreeswarm.__file__.startswith(src), agreeswarm.__file__
from agreeswarm import RunConfig
from agreeswarm.sim import simulate
out = []
for cond, sch in specs:
    kw = dict(condition=cond, agreement=sch, seed=1, **setup)
    with tempfile.TemporaryDirectory() as d:
        simulate(RunConfig(**kw, episodes=3), f"{d}/warm", plot=False)
        t = time.perf_counter()
        res = simulate(RunConfig(**kw, episodes=episodes), f"{d}/run", plot=False)
        dt = time.perf_counter() - t
    out.append([episodes / dt, float(res.summary["final_com_displacement"])])
print(json.dumps(out))
"""


def specs(only=None) -> list[tuple[str, str]]:
    from agreeswarm import CONDITIONS
    from agreeswarm.conditions import condition
    conds = [c for c in CONDITIONS if only is None or c in only]
    rows = [(c, "neighbour-average") for c in conds]
    return rows + [(c, "flood") for c in conds if not condition(c).step_exchanges]


def in_build(src: Path, child: str, *args: str):
    """Run ``child`` (which puts ``src`` first on sys.path) in a process of its own; the
    JSON it prints."""
    r = subprocess.run([sys.executable, "-c", child, str(src), *args], capture_output=True,
                       text=True, cwd="/")
    if r.returncode:
        sys.exit(f"the build in {src} failed:\n{r.stderr}")
    return json.loads(r.stdout)


def measure(src: Path, episodes: int, rows, setup: dict) -> list[list[float]]:
    return in_build(src, CHILD, str(episodes), json.dumps(rows), json.dumps(setup))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--baseline", type=Path, metavar="DIR",
                   help="a checkout (git worktree) of the build to compare with")
    p.add_argument("--episodes", type=int, default=3000)
    p.add_argument("--pairs", type=int, default=3, help="turns of the two builds")
    p.add_argument("--modules", type=int, help="N (default 15)")
    p.add_argument("--shape", help="start rectangle WxH (needed beside --modules but 15, 20)")
    p.add_argument("--steps", type=int, help="episode length T")
    p.add_argument("--conditions", help="comma-separated conditions (default: all)")
    args = p.parse_args()
    from agreeswarm import CONDITIONS
    from agreeswarm.config import ConfigError, parse_shape
    only = args.conditions.split(",") if args.conditions else None
    if only and set(only) - set(CONDITIONS):
        p.error(f"--conditions: unknown {', '.join(sorted(set(only) - set(CONDITIONS)))}")
    try:
        shape = parse_shape(args.shape) if args.shape else None
    except ConfigError as e:
        p.error(str(e))
    setup = {k: v for k, v in (("modules", args.modules), ("shape", shape),
                               ("steps", args.steps)) if v is not None}
    rows = specs(only)
    builds = {"this": ROOT} | ({"baseline": args.baseline.resolve()} if args.baseline else {})
    where = ", ".join(f"{k} {args.shape if k == 'shape' else v}" for k, v in setup.items())
    where = where or "15 modules, T = 50"
    print(f"{where}, {args.episodes} episodes a run, swarm sim's path, one core; "
          f"{args.pairs} turns; builds: " + ", ".join(f"{k} {v}" for k, v in builds.items()))
    print(f"20M-iteration Python loop: {python_loop_s():.2f} s")
    got: dict[str, list] = {k: [] for k in builds}
    for turn in range(args.pairs):
        for name in reversed(builds):  # the baseline first in each turn
            got[name].append(measure(builds[name], args.episodes, rows, setup))
        print(f"turn {turn + 1}/{args.pairs} done", file=sys.stderr, flush=True)
    print(f"20M-iteration Python loop: {python_loop_s():.2f} s")
    head = f"{'condition':<18} {'scheme':<18} {'this ep/s':>9} {'CoM':>5}"
    if args.baseline:
        head += f" {'baseline':>9} {'ratio':>6} {'range':>12}"
    print(head)
    for i, (cond, sch) in enumerate(rows):
        this = [t[i][0] for t in got["this"]]
        line = f"{cond:<18} {sch:<18} {statistics.median(this):9.0f} {got['this'][0][i][1]:5.2f}"
        if args.baseline:
            base = [t[i][0] for t in got["baseline"]]
            ratio = [a / b for a, b in zip(this, base)]
            line += (f" {statistics.median(base):9.0f} {statistics.median(ratio):5.2f}x"
                     f" [{min(ratio):.2f}, {max(ratio):.2f}]")
        print(line, flush=True)


if __name__ == "__main__":
    main()
