"""``swarm render``: draw an episode, as PNG frames, an animated GIF and text.

The pictures follow the paper's Fig. 5 snapshots: the lattice, the wall (hatched,
y < 0), each module as a square with its id, and the moves made in the step that
led to the frame as arrows (moved modules drawn orange). An episode comes from a
trace (``trace.jsonl`` of ``swarm sim --trace`` or ``swarm run``) or is a test
episode of a learned run's policies, made with ``swarm eval``'s code.
"""
from __future__ import annotations

import argparse
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .args import finite_float, int_at_least
from .lattice import ACTION_NAMES

ARROWS = {1: "↑", 2: "↗", 3: "→", 4: "↘", 5: "↓", 6: "↙", 7: "←", 8: "↖"}


@dataclass
class Episode:
    """What to draw: ``positions`` (L + 1, N, 2); ``actions``, ``moved`` (L, N)."""
    positions: np.ndarray
    actions: np.ndarray
    moved: np.ndarray
    title: str
    label: str = "episode"  # names the default output folder

    @property
    def steps(self) -> int:
        return len(self.positions) - 1

    def com(self, t: int) -> float:
        x = self.positions[:, :, 0].astype(float)
        return float(x[t].mean() - x[0].mean())


def trace_episodes(records: list[dict]) -> list[int]:
    return sorted({int(r["episode"]) for r in records})


def episode_from_trace(records: list[dict], episode: int | None = None,
                       name: str = "trace") -> Episode:
    """One episode of a trace; the last one when ``episode`` is None."""
    eps = trace_episodes(records)
    if not eps:
        raise ValueError("the trace holds no episode")
    e = eps[-1] if episode is None else int(episode)
    if e not in eps:
        raise ValueError(f"the trace has no episode {e} (it has {eps[0]}..{eps[-1]})")
    steps = sorted((r for r in records if int(r["episode"]) == e and not r.get("end")),
                   key=lambda r: int(r["t"]))
    end = [r for r in records if int(r["episode"]) == e and r.get("end")]
    if not steps:
        raise ValueError(f"episode {e} of the trace has no steps")
    pos = [np.asarray(r["positions"], dtype=np.int64) for r in steps]
    if end:
        pos.append(np.asarray(end[-1]["positions"], dtype=np.int64))
    else:  # an interrupted trace: the last step's outcome is unknown
        steps = steps[:-1]
    return Episode(np.stack(pos), np.asarray([r["actions"] for r in steps], dtype=np.int64)
                   .reshape(len(steps), -1),
                   np.asarray([r["moved"] for r in steps], dtype=bool).reshape(len(steps), -1),
                   f"{name}, episode {e}", f"episode{e}")


def episode_from_test(run_dir: str | Path, k: int = 0, length: int | None = None,
                      beta: float | None = None) -> Episode:
    """Test episode k of a learned run (as ``swarm eval`` runs it)."""
    from .evaluate import final_beta, load_policies, run_test_episode
    cfg, theta = load_policies(run_dir)
    ep = run_test_episode(theta, cfg, k, length, beta)
    b = final_beta(cfg) if beta is None else beta
    return Episode(ep.positions, ep.actions, ep.moved,
                   f"{cfg.condition}, seed {cfg.seed}: test {k} (beta {b:.2g})", f"test{k}")


# ---------------------------------------------------------------- text

def text_frame(pos: np.ndarray, moved: np.ndarray | None = None,
               actions: np.ndarray | None = None, show_ids: bool = True,
               extent: tuple[int, int, int] | None = None) -> str:
    """The configuration as text: ids (or ``o``), an arrow after a module that moved
    into its cell, ``.`` for empty cells, and the wall as ``#`` below y = 0."""
    pos = np.asarray(pos)
    x0, x1, y1 = extent if extent is not None else (int(pos[:, 0].min()), int(pos[:, 0].max()),
                                                    int(pos[:, 1].max()))
    cell = {(int(p[0]), int(p[1])): i for i, p in enumerate(pos)}
    w = max(2, len(str(len(pos) - 1))) if show_ids else 1
    rows = []
    for y in range(y1, -1, -1):
        parts = []
        for x in range(x0, x1 + 1):
            i = cell.get((x, y))
            if i is None:
                parts.append(".".rjust(w) + " ")
            else:
                mark = ARROWS.get(int(actions[i]), "*") if (moved is not None and moved[i]) else " "
                parts.append((str(i) if show_ids else "o").rjust(w) + mark)
        rows.append("".join(parts).rstrip())
    rows.append("#" * ((w + 1) * (x1 - x0 + 1)))
    return "\n".join(rows)


def text_episode(ep: Episode, every: int = 1) -> str:
    x = ep.positions[:, :, 0]
    extent = (int(x.min()), int(x.max()), int(ep.positions[:, :, 1].max()))
    out = []
    for t in range(0, ep.steps + 1, every):
        mv = ep.moved[t - 1] if t > 0 else None
        ac = ep.actions[t - 1] if t > 0 else None
        n_moved = int(mv.sum()) if mv is not None else 0
        out.append(f"t = {t}  CoM {ep.com(t):+.2f}  moved {n_moved}")
        out.append(text_frame(ep.positions[t], mv, ac, extent=extent))
        out.append("")
    return "\n".join(out)


# ---------------------------------------------------------------- pictures

def _extent(ep: Episode) -> tuple[float, float, float, float]:
    x, y = ep.positions[:, :, 0], ep.positions[:, :, 1]
    return float(x.min()) - 1, float(x.max()) + 1, -1.6, float(y.max()) + 1


