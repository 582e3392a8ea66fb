"""Rerun recordings of a run: ``OUT/run.rrd`` (``--rerun [K]``), an episode drawn by
``swarm render --rrd``, and the live feed of ``swarm watch --web``. ``rerun OUT/run.rrd``
opens one in Rerun's viewer.

Two timelines: ``episode``, and ``step``, every configuration recorded in order: time
t of episode e (0..T, the configuration after t steps) is step e·(T + 1) + t.

- ``curve/<column>``: each column of curve.csv, once an episode (at the step of its end),
  ``curve/com_mean100`` its 100-episode mean, and in the swarm ``curve/step_ms``.
- ``lattice``: episode 0 and every K-th (K - 1, 2K - 1, ...: TensorBoard's images),
  step by step. ``lattice/modules``: a box per module, labelled with its id and
  coloured by the action of the step that led there (the annotation context names
  each colour); ``lattice/moves``: the moves made in that step; ``lattice/com``: the
  centre of mass; ``lattice/wall`` and ``lattice/start`` (the start's CoM), static.
- in the swarm, ``modules/<i>/rounds`` and ``restarts`` each episode and, as module i
  reports them, ``bad``, ``late`` and ``resent`` (its totals so far).

A call into Rerun costs the same for an entity whatever its rows (docs/benchmarks.md, "a
call into Rerun"), so what is recorded is kept and sent as Arrow record batches every
``flush_every`` seconds and at ``flush``.

rerun-sdk (the ``viewer`` extra) is imported here only, when a recording is made. Its
APIs move between minor versions (the reading API most): ``RERUN`` is the one tested,
which pyproject.toml pins.
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from ..rules.lattice import ACTION_NAMES, start_positions
from .run_files import LATTICE_EVERY, RERUN_NAME

RERUN = (0, 46)  # the minor version of rerun-sdk this is tested with
APP = "agreeswarm"
NAME = RERUN_NAME
FLUSH_EVERY = 2.0  # seconds: what a viewer of the file sees of a live run lags this much
# a module's box: Rerun draws a box's outline, this thick, around half this size, so it
# fills 0.6 of its cell; its label goes in the gap below
HALF, EDGE = 0.15, 0.15
START, NO_ACTION = len(ACTION_NAMES), len(ACTION_NAMES) + 1  # classes beside the actions
CLASSES = (*ACTION_NAMES, "start", "no action (missed the deadline)")
COLOURS = ((205, 205, 205), (225, 87, 89), (242, 142, 43), (237, 201, 72), (89, 161, 79),
           (118, 183, 178), (78, 121, 167), (176, 122, 161), (255, 157, 167),
           (140, 183, 217), (60, 60, 60))  # by class: stay grey, each direction a hue
WALL = (150, 150, 150)
CURVE = ("com_displacement", "reward_used", "alpha", "beta", "agreement_rounds")


class RerunError(RuntimeError):
    """A recording cannot be made; the message says how to make it work."""


def require(option: str = "--rerun"):
    """The rerun module, of the tested minor version, or a RerunError saying what to
    install."""
    try:
        import rerun
    except ImportError:
        raise RerunError(f"{option} needs pip install 'agreeswarm[viewer]'") from None
    got = tuple(int(v) for v in rerun.__version__.split(".")[:2])
    if got != RERUN:
        raise RerunError(f"{option} needs rerun-sdk {RERUN[0]}.{RERUN[1]}, not "
                         f"{rerun.__version__}: pip install 'agreeswarm[viewer]'")
    return rerun


def lattice_episode(e: int, every: int) -> bool:
    """Is episode e drawn step by step? Episode 0, and every ``every``-th."""
    return every > 0 and (e == 0 or (e + 1) % every == 0)


def blueprint(shape: tuple[int, int], steps: int, swarm: bool = False,
              with_curve: bool = True):
    """The lattice above the curve (and, in the swarm, a tab of each module's books);
    the lattice alone, not ``with_curve``."""
    import rerun as rr
    import rerun.blueprint as rrb
    w, h = shape
    whole = rrb.archetypes.TimeAxis(view_range=rr.TimeRange(  # the whole run, not a window
        start=rr.TimeRangeBoundary.infinite(), end=rr.TimeRangeBoundary.infinite()))

    def series(name: str, contents: list[str], origin: str = "curve"):
        return rrb.TimeSeriesView(origin=origin, name=name, contents=contents, axis_x=whole)
    lattice = rrb.Spatial2DView(
        origin="lattice", name="lattice",
        visual_bounds=rrb.VisualBounds2D(x_range=[-1.5, w + max(6.0, 0.4 * steps)],
                                         y_range=[-h - 2.0, 1.7]))  # y drawn upwards
    curve = rrb.Horizontal(
        series("CoM displacement", ["curve/com_displacement", "curve/com_mean100",
                                    "curve/reward_used"]),
        series("agreement rounds", ["curve/agreement_rounds"]),
        series("alpha, beta", ["curve/alpha", "curve/beta"]),
        *([series("step (ms)", ["curve/step_ms"])] if swarm else []), name="curve")
    below = rrb.Tabs(curve, *[series(f"modules: {k}", [f"modules/{i}/{k}" for i in range(w * h)],
                                     "modules")
                              for k in ("rounds", "late", "resent", "restarts")],
                     name="curve and modules") if swarm else curve
    return rrb.Blueprint(rrb.Vertical(lattice, below, row_shares=[3, 2])
                         if with_curve else lattice,
                         rrb.TimePanel(timeline="step", state="collapsed"),
                         rrb.BlueprintPanel(state="collapsed"),
                         rrb.SelectionPanel(state="collapsed"))


def _lists(values, lengths):
    """An Arrow list array: row k holds the next ``lengths[k]`` of ``values``."""
    import pyarrow as pa
    offsets = np.zeros(len(lengths) + 1, dtype=np.int32)
    np.cumsum(lengths, out=offsets[1:])
    return pa.ListArray.from_arrays(pa.array(offsets), values)


def _vec2(a):
    import pyarrow as pa
    flat = pa.array(np.ascontiguousarray(a, dtype=np.float32).reshape(-1))
    # as Rerun's own Position2D and Vector2D: a list of 2 non-nullable float32
    return pa.FixedSizeListArray.from_arrays(
        flat, type=pa.list_(pa.field("item", pa.float32(), nullable=False), 2))


class Recording:
    """One recording stream: into a file (``save``), to viewers (``serve``), or both.

    ``shape`` and ``steps`` are the run's (T); ``every``: which episodes the lattice is
    drawn in (``lattice_episode``). ``timeline`` names the episode timeline (``test``
    for test episodes)."""

    def __init__(self, shape: tuple[int, int], steps: int, *, every: int = LATTICE_EVERY,
                 recording_id: str | None = None, swarm: bool = False,
                 flush_every: float = FLUSH_EVERY, books_every: float | None = None,
                 timeline: str = "episode", name: str | None = None):
        self.rr = require()
        self.shape, self.steps, self.every, self.swarm = tuple(shape), int(steps), every, swarm
        self.n = self.shape[0] * self.shape[1]
        self.stride, self.timeline = self.steps + 1, timeline
        # the modules' books (N entities each) may go less often than the rest
        self.flush_every, self.books_every = flush_every, books_every or flush_every
        self.stream = self.rr.RecordingStream(APP, recording_id=recording_id,
                                              send_properties=False)
        if name:
            self.stream.send_recording_name(name)
        self.tables: dict[tuple[str, ...], list] = {}  # its entities -> [(episodes, values)]
        self.frames: list[tuple] = []
        self.flushed = self.books_flushed = time.monotonic()
        self.statics_sent = False

    # --- where it goes ------------------------------------------------------------------

    def save(self, path: str | Path) -> None:
        self.stream.save(str(path), default_blueprint=self.blueprint())
        self._statics()

    def serve(self, grpc_port: int, memory: str = "1GiB") -> str:
        """Serve the recording over gRPC, to viewers; the URL a viewer connects to."""
        url = self.stream.serve_grpc(grpc_port=grpc_port, default_blueprint=self.blueprint(),
                                     server_memory_limit=memory)
        self._statics()
        return url

    def blueprint(self):
        return blueprint(self.shape, self.steps, self.swarm, self.timeline == "episode")

    def _statics(self) -> None:
        """What does not change: the colours of the actions, the modules' labels and
        sizes, the wall and where the CoM started."""
        if self.statics_sent:
            return
        self.statics_sent = True
        rr, log = self.rr, self.stream.log
        w, h = self.shape
        log("lattice", rr.AnnotationContext([
            rr.AnnotationInfo(id=k, label=name, color=COLOURS[k])
            for k, name in enumerate(CLASSES)]), static=True)
        for part in ("modules", "moves", "com", "wall", "start"):  # y upwards, as cells go
            log(f"lattice/{part}", rr.Transform3D(scale=[1.0, -1.0, 1.0]), static=True)
        log("lattice/modules", rr.Boxes2D.from_fields(
            half_sizes=np.full((self.n, 2), HALF), radii=EDGE,
            labels=[str(i) for i in range(self.n)], show_labels=True, draw_order=10.0),
            static=True)
        x0, x1 = -self.steps - 2, w + self.steps + 2  # as far as a module can go
        log("lattice/wall", rr.Boxes2D(centers=[[(x0 + x1) / 2, -1.0]],
                                       half_sizes=[[(x1 - x0) / 2 - 0.25, 0.25]], radii=0.25,
                                       colors=[WALL]), static=True)
        x = float(start_positions(w, h)[:, 0].mean())
        log("lattice/start", rr.LineStrips2D([[[x, -0.5], [x, h + 1.0]]], colors=[(90, 90, 90)],
                                             radii=0.03), static=True)
        log("lattice/com", rr.Points2D.from_fields(radii=0.22, colors=[(178, 58, 72)],
                                                   labels=["CoM"], draw_order=20.0),
            static=True)
        log("lattice/moves", rr.Arrows2D.from_fields(colors=[(178, 58, 72)], radii=0.05,
                                                     draw_order=15.0), static=True)

    # --- what is recorded ---------------------------------------------------------------

    def wants(self, e: int) -> bool:
        """Is episode e drawn step by step?"""
        return lattice_episode(e, self.every)

    def scalars(self, episodes, columns: dict) -> None:
        """A scalar per entity and episode: ``columns[entity]`` holds one per episode of
        ``episodes``, recorded at the step of that episode's end."""
        self.tables.setdefault(tuple(columns), []).append(
            (np.asarray(episodes, dtype=np.int64),
             [np.asarray(v, dtype=np.float64) for v in columns.values()]))

    def episodes(self, first: int, columns: dict) -> None:
        """Episodes first, first + 1, ...: ``columns`` (name -> a value per episode) are
        curve.csv's, and what more goes beside them (``com_mean100``, ``step_ms``)."""
        n = len(next(iter(columns.values())))
        self.scalars(np.arange(first, first + n), {f"curve/{k}": v for k, v in columns.items()})
        self.flush_if_due()

    def frame(self, e: int, t: int, positions, actions=None, moved=None,
              before=None) -> None:
        """The configuration at time t of episode e; ``actions`` (-1: none taken) and
        ``moved``, those of the step that led there (none at t = 0), and ``before``, the
        configuration it started from (for the moves' arrows)."""
        pos = np.asarray(positions, dtype=np.float32).reshape(1, self.n, 2)
        acts = np.full((1, self.n), -1 - START if actions is None else 0)
        if actions is not None:
            acts[0] = actions
        moves = np.zeros((1, self.n), bool) if before is None or moved is None else \
            np.asarray(moved, dtype=bool).reshape(1, self.n)
        prev = pos if before is None else \
            np.asarray(before, dtype=np.float32).reshape(1, self.n, 2)
        self._frames(e, np.array([t]), pos, acts, moves, prev)

    def episode_frames(self, e: int, positions, actions, moved) -> None:
        """A whole episode: ``positions`` (L + 1, N, 2) at each time, ``actions`` and
        ``moved`` (L, N) of each step."""
        pos = np.asarray(positions, dtype=np.float32)
        acts = np.concatenate([np.full((1, self.n), -1 - START), np.asarray(actions)])
        moves = np.concatenate([np.zeros((1, self.n), bool), np.asarray(moved, dtype=bool)])
        self._frames(e, np.arange(len(pos)), pos, acts, moves, np.concatenate([pos[:1],
                                                                               pos[:-1]]))

    def _frames(self, e: int, t, pos, acts, moved, before) -> None:
        """Frames t of episode e: ``acts`` (F, N), -1 for none taken and -1 - START at
        time 0 (START's class); ``moved`` (F, N) the moves drawn, from ``before``."""
        cls = np.where(acts < -1, START, np.where(acts < 0, NO_ACTION, acts)).astype(np.uint16)
        self.frames.append((np.full(len(t), e, dtype=np.int64), np.asarray(t, np.int64), pos,
                            cls, before[moved], (pos - before)[moved], moved.sum(axis=1)))

    def block(self, blk) -> None:
        """The lattice episodes of an engine Block (``engine.Block``), step by step."""
        tr, final = blk.trace, blk.results.final
        for b in range(len(blk)):
            e = blk.first + b
            if self.wants(e):
                pos = np.concatenate([tr.pos[b], final[b][None]])
                self.episode_frames(e, pos, tr.act[b], tr.moved[b])

    def step(self, e: int, t: int, before, after, actions, moved) -> None:
        """Step t of episode e as the world made it (drawn if e is a lattice episode)."""
        if self.wants(e):
            if t == 0:
                self.frame(e, 0, before)
            self.frame(e, t + 1, after, actions, moved, before)

    def modules(self, e: int, **books) -> None:
        """Each module's books of episode e: ``books[name]`` holds N values, by id."""
        self.scalars([e], {f"modules/{i}/{k}": [v[i]] for k, v in books.items()
                           for i in range(len(v))})

    def status(self, i: int, e: int, **books) -> None:
        """Module i's own books after its update of episode e (bad, late, resent)."""
        self.scalars([e], {f"modules/{i}/{k}": [v] for k, v in books.items()})

    # --- sending ------------------------------------------------------------------------

    def flush_if_due(self) -> None:
        now = time.monotonic()
        if now - self.flushed >= self.flush_every:
            self.flush(books=now - self.books_flushed >= self.books_every)

    def flush(self, wait: bool = False, books: bool = True) -> None:
        """Send what is kept (the modules' books too, unless not ``books``); ``wait``:
        until it is written (a checkpoint's)."""
        rr = self.rr
        for batch in [*self._scalar_batches(books), *self._frame_batches()]:
            rr.send_record_batch(batch, recording=self.stream,
                                 index=[self.timeline, "step"])
        self.flushed = time.monotonic()
        if books:
            self.books_flushed = self.flushed
        if wait:
            self.stream.flush()

    def _column(self, entity: str, descriptor, values):
        import pyarrow as pa
        meta = {"rerun:kind": "data", "rerun:entity_path": "/" + entity,
                "rerun:archetype": descriptor.archetype, "rerun:component": descriptor.component,
                "rerun:component_type": descriptor.component_type}
        return pa.field(f"/{entity}:{descriptor.component}", values.type, metadata=meta), values

    def _batch(self, episodes, steps, columns):
        import pyarrow as pa
        fields = [pa.field(self.timeline, pa.int64()), pa.field("step", pa.int64())]
        arrays = [pa.array(episodes, pa.int64()), pa.array(steps, pa.int64())]
        for f, a in columns:
            fields.append(f)
            arrays.append(a)
        return pa.RecordBatch.from_arrays(arrays, schema=pa.schema(fields))

    def _scalar_batches(self, books: bool = True):
        import pyarrow as pa
        desc = self.rr.Scalars.descriptor_scalars()
        tables = self.tables
        if books:
            self.tables = {}
        else:  # the modules' books wait for the next flush that takes them
            self.tables = {k: v for k, v in tables.items() if k[0].startswith("modules/")}
            tables = {k: v for k, v in tables.items() if k not in self.tables}
        for entities, parts in tables.items():
            episodes = np.concatenate([p[0] for p in parts])
            ones = np.ones(len(episodes), dtype=np.int32)
            cols = [self._column(ent, desc, _lists(pa.array(np.concatenate(
                [p[1][k] for p in parts])), ones)) for k, ent in enumerate(entities)]
            yield self._batch(episodes, episodes * self.stride + self.steps, cols)

    def _frame_batches(self):
        frames, self.frames = self.frames, []
        if not frames:
            return
        import pyarrow as pa
        rr = self.rr
        e, t, pos, cls, origins, vectors, k = (np.concatenate([f[j] for f in frames])
                                               for j in range(7))
        per, one = np.full(len(e), self.n, dtype=np.int32), np.ones(len(e), np.int32)
        cols = [
            self._column("lattice/modules", rr.Boxes2D.descriptor_centers(),
                         _lists(_vec2(pos), per)),
            self._column("lattice/modules", rr.Boxes2D.descriptor_class_ids(),
                         _lists(pa.array(cls.reshape(-1), pa.uint16()), per)),
            self._column("lattice/com", rr.Points2D.descriptor_positions(),
                         _lists(_vec2(pos.mean(axis=1)), one)),
            self._column("lattice/moves", rr.Arrows2D.descriptor_origins(),
                         _lists(_vec2(origins), k)),
            self._column("lattice/moves", rr.Arrows2D.descriptor_vectors(),
                         _lists(_vec2(vectors), k)),
        ]
        yield self._batch(e, e * self.stride + t, cols)

    def close(self) -> None:
        self.flush()
        self.stream.flush()
        self.stream.disconnect()


class RunRecording(Recording):
    """``out/run.rrd``, written as the run goes. A resumed run (``first`` > 0) keeps what
    the file held of the episodes before ``first`` and records the others again, as
    curve.csv is cut back to the checkpoint."""

    def __init__(self, out: str | Path, shape, steps: int, *, every: int = LATTICE_EVERY,
                 swarm: bool = False, first: int = 0):
        super().__init__(shape, steps, every=every, swarm=swarm, name=Path(out).name)
        path = Path(out) / NAME
        kept = rows_before(path, first) if first and path.exists() else []
        self.save(path)
        if kept:
            self.rr.send_chunks(kept, recording=self.stream)


def rows_before(path: str | Path, first: int) -> list:
    """The chunks of a recording's rows before episode ``first`` (its static ones are
    made again); none if the file cannot be read."""
    import pyarrow.compute as pc
    from rerun.chunk import Chunk, RrdReader
    try:
        chunks = RrdReader(path).stream().filter(is_static=False).to_chunks()
    except (OSError, RuntimeError, ValueError):
        return []
    kept = []
    for c in chunks:
        rb = c.to_record_batch()
        if "episode" not in rb.schema.names:
            continue
        rb = rb.filter(pc.less(rb.column("episode"), first))
        if rb.num_rows:  # without its row ids: new ones, for rows that are new to the file
            rb = rb.drop_columns([f.name for f in rb.schema
                                  if (f.metadata or {}).get(b"rerun:kind") == b"control"])
            kept += Chunk.from_record_batch(rb)
    return kept


def read(path: str | Path) -> dict[str, dict[str, np.ndarray]]:
    """The temporal rows of a recording by entity, in the order of their steps: the
    timelines' values, and each component's (a list per row) by its name."""
    from rerun.chunk import RrdReader
    parts: dict[str, list] = {}
    for c in RrdReader(path).stream().filter(is_static=False).to_chunks():
        parts.setdefault(c.entity_path.lstrip("/"), []).append(c.to_record_batch())
    out = {}
    for entity, batches in parts.items():
        cols: dict[str, list] = {}
        for rb in batches:
            for f, a in zip(rb.schema, rb.columns):
                if (f.metadata or {}).get(b"rerun:kind") == b"control":
                    continue
                name = f.name.split(":", 1)[-1] if ":" in f.name else f.name
                cols.setdefault(name, []).extend(a.to_pylist())
        order = np.argsort(np.asarray(cols["step"]), kind="stable")
        out[entity] = {k: np.asarray(v, dtype=object)[order] if k not in ("episode", "step",
                                                                            "test")
                       else np.asarray(v)[order] for k, v in cols.items()}
    return out


def write_episodes(path: str | Path, episodes: list, curve: dict | None = None,
                   timeline: str = "episode", name: str = "") -> None:
    """``swarm render --rrd``: ``episodes``, (index, ``render.Episode``) pairs, step by
    step, into a recording at ``path``; beside them ``curve``, curve.csv's columns (and
    more: name -> a value per episode)."""
    start = episodes[0][1].positions[0]  # the start rectangle
    shape = (int(np.ptp(start[:, 0])) + 1, int(np.ptp(start[:, 1])) + 1)
    rec = Recording(shape, max(ep.steps for _, ep in episodes), every=1, timeline=timeline,
                    name=name)
    rec.save(path)
    if curve is not None and len(curve["episode"]):
        rec.episodes(0, {k: v for k, v in curve.items() if k != "episode"})
    for k, ep in episodes:
        rec.episode_frames(k, ep.positions, ep.actions, ep.moved)
    rec.close()
