"""``swarm watch --web`` and ``swarm run --web``: Rerun's web viewer of a live swarm, fed
from the observer, for whoever opens the URL it prints in a browser.

The watcher's session is ``swarm watch``'s (``Watcher``); what it hears goes into a
``rerunlog.Recording`` (the run's recording, without a file, the lattice of every
episode) served over gRPC, which keeps what it is sent, so that a viewer opened late
gets the run so far; and rerun-sdk serves its web viewer (in its wheel: it works
offline) over HTTP. Both listen on every interface (rerun-sdk takes no address).

The frames (``watch/frame``, one a step) and the modules' books (``watch/module/<i>``)
are followed only while a viewer is connected to the gRPC server (on Linux, an
established TCP connection to its port; elsewhere always): with the page closed, the
swarm sends its episodes alone (``watch/episode``, one an episode), which keep the
curve whole for the next viewer. Nothing is sent at all while nobody runs a watcher.
"""
from __future__ import annotations

import sys
import time
from pathlib import Path
from urllib.parse import quote

import numpy as np

from ... import exits
from ...args import int_at_least
from ...bus import ConnectError, connect, frame_arrays, observer
from ...bus.transport import free_port
from ...files.outputs import CURVE_COLUMNS, read_curve, smooth
from .seen import WORLD_GONE, Gone

WEB_PORT = 9090  # Rerun's own default
LIVE_FLUSH = 0.25  # seconds: the viewer lags this much behind the swarm
BOOKS_FLUSH = 2.0  # seconds: the modules' books, N entities each, go less often
LOOK_EVERY = 0.5  # seconds between looks for a connected viewer
FOLLOWED = ("frame", "status")  # the kinds heard only while a viewer is connected


def viewers(port: int) -> int | None:
    """Established TCP connections to local ``port`` (None where /proc/net cannot say)."""
    found, known = 0, False
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        known = True
        for line in lines:
            f = line.split()
            if len(f) > 3 and f[3] == "01" and int(f[1].rsplit(":", 1)[1], 16) == port:
                found += 1
    return found if known else None


class Feed:
    """What a watcher hears, into ``rec`` (a ``rerunlog.Recording``). ``config``: the run's
    settings (the world's config reply); ``curve``: episode -> CoM displacement heard so
    far (``Seen.curve``), for the 100-episode mean."""

    def __init__(self, rec, config: dict, curve: dict):
        from ...rules.lattice import start_positions  # Numba: a watcher's, not a parser's
        self.rec, self.curve = rec, curve
        self.n, self.start = int(config["modules"]), start_positions(*config["shape"])
        self.last: tuple | None = None  # (e, g, t, positions) of the frame before

    def heard(self, kind: str, msg, src: int | None) -> None:
        """A message a watcher took (decoded and checked)."""
        if kind == "frame":
            self._frame(msg)
        elif kind == "episode":
            self._episode(msg)
        elif kind == "status":
            self.rec.status(src, msg.e, bad=msg.bad, late=msg.late, resent=msg.resent,
                            rounds=msg.rounds)

    def _frame(self, msg) -> None:
        pos, moved, acts = frame_arrays(msg)
        if len(pos) != self.n:
            return
        last = self.last
        before = last[3] if last and last[:3] == (msg.e, msg.g, msg.t - 1) else None
        if msg.t == 1:  # every episode starts from the start rectangle
            self.rec.frame(msg.e, 0, self.start)
            before = self.start
        self.rec.frame(msg.e, msg.t, pos, acts, moved if before is not None else None, before)
        self.last = (msg.e, msg.g, msg.t, pos)

    def _episode(self, msg) -> None:
        e = msg.e
        window = [self.curve[k] for k in range(max(0, e - 99), e + 1) if k in self.curve]
        self.rec.episodes(e, {"com_displacement": [msg.com], "reward_used": [msg.used],
                              "alpha": [msg.alpha], "beta": [msg.beta],
                              "agreement_rounds": [msg.rounds],
                              "com_mean100": [float(np.mean(window))],
                              "step_ms": [msg.step_ms]})
        self.rec.modules(e, restarts=list(msg.restarts))

    def backfill(self, run_dir: Path) -> None:
        """The episodes the run folder's curve.csv holds already (joined late)."""
        try:
            c = read_curve(run_dir / "curve.csv")
        except (OSError, KeyError, ValueError):
            return
        if len(c["episode"]):
            cols = {k: c[k] for k in CURVE_COLUMNS[1:]}
            self.rec.episodes(0, {**cols, "com_mean100": smooth(c["com_displacement"])})

    def close(self) -> None:
        self.rec.close()


def live_recording(config: dict, run_id: str | None = None):
    """The recording a live feed goes into: the lattice of every episode, sent often."""
    from ...files.rerunlog import Recording
    return Recording(tuple(config["shape"]), int(config["steps"]), every=1, swarm=True,
                     recording_id=run_id, flush_every=LIVE_FLUSH, books_every=BOOKS_FLUSH,
                     name=f"swarm {config['condition']}")


