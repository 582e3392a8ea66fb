"""Episodes per second of ``swarm sim`` on one core, for every condition, beside an
earlier build of the engine measured in the same run.

    python benchmarks/engine_speed.py --baseline BUILD [--episodes 3000] [--pairs 3]
    python benchmarks/engine_speed.py --baseline BUILD --modules 100 --shape 10x10 \
        --steps 100 --episodes 300 --conditions dgaps,agree-all,centralized

BUILD is a commit (``--baseline 24e734b``: a worktree with a venv of its own, made for
the run and removed after), a checkout (``git worktree add /tmp/base <commit>``, then
``--baseline /tmp/base``: run by this interpreter with the folder first on its path),
or the interpreter of a venv where the earlier build is installed.

Each figure is ``simulate()`` itself, as ``swarm sim`` runs it: the compiled engine, the
curve written to a run folder, the checkpoint and the policies at the end (no plot).
15 modules, T = 50, the default rates (or ``--modules``, ``--shape``, ``--steps``). Every
condition (or those of ``--conditions``) is run with ``neighbour-average``, and every
one that accepts it with ``flood``.

The machine's speed drifts, so the two builds run in turns (``benchmarks/harness.py``):
a process of one build runs every condition, then one of the other, ``--pairs`` times,
each turn starting with the other build. Each row gives both builds' episodes per second
and their ratio, turn by turn, as median [min, max], and this build's final CoM
displacement. The first call of each condition in a process compiles (or loads Numba's
cache) and is not timed. The time of a 20-million-iteration Python loop is printed
before and after.

A report, not a test: it asserts nothing. The goal (issue 21) is 3,000 episodes/s for
every row, and three times the earlier build.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import harness  # noqa: E402

# a child, in the build's interpreter: time simulate() per (condition, scheme)
CHILD = r"""
import json, sys, tempfile, time
from agreeswarm import RunConfig, simulate
episodes, specs = int(sys.argv[1]), json.loads(sys.argv[2])
setup = json.loads(sys.argv[3]) if len(sys.argv) > 3 else {}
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
    from agreeswarm.rules.conditions import condition
    conds = [c for c in CONDITIONS if only is None or c in only]
    rows = [(c, "neighbour-average") for c in conds]
    return rows + [(c, "flood") for c in conds if not condition(c).step_exchanges]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--baseline", type=harness.build_spec, metavar="BUILD",
                   help="the build to compare with: " + harness.BUILD_HELP)
    p.add_argument("--episodes", type=int, default=3000)
    p.add_argument("--pairs", type=int, default=3, help="turns of the two builds")
    p.add_argument("--modules", type=int, help="N (default 15)")
    p.add_argument("--shape", help="start rectangle WxH (needed beside --modules but 15, 20)")
    p.add_argument("--steps", type=int, help="episode length T")
    p.add_argument("--conditions", help="comma-separated conditions (default: all)")
    args = p.parse_args()
    from agreeswarm import CONDITIONS
    from agreeswarm.rules.config import ConfigError, parse_shape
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
    builds = [harness.Build("this", sys.executable, harness.ROOT)]
    if args.baseline:
        builds.append(harness.build("baseline", args.baseline))
    where = ", ".join(f"{k} {args.shape if k == 'shape' else v}" for k, v in setup.items())
    where = where or "15 modules, T = 50"
    report = harness.Report(
        f"{where}, {args.episodes} episodes a run, swarm sim's path, one core; "
        f"{args.pairs} turns; builds: " + ", ".join(f"{b.name} {b.check()}" for b in builds))
    for turn, order in harness.turns(builds, args.pairs):
        got = {b.name: b.json(CHILD, str(args.episodes), json.dumps(rows), json.dumps(setup))
               for b in order}
        for i, (cond, sch) in enumerate(rows):
            (eps, com), row = got["this"][i], f"{cond} {sch}"
            report.add(row, "this ep/s", eps, ".0f")
            report.add(row, "CoM", com)
            if "baseline" in got:
                base = report.add(row, "baseline ep/s", got["baseline"][i][0], ".0f")
                report.add(row, "ratio", eps / base)
        print(f"turn {turn + 1}/{args.pairs} done", file=sys.stderr, flush=True)
    report.end()


if __name__ == "__main__":
    main()
