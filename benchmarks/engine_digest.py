"""Is the engine bit for bit what it was? A digest of every episode of many runs, for
this build and (``--baseline``) an earlier one, compared.

    python benchmarks/engine_digest.py --baseline BUILD
    python benchmarks/engine_digest.py --baseline BUILD --modules 100 --shape 10x10 \
        --steps 100 --episodes 12

BUILD is a commit (a worktree with a venv of its own, made for the run and removed
after), a checkout (``git worktree add /tmp/base <commit>``, then ``--baseline
/tmp/base``), or the interpreter of a venv where the earlier build is installed
(``benchmarks/harness.py``'s builds).

The runs: every condition with every scheme it accepts (300 episodes), every
combination of MODEL.md's world choices with dgaps and agree-all (150), 20 modules,
the central learner's sum form, a shared start, and two runs of 2,000 episodes (or, with
``--modules``, every condition with every scheme at that size, seed 4). The
digest of a run hashes each episode's local rewards, rewards used, rounds, alpha, beta,
positions, observations, actions, orders and moves, then the final policies.

Prints one line per run that differs, then how many were compared; exits 1 if any
differs. A check for whoever changes the engine's speed, not a test: the equivalence
tests compare the engine with the swarm, this compares it with itself.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import harness  # noqa: E402

# a child, in the build's interpreter: a digest of each run
CHILD = r"""
import hashlib, itertools, json, sys
import numpy as np
from agreeswarm import CONDITIONS, ConfigError, RunConfig
try:
    from agreeswarm.engine.engine import Engine
except ImportError:  # a build from before the layers (issue 38)
    from agreeswarm.engine import Engine

SCHEMES = ["neighbour-average", "pairwise", "flood", "flood-mean"]
setup = json.loads(sys.argv[1]) if len(sys.argv) > 1 else {}

def runs():
    if setup:  # --modules: every condition with every scheme, at that size only
        for cond, sch in itertools.product(CONDITIONS, SCHEMES):
            yield dict(condition=cond, agreement=sch, seed=4, **setup)
        return
    for cond, sch in itertools.product(CONDITIONS, SCHEMES):
        yield dict(condition=cond, agreement=sch, episodes=300, seed=3)
    for arb, wall, corners, conn in itertools.product(
            ["sequential", "simultaneous", "simultaneous-greedy"], [False, True],
            ["confirmed", "true"], ["4", "8", "tether"]):
        for cond in ["dgaps", "agree-all"]:
            yield dict(condition=cond, arbitration=arb, wall_support=wall, corners=corners,
                       connectivity=conn, episodes=150, seed=5)
    yield dict(condition="agree-all", modules=20, episodes=200, seed=2,
               agreement="neighbour-average")
    yield dict(condition="centralized", central_form="sum", episodes=200, seed=2)
    yield dict(condition="agree-reward", shared_init=True, episodes=200, seed=2)
    yield dict(condition="agree-all", episodes=2000, seed=1, alpha_scale=10)
    yield dict(condition="dgaps", episodes=2000, seed=1)

out = {}
for kw in runs():
    try:
        eng = Engine(RunConfig(**kw))
    except ConfigError:
        continue  # a combination the settings refuse
    h = hashlib.sha256()
    for r in eng.episodes():
        for a in (r.local_rewards, r.rewards, np.array([r.rounds, r.alpha, r.beta]),
                  r.positions, r.observations, r.actions, r.orders, r.moved,
                  r.final_positions):
            h.update(np.ascontiguousarray(a).tobytes())
    h.update(eng.policies().tobytes())
    out[json.dumps(kw, sort_keys=True)] = h.hexdigest()
print(json.dumps(out))
"""


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--baseline", type=harness.build_spec, required=True, metavar="BUILD",
                   help="the build to compare with: " + harness.BUILD_HELP)
    p.add_argument("--modules", type=int,
                   help="instead of the runs above: every condition with every scheme at "
                        "N modules (with --shape, --steps, --episodes)")
    p.add_argument("--shape", help="start rectangle WxH, beside --modules")
    p.add_argument("--steps", type=int, help="episode length T, beside --modules")
    p.add_argument("--episodes", type=int, default=12, help="episodes a run, beside --modules")
    args = p.parse_args()
    setup = {}
    if args.modules:
        from agreeswarm.rules.config import ConfigError, parse_shape
        try:
            shape = parse_shape(args.shape) if args.shape else None
        except ConfigError as e:
            p.error(str(e))
        setup = {k: v for k, v in (("modules", args.modules), ("shape", shape),
                                   ("steps", args.steps), ("episodes", args.episodes))
                 if v is not None}
    builds = [harness.Build("this", sys.executable, harness.ROOT),
              harness.build("baseline", args.baseline)]
    print("digests of " + " and of ".join(f"{b.name} ({b.check()})" for b in builds) + " ...",
          file=sys.stderr)
    this, base = (b.json(CHILD, json.dumps(setup)) for b in builds)
    differ = [k for k in this if base.get(k) != this[k]]
    missing = sorted(set(base) ^ set(this))
    for k in differ:
        print(f"differs: {k}")
    for k in missing:
        print(f"in one build only: {k}")
    print(f"{len(this)} runs compared, {len(differ)} differ")
    sys.exit(1 if differ or missing else 0)


if __name__ == "__main__":
    main()