def draw_frame(ax, ep: Episode, t: int, extent=None, ids: bool = True, title: bool = True):
    """Frame t on ``ax``: the configuration at time t and the moves of step t - 1."""
    from matplotlib.patches import FancyArrowPatch, Rectangle
    x0, x1, y0, y1 = extent or _extent(ep)
    ax.clear()
    ax.set_xlim(x0 - 0.5, x1 + 0.5)
    ax.set_ylim(y0, y1 + 0.5)
    ax.set_aspect("equal")
    ax.set_xticks(np.arange(np.ceil(x0), x1 + 1, 1), minor=True)
    ax.set_yticks(np.arange(0, y1 + 1, 1), minor=True)
    for xv in np.arange(np.floor(x0) - 0.5, x1 + 1.0, 1.0):
        ax.axvline(xv, color="0.9", lw=0.5, zorder=0)
    for yv in np.arange(-0.5, y1 + 1.0, 1.0):
        ax.axhline(yv, color="0.9", lw=0.5, zorder=0)
    ax.add_patch(Rectangle((x0 - 0.5, y0), x1 - x0 + 1, -0.5 - y0, facecolor="0.75",
                           edgecolor="0.35", hatch="///", lw=0.8, zorder=1))
    moved = ep.moved[t - 1] if t > 0 else np.zeros(ep.positions.shape[1], dtype=bool)
    pos = ep.positions[t]
    for i, (x, y) in enumerate(pos):
        ax.add_patch(Rectangle((x - 0.45, y - 0.45), 0.9, 0.9, zorder=2, lw=1.0,
                               facecolor="#f4a259" if moved[i] else "#8cb7d9",
                               edgecolor="#333333"))
        if ids:
            ax.text(x, y, str(i), ha="center", va="center", fontsize=7, zorder=3)
    if t > 0:
        prev = ep.positions[t - 1]
        for i in np.nonzero(moved)[0]:
            ax.add_patch(FancyArrowPatch(tuple(prev[i]), tuple(pos[i]), arrowstyle="-|>",
                                         mutation_scale=9, color="#b23a48", lw=1.2, zorder=4,
                                         shrinkA=2, shrinkB=6))
    ax.axvline(float(ep.positions[0, :, 0].mean()), color="0.4", ls=":", lw=0.8, zorder=1)
    ax.plot([float(pos[:, 0].mean())], [y0 + 0.25], marker="^", color="#b23a48", zorder=5)
    ax.tick_params(labelsize=6)
    if title:
        ax.set_title(f"t = {t}   CoM {ep.com(t):+.2f}", fontsize=8)


def render_images(ep: Episode, out: Path, every: int = 1, fps: float = 6.0,
                  snapshots: list[int] | None = None, dpi: int = 90) -> dict:
    """PNG frames (out/frames/frame_<t>.png), the animated GIF (out/episode.gif) and a
    Fig. 5-style strip of snapshots (out/snapshots.png)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from PIL import Image
    out = Path(out)
    frames_dir = out / "frames"
    frames_dir.mkdir(parents=True, exist_ok=True)
    for old in frames_dir.glob("frame_*.png"):  # an earlier, longer render's frames
        old.unlink()
    ext = _extent(ep)
    w = max(3.0, (ext[1] - ext[0] + 2) * 0.32)
    h = max(2.0, (ext[3] - ext[2] + 1.5) * 0.32 + 0.4)
    fig, ax = plt.subplots(figsize=(w, h))
    times = list(range(0, ep.steps + 1, every))
    if times[-1] != ep.steps:
        times.append(ep.steps)
    paths = []
    for t in times:
        draw_frame(ax, ep, t, ext)
        fig.suptitle(ep.title, fontsize=7)
        p = frames_dir / f"frame_{t:04d}.png"
        fig.savefig(p, dpi=dpi)
        paths.append(p)
    plt.close(fig)
    images = [Image.open(p).convert("RGB") for p in paths]
    gif = out / "episode.gif"
    images[0].save(gif, save_all=True, append_images=images[1:], loop=0,
                   duration=max(20, int(1000 / fps)))
    for im in images:
        im.close()
    snaps = [t for t in (snapshots if snapshots is not None else default_snapshots(ep.steps))
             if 0 <= t <= ep.steps]
    strip = None
    if snaps:
        fig, axes = plt.subplots(1, len(snaps), figsize=(w * len(snaps) * 0.8, h),
                                 squeeze=False)
        for a, t in zip(axes[0], snaps):
            draw_frame(a, ep, t, ext)
        fig.suptitle(ep.title, fontsize=8)
        fig.tight_layout()
        strip = out / "snapshots.png"
        fig.savefig(strip, dpi=dpi)
        plt.close(fig)
    return {"frames": [str(p) for p in paths], "gif": str(gif),
            "snapshots": str(strip) if strip else None}


def default_snapshots(steps: int) -> list[int]:
    """The paper's Fig. 5 times for T = 50 (5, 25, 45), scaled to other lengths."""
    return sorted({round(steps * f) for f in (0.1, 0.5, 0.9)})


# ---------------------------------------------------------------- the command

def _int_list(text: str) -> list[int]:
    try:
        return [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"--snapshots must be integers like 5,25,45, "
                                         f"got {text!r}")


def cmd_render(args: argparse.Namespace) -> int:
    from .exits import UsageError
    from .outputs import read_trace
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
    from .run_options import rerun_ready
    from .exits import UsageError
    from .outputs import read_curve, read_trace, smooth
    from .rerunlog import write_episodes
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