def serve(rec, web_port: int) -> tuple[str, int]:
    """Serve ``rec`` over gRPC, and the web viewer on ``web_port``: (its URL, the gRPC
    port)."""
    grpc_port = free_port()
    grpc = rec.serve(grpc_port)
    try:
        rec.rr.serve_web_viewer(web_port=web_port, open_browser=False, connect_to=grpc)
    except Exception as e:  # rerun-sdk says little more than that it could not
        raise ConnectError(f"cannot serve the web viewer on port {web_port}: {e}") from None
    return f"http://127.0.0.1:{web_port}/?url={quote(grpc, safe='')}", grpc_port


class Following:
    """The frames and the books, followed while a viewer is connected (``tick``)."""

    def __init__(self, watcher, feed: Feed, port: int):
        self.w, self.feed, self.port, self.on, self.looked = watcher, feed, port, True, 0.0
        self.tick(force=True)

    def tick(self, force: bool = False) -> None:
        now = time.monotonic()
        if force or now - self.looked >= LOOK_EVERY:
            self.looked = now
            n = viewers(self.port)
            want = n is None or n > 0
            if want != self.on:
                for kind in FOLLOWED:
                    (self.w.follow if want else self.w.unfollow)(kind)
                self.on = want
        self.feed.rec.flush_if_due()


def watch_web(w, port: int, run_dir: Path | None = None) -> tuple[Feed, Following, str]:
    """The feed of watcher ``w``, serving the viewer on ``port``: the feed, what to tick,
    the URL to open."""
    rec = live_recording(w.seen.config, w.run)
    url, grpc_port = serve(rec, port)
    feed = Feed(rec, w.seen.config, w.seen.curve)
    w.also = feed.heard
    if run_dir is not None:
        feed.backfill(run_dir)
    return feed, Following(w, feed, grpc_port), url


def add_web_option(p, what: str) -> None:
    p.add_argument("--web", type=int_at_least("--web", 1), nargs="?", const=WEB_PORT,
                   metavar="PORT",
                   help=f"{what}Rerun's web viewer, served on PORT (default {WEB_PORT}), fed "
                        f"live: the lattice of every episode step by step, the curve, each "
                        f"module's books; it prints the URL to open. Ends with the run, or "
                        f"Ctrl-C. Needs pip install 'agreeswarm[viewer]'")


def cmd_web(args, where_to, Watcher) -> int:
    """``swarm watch --web``: until the world has gone, or Ctrl-C. ``where_to`` and
    ``Watcher`` are ``command``'s (which imports this): the swarm's (name, endpoint, Zenoh
    config) from the flags, and the watcher."""
    from ..options import rerun_ready
    rerun_ready("--web")
    name, endpoint, config = where_to(args)
    feed = None
    try:
        with connect("observer", observer(name, endpoint, config, args.timeout)) as bus:
            w = Watcher(bus, name, 1, args.timeout)
            feed, following, url = watch_web(w, args.web, Path(args.run_dir) if args.run_dir
                                             else None)
            print(f"swarm watch: the web viewer of swarm {name}: open {url}", flush=True)
            why = _until_gone(w, following)
            w.close()
    except ConnectError as e:
        why = str(e).removeprefix("observer: ")
        print(f"swarm watch: {why} (is the swarm running at {endpoint}?)", file=sys.stderr)
        return exits.FAILED
    except KeyboardInterrupt:
        why = "interrupted"
    finally:
        if feed is not None:
            feed.close()
    print(f"swarm watch: {why}; watched {name} at {endpoint}", file=sys.stderr)
    return exits.OK


def _until_gone(w, following: Following) -> str:
    gone = Gone()
    while True:
        w.pump(0.1)
        following.tick()
        if gone.over(w.seen.world_alive, time.monotonic()):
            return WORLD_GONE


class RunWeb:
    """The web viewer of ``swarm run --web``, as a context manager that yields ``tick``,
    which the launcher calls between its looks at the processes. ``Watcher``:
    ``command.Watcher``."""

    def __init__(self, name: str, endpoint: str, config: str | None, port: int,
                 timeout: float, Watcher):
        self.args, self.port, self.timeout = (name, endpoint, config), port, timeout
        self.Watcher = Watcher
        self.feed = self.following = self.w = None

    def __enter__(self):
        from contextlib import ExitStack
        name, endpoint, config = self.args
        Watcher = self.Watcher
        self.stack = ExitStack()
        try:
            bus = self.stack.enter_context(connect(
                "observer", observer(name, endpoint, config, self.timeout)))
            self.w = Watcher(bus, name, timeout=self.timeout)
            self.feed, self.following, url = watch_web(self.w, self.port)
        except ConnectError as e:
            self.stack.close()
            print(f"swarm run: no web viewer: {e}", file=sys.stderr)
            return lambda: None
        print(f"swarm run: the web viewer: open {url}", file=sys.stderr, flush=True)
        return self.tick

    def tick(self) -> None:
        self.w.pump(0)
        self.following.tick()

    def __exit__(self, *exc) -> None:
        if self.feed is not None:
            self.feed.close()
        if self.w is not None:
            self.w.close()
        self.stack.close()
