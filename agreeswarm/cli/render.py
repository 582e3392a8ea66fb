"""``swarm render``: draw an episode, as PNG frames, an animated GIF and text, or write it
as a Rerun recording (the drawing is engine/render.py's)."""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from ..args import finite_float, int_at_least
from ..exits import UsageError
from ..rules.codes import ACTION_NAMES
from .options import rerun_ready


def _int_list(text: str) -> list[int]:
    try:
        return [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"--snapshots must be integers like 5,25,45, "
                                         f"got {text!r}")


def cmd_render(args: argparse.Namespace) -> int:
    from ..engine.render import episode_from_test, episode_from_trace, render_images, text_episode
    from ..files.outputs import read_trace
    path = Path(args.path)
    if not path.exists():
        raise UsageError(f"{path} does not exist (give a run folder or a trace.jsonl)")
    if not 0.01 <= args.fps <= 1000:
        raise UsageError(f"--fps must be between 0.01 and 1000, got {args.fps:g}")
    if args.beta is not None and not args.beta > 0:
        raise UsageError(f"--beta must be positive, got {args.beta:g}")
    test = args.test
    if path.is_dir():
        trace = path / "trace.jsonl"
        if test is None and trace.exists():
            source = trace
        elif (path / "policies.npz").exists():
            source, test = None, (test or 0)
        else:
            raise UsageError(f"{path} holds neither trace.jsonl nor policies.npz")
        base = path
    else:
        if test is not None:
            raise UsageError("--test needs a run folder with policies.npz, not a trace file")
        source, base = path, path.parent
    if args.rrd:  # a Rerun recording of the episodes, in place of the pictures
        return write_rrd(args, path, source, test)
    try:
        if source is not None:
            if args.length is not None or args.beta is not None:
                raise UsageError("--length and --beta apply to test episodes (--test) only")
            ep = episode_from_trace(read_trace(source), args.episode, name=str(base))
            default_out = base / "render" / ep.label
        else:
            if args.episode is not None:
                raise UsageError("--episode picks an episode of a trace; this renders a test "
                                 "episode (--test)")
            ep = episode_from_test(path, test, args.length, args.beta)
            default_out = base / "render" / ep.label
    except (ValueError, json.JSONDecodeError, KeyError) as e:
        raise UsageError(f"cannot read {source or path}: {e}") from None
    except FileNotFoundError as e:
        raise UsageError(str(e)) from None
    if args.text:
        print(text_episode(ep, args.every))
    print(f"{ep.title}: {ep.steps} steps, {ep.positions.shape[1]} modules, "
          f"CoM {ep.com(ep.steps):+.2f}")
    if not args.no_images:
        out = Path(args.out) if args.out else default_out
        res = render_images(ep, out, args.every, args.fps, args.snapshots)
        print(f"wrote {len(res['frames'])} PNG frames to {out / 'frames'}, {res['gif']}"
              + (f", {res['snapshots']}" if res["snapshots"] else ""))
    return 0


def write_rrd(args, path: Path, trace: Path | None, test: int | None) -> int:
    """--rrd FILE: every episode of ``trace`` (or --episode E) beside the run's curve.csv,
    or test episode ``test`` of the run in ``path``, as a Rerun recording."""
    from ..engine.render import episode_from_test, episode_from_trace, trace_episodes
    from ..files.outputs import read_curve, read_trace, smooth
    from ..files.rerunlog import write_episodes
    rerun_ready("--rrd")
    try:
        if trace is None:
            ep = episode_from_test(path, test, args.length, args.beta)
            write_episodes(args.rrd, [(test, ep)], timeline="test", name=ep.title)
            what = ep.title
        else:
            records = read_trace(trace)
            chosen = [args.episode] if args.episode is not None else trace_episodes(records)
            if args.episode is not None and args.episode not in trace_episodes(records):
                raise ValueError(f"the trace has no episode {args.episode}")
            by = {e: [] for e in chosen}
            for r in records:
                by.get(int(r["episode"]), []).append(r)
            eps = [(e, episode_from_trace(by[e], e)) for e in chosen]
            c = read_curve(trace.parent / "curve.csv") if \
                (trace.parent / "curve.csv").exists() else None
            if c is not None:
                c["com_mean100"] = smooth(c["com_displacement"])
            write_episodes(args.rrd, eps, c, name=f"{trace.parent.name}: trace")
            what = (f"episode {chosen[0]}" if len(eps) == 1 else f"{len(eps)} episodes") + \
                f" of {trace}"
    except (ValueError, KeyError, json.JSONDecodeError) as e:
        raise UsageError(f"cannot read {trace or path}: {e}") from None
    except FileNotFoundError as e:
        raise UsageError(str(e)) from None
    print(f"wrote {what} to {args.rrd}; open it with: rerun {args.rrd}")
    return 0


def register(sub) -> None:
    p = sub.add_parser(
        "render", help="draw an episode: PNG frames, animated GIF, text",
        description="Draw one episode in the style of the paper's Fig. 5: the lattice, the "
                    "wall (hatched), module ids and the moves made (arrows; moved modules "
                    "orange). PATH is a trace.jsonl (from swarm sim --trace or swarm run) or "
                    "a run folder: its trace.jsonl, or with --test K (or without a trace) "
                    "test episode K of its learned policies, run as swarm eval runs it. "
                    "Writes OUT/frames/frame_<t>.png, OUT/episode.gif and OUT/snapshots.png; "
                    "--text also prints every frame as text (ids, arrows for moves, # for "
                    "the wall). Actions: " + ", ".join(f"{k}={n}" for k, n in
                                                        enumerate(ACTION_NAMES)) + ".")
    p.add_argument("path", metavar="RUN_DIR|TRACE", help="a run folder or a trace.jsonl")
    p.add_argument("--episode", type=int_at_least("--episode", 0),
                   help="episode of the trace (default: the last one)")
    p.add_argument("--test", type=int_at_least("--test", 0), metavar="K",
                   help="render test episode K of the run's policies (stream [S, 3, K])")
    p.add_argument("--length", type=int_at_least("--length", 1),
                   help="steps of the test episode (default 3T)")
    p.add_argument("--beta", type=finite_float("--beta"),
                   help="test policy beta (default: the run's final)")
    p.add_argument("--out", help="output folder (default RUN_DIR/render/episode<E> or "
                                 "RUN_DIR/render/test<K>)")
    p.add_argument("--every", type=int_at_least("--every", 1), default=1,
                   help="draw every n-th frame (default 1)")
    p.add_argument("--fps", type=finite_float("--fps"), default=6.0,
                   help="GIF frames per second (default 6)")
    p.add_argument("--snapshots", type=_int_list,
                   help="times for snapshots.png (default T/10, T/2, 9T/10: 5,25,45 for T=50)")
    p.add_argument("--text", action="store_true", help="print the frames as text")
    p.add_argument("--no-images", action="store_true", help="write no PNG/GIF")
    p.add_argument("--rrd", metavar="FILE",
                   help="write a Rerun recording to FILE in place of the pictures: every "
                        "episode of the trace (or --episode E) step by step, beside the run's "
                        "curve.csv; or test episode K (--test K). Open it with rerun FILE. "
                        "Needs pip install 'agreeswarm[viewer]'")
    p.set_defaults(func=cmd_render)
