"""``swarm eval RUN_DIR``: test episodes of a learned run's policies, each a gait or stuck
(the episodes and their verdicts are engine/evaluate.py's)."""
from __future__ import annotations

import argparse
from pathlib import Path

from ..args import finite_float, int_at_least
from ..engine.criterion import CRITERION, DEFAULT_MIN_ADVANCE, DEFAULT_TESTS
from ..exits import UsageError
from ..files.outputs import write_json


def cmd_eval(args: argparse.Namespace) -> int:
    from ..engine.evaluate import evaluate_run, summary_lines  # Numba: the command's alone
    run_dir = Path(args.run_dir)
    if not run_dir.is_dir():
        raise UsageError(f"RUN_DIR {run_dir} is not a folder")
    if args.beta is not None and args.beta <= 0:
        raise UsageError(f"--beta must be positive, got {args.beta:g}")
    try:
        res = evaluate_run(run_dir, tests=args.tests, length=args.length, window=args.window,
                           min_advance=args.min_advance, beta=args.beta)
    except FileNotFoundError as e:
        raise UsageError(str(e)) from None
    except (ValueError, KeyError) as e:  # a corrupt config.json or policies of the wrong shape
        raise UsageError(f"{run_dir} is not a usable run folder: {e}") from None
    out = Path(args.json) if args.json else run_dir / "eval.json"
    try:
        write_json(out, res)
    except OSError as e:
        raise UsageError(f"cannot write {out}: {e.strerror}") from None
    if not args.quiet:
        print("\n".join(summary_lines(res)))
    print(f"wrote {out}")
    return 0


def register(sub) -> None:
    p = sub.add_parser(
        "eval", help="test a learned run's policies: gait or stuck",
        description="Run test episodes of a learned run's policies and classify each as a "
                    "gait or stuck (a non-gait local optimum). " + CRITERION +
                    " Prints a summary and writes JSON (default RUN_DIR/eval.json).")
    p.add_argument("run_dir", metavar="RUN_DIR", help="a finished run folder (swarm sim/run)")
    p.add_argument("--tests", type=int_at_least("--tests", 1), default=DEFAULT_TESTS,
                   help=f"test episodes, k = 0..tests-1 (default {DEFAULT_TESTS})")
    p.add_argument("--length", type=int_at_least("--length", 1),
                   help="steps per test episode (default 3T)")
    p.add_argument("--window", type=int_at_least("--window", 1),
                   help="last steps over which the CoM must advance (default T)")
    p.add_argument("--min-advance", type=finite_float("--min-advance"),
                   default=DEFAULT_MIN_ADVANCE,
                   help=f"cells the CoM must advance over the window to count as a gait "
                        f"(default {DEFAULT_MIN_ADVANCE:g})")
    p.add_argument("--beta", type=finite_float("--beta"),
                   help="inverse temperature of the test policy (default: the run's final beta)")
    p.add_argument("--json", metavar="FILE", help="where to write the JSON (default "
                                                  "RUN_DIR/eval.json)")
    p.add_argument("--quiet", action="store_true", help="print only where the JSON went")
    p.set_defaults(func=cmd_eval)
