"""``swarm watch`` and the view of ``swarm run --watch``: join a live swarm as the
observer, hear the ``watch/...`` kinds and the liveliness tokens, and draw them.

The watcher publishes nothing. Its subscriptions are what make the world and the
modules send the ``watch/...`` kinds (``Bus.watched``); when it leaves, they stop."""
from __future__ import annotations

import json
import os
import select
import sys
import termios
import time
import tty
from collections import deque
from contextlib import contextmanager
from pathlib import Path
from typing import Callable, Iterator

from ... import exits
from ...bus import (DEFAULT_NAME, BadMessage, ConnectError, Keys, check_endpoint, connect, decode,
                    observer)
from ...bus.transport import listening
from ...args import finite_float, int_at_least
from ...exits import UsageError
from .seen import WORLD_GONE, Gone, Seen

WATCHED = ("frame", "episode", "status")  # the kinds a watcher subscribes to
LAUNCHER = "swarm run: "  # how the launcher's own lines begin
QUIT_KEYS = ("q", "Q")
ASK_FOR = 5.0  # seconds for the world's config reply
MESSAGES = 3  # of the launcher's lines, and of the others, in swarm run --watch's view
SHOWN_AFTER = 20  # of the lines the view showed, printed when it ends


@contextmanager
def keypresses() -> Iterator[Callable[[], str | None]]:
    """A function that returns the key pressed since it was last asked, if any. The
    terminal is in cbreak mode meanwhile (keys come one at a time, unechoed; Ctrl-C is
    still SIGINT), and as it was after. Without a terminal, no key ever comes."""
    fd = sys.stdin.fileno() if sys.stdin and sys.stdin.isatty() else None
    if fd is None:
        yield lambda: None
        return
    saved = termios.tcgetattr(fd)
    tty.setcbreak(fd)

    def pressed() -> str | None:
        if select.select([fd], [], [], 0)[0]:
            return os.read(fd, 32).decode(errors="replace")[-1:] or None
        return None
    try:
        yield pressed
    finally:
        termios.tcsetattr(fd, termios.TCSADRAIN, saved)


class Watcher:
    """A watcher's session on a live swarm: what it hears goes into ``seen``."""

    def __init__(self, bus, name: str, every: int = 1, timeout: float = ASK_FOR):
        self.bus, self.name, self.keys = bus, name, Keys(name)
        self.also = None  # (kind, message, src) -> None: told each message taken (--web)
        replies = bus.ask(self.keys.config, timeout)  # the world may be starting
        if not replies:
            raise ConnectError(f"no world of swarm {name!r} answered within {timeout:g} s")
        try:
            reply = decode("config", replies[0])
        except BadMessage as e:
            raise ConnectError(f"the world's config reply is not one of ours: {e}") from None
        self.run = reply.run
        self.seen = Seen(reply.config, every)
        self.subs: dict[str, object] = {}
        for kind in WATCHED:
            self.follow(kind)
        bus.watch(f"{self.keys.root}/alive/**")

    def follow(self, kind: str) -> None:
        self.subs[kind] = self.bus.subscribe(self.keys.of(kind))  # <src> as *: every module

    def unfollow(self, kind: str) -> None:
        """Stop hearing ``kind``: its senders stop sending it (unless another watches)."""
        sub = self.subs.pop(kind, None)
        if sub is not None:
            self.bus.unsubscribe(sub)

    def pump(self, seconds: float) -> int:
        """Take what arrives for ``seconds`` (at least what is there now); how many."""
        limit, taken = time.monotonic() + seconds, 0
        while True:
            item = self.bus.next(max(0.0, limit - time.monotonic()))
            if item is None:
                return taken
            taken += 1
            self.take(item)

    def take(self, item) -> None:
        seen = self.seen
        if item.alive is not None:
            if item.key == self.keys.alive_world:
                seen.on_alive(None, item.alive)
            else:
                i = self.keys.module_of_token(item.key)
                if i is not None:
                    seen.on_alive(i, item.alive)
            return
        try:
            kind, _, src = self.keys.parse(item.key)
            msg = decode(kind, item.payload, self.run, seen.n, src)
            seen.on(kind, msg, src)
            if self.also is not None:
                self.also(kind, msg, src)
        except BadMessage:
            seen.bad += 1

    def close(self) -> None:
        for kind in list(self.subs):
            self.unfollow(kind)


def live_view(watcher: Watcher, keys: str):
    """A ``rich`` Live on the whole screen, drawing ``watcher``'s view."""
    from rich.live import Live
    from .view import screen
    return Live(screen(watcher.seen, watcher.name, keys), screen=True, auto_refresh=False,
                redirect_stdout=False, redirect_stderr=False)


def draw(live, watcher: Watcher, keys: str) -> None:
    from .view import screen
    live.update(screen(watcher.seen, watcher.name, keys), refresh=True)


class Shown:
    """The swarm's lines while the view is on, kept as far as they are shown: the last
    MESSAGES of the launcher's own (a module restarted, the world failed) and of the
    others, so that a burst of the modules' lines does not push the launcher's off the
    screen; and the last SHOWN_AFTER of all, printed when the view ends."""

    def __init__(self):
        self.ours, self.others = deque(maxlen=MESSAGES), deque(maxlen=MESSAGES)
        self.tail, self.count = deque(maxlen=SHOWN_AFTER), 0

    def add(self, lines: list[str]) -> None:
        for x in lines:
            (self.ours if x.startswith(LAUNCHER) else self.others).append(x)
        self.tail.extend(lines)
        self.count += len(lines)

    def on_screen(self) -> list[str]:
        return [*self.ours, *self.others]


class RunView:
    """The view of ``swarm run --watch``, as a context manager that yields ``tick``, which
    the launcher calls between its looks at the processes. ``q`` ends the view for the
    progress bar, drawn from the episodes the world sends (the lattice and the modules'
    books are no longer asked for). Ctrl-C is the launcher's, as without a view.

    The swarm's stderr goes to ``log`` meanwhile: the view shows its last lines, the bar
    has them printed above it, and the lines the view showed are printed when it ends."""
    KEYS = "q: back to the progress bar · Ctrl-C: stop the run"

    def __init__(self, name: str, endpoint: str, config: str | None, episodes: int,
                 log: Path, timeout: float = 60.0, refresh: float = 4.0):
        self.args, self.timeout = (name, endpoint, config), timeout
        self.episodes, self.period = episodes, 1.0 / refresh
        self.live = self.bar = self.w = None
        self.drawn = 0.0
        self.log, self.read, self.shown = log, 0, Shown()

    def __enter__(self):
        from contextlib import ExitStack
        name, endpoint, config = self.args
        self.stack = ExitStack()
        try:
            bus = self.stack.enter_context(connect(
                "observer", observer(name, endpoint, config, self.timeout)))
            self.w = Watcher(bus, name, timeout=self.timeout)  # the world may be starting
        except ConnectError as e:  # the swarm's lines are still printed, as they come
            self.stack.close()
            print(f"swarm run: no live view: {e}", file=sys.stderr)
            return self.tick
        self.key = self.stack.enter_context(keypresses())
        self.live = live_view(self.w, self.KEYS)
        self.live.start()
        return self.tick

    def lines(self) -> list[str]:
        """The log's lines written since the last look (whole lines only)."""
        try:
            with open(self.log, "rb") as f:
                f.seek(self.read)
                chunk = f.read()
        except OSError:
            return []
        whole = chunk[:chunk.rfind(b"\n") + 1]
        self.read += len(whole)
        return whole.decode(errors="replace").splitlines()

    def tick(self) -> None:
        if self.w is None:  # no view: the swarm's lines only
            self._print(self.lines())
            return
        self.w.pump(0)
        if self.live is not None:
            self.shown.add(self.lines())
            self.w.seen.messages = self.shown.on_screen()
            if self.key() in QUIT_KEYS:
                self._to_bar()
            elif time.monotonic() >= self.drawn + self.period:
                draw(self.live, self.w, self.KEYS)
                self.drawn = time.monotonic()
            return
        self._print(self.lines())
        seen, done = self.w.seen, self.w.seen.done()
        if done > self.bar.done:
            com = [seen.curve[e] for e in range(self.bar.done, done) if e in seen.curve]
            self.bar.update(done - self.bar.done, com)

    def _to_bar(self) -> None:
        from ...files.progress import Progress
        self._stop_view()
        self.w.unfollow("frame")  # only the episodes now: nobody asks the rest of them
        self.w.unfollow("status")
        self.bar = Progress(self.episodes, label=f"{self.w.seen.config['condition']} ",
                            done=self.w.seen.done())

    def _stop_view(self) -> None:
        """Off the screen; what the swarm said meanwhile goes to the terminal."""
        self.live.stop()
        self.live = None
        self.shown.add(self.lines())
        for line in self.shown.tail:
            print(line, file=sys.stderr)
        if self.shown.count > SHOWN_AFTER:
            print(f"swarm run: {self.shown.count - SHOWN_AFTER} lines more in {self.log}",
                  file=sys.stderr)
        self.shown = Shown()

    def _print(self, lines: list[str]) -> None:
        for line in lines:  # above the bar, if there is one: rich draws it again below
            if self.bar is not None:
                self.bar.print(line)
            else:
                print(line, file=sys.stderr)

    def __exit__(self, *exc) -> None:
        if self.live is not None:
            self._stop_view()
        else:
            self._print(self.lines())
        if self.bar is not None:
            self.bar.close()
        if self.w is not None:
            self.w.close()
        self.stack.close()


# --- swarm watch --------------------------------------------------------------------------

def finished(run_dir: Path) -> bool:
    """Has the run in ``run_dir`` ended? Its summary.json is newer than its checkpoint (a
    resumed run writes checkpoints after the summary of the run it goes on from, unless
    it checkpoints only at its end: whether its world listens decides then)."""
    summary, check = run_dir / "summary.json", run_dir / "checkpoint.npz"
    return summary.exists() and (not check.exists() or
                                 summary.stat().st_mtime >= check.stat().st_mtime)


def where_to(args) -> tuple[str, str, str | None]:
    """(swarm name, endpoint, Zenoh config file) from the flags, and RUN_DIR's files."""
    name, endpoint, config = args.name, args.connect, args.config
    if args.run_dir:
        d = Path(args.run_dir)
        conf = _run_config(d, args.timeout)
        if conf.get("engine") != "swarm":
            raise UsageError(f"{d} is a run of swarm sim, which has nothing live to watch; "
                             f"draw its episodes with: swarm render {d}")
        name = name or conf.get("swarm")
        endpoint = endpoint or conf.get("endpoint", "").replace("/0.0.0.0:", "/127.0.0.1:")
        if finished(d) and not listening(endpoint):  # a resumed run may be live again
            raise UsageError(f"{d} is a finished run: nothing live to watch; draw its episodes "
                             f"with: swarm render {d}")
        observer = d / "credentials" / "observer.json5"
        config = config or (str(observer) if observer.exists() else None)
    if config and not Path(config).is_file():
        raise UsageError(f"--config {config}: no such file")
    if not endpoint and config:
        try:
            endpoint = json.loads(Path(config).read_text())["connect"]["endpoints"][0]
        except (OSError, ValueError, KeyError, IndexError, TypeError):
            pass
    endpoint = endpoint or "tcp/127.0.0.1:7447"
    try:
        check_endpoint(endpoint, "--connect")
    except ValueError as e:
        raise UsageError(str(e)) from None
    return name or DEFAULT_NAME, endpoint, config


def _run_config(d: Path, timeout: float) -> dict:
    """RUN_DIR's config.json; a swarm just started writes it soon, so wait ``timeout``."""
    if not d.is_dir():
        raise UsageError(f"{d} is not a folder (give the --out of a swarm run)")
    limit = time.monotonic() + timeout
    while True:
        try:
            return json.loads((d / "config.json").read_text())
        except (OSError, ValueError):
            if time.monotonic() >= limit:
                raise UsageError(f"{d} holds no readable config.json within {timeout:g} s: "
                                 f"not a run folder") from None
            time.sleep(0.2)


def cmd_watch(args) -> int:
    if args.web is not None:  # Rerun's web viewer in place of the terminal's view
        from .web import cmd_web
        return cmd_web(args, where_to, Watcher)
    name, endpoint, config = where_to(args)
    keys = "q or Ctrl-C: end the view (the swarm goes on)"
    try:
        with connect("observer", observer(name, endpoint, config, args.timeout)) as bus:
            w = Watcher(bus, name, args.every, args.timeout)
            if args.run_dir:
                _backfill(w, Path(args.run_dir))
            with live_view(w, keys) as live, keypresses() as key:
                try:
                    why = _until_quit(w, live, keys, key, 1.0 / args.refresh)
                finally:
                    if args.svg:
                        save_svg(w, keys, args.svg)
            w.close()
    except ConnectError as e:
        why = str(e).removeprefix("observer: ")
        print(f"swarm watch: {why} (is the swarm running at {endpoint}? a run that has "
              f"ended is drawn by swarm render RUN_DIR)", file=sys.stderr)
        return exits.FAILED
    except KeyboardInterrupt:
        why = "interrupted"
    print(f"swarm watch: {why}; watched {name} at {endpoint}", file=sys.stderr)
    return exits.OK


def save_svg(w: Watcher, keys: str, path: str, width: int = 124) -> None:
    """The screen as it was last drawn, as an SVG (rich's export)."""
    from rich.console import Console
    from .view import screen
    with open(os.devnull, "w") as null:
        console = Console(record=True, width=width, file=null)
        console.print(screen(w.seen, w.name, keys))
        try:
            console.save_svg(path, title="swarm watch")
        except OSError as e:  # the view has ended all the same
            print(f"swarm watch: cannot write --svg {path}: {e.strerror}", file=sys.stderr)


def _backfill(w: Watcher, run_dir: Path) -> None:
    from ...files.outputs import read_curve
    try:
        w.seen.backfill(read_curve(run_dir / "curve.csv")["com_displacement"])
    except (OSError, KeyError, ValueError):
        pass  # the curve as it is heard, then


def _until_quit(w: Watcher, live, keys: str, key, period: float) -> str:
    gone = Gone()
    while True:
        w.pump(period)
        if key() in QUIT_KEYS:
            return "view ended (q)"
        draw(live, w, keys)
        if gone.over(w.seen.world_alive, time.monotonic()):
            return WORLD_GONE


def register(sub) -> None:
    p = sub.add_parser(
        "watch", help="watch a running swarm live: its lattice, curve and modules",
        description="Join a running swarm as the observer and draw it live: the lattice of "
                    "the episode under way, the learning curve and its 100-episode mean, "
                    "each module's books (alive, restarts, bad and late messages, agreement "
                    "rounds) and the episodes per second. It publishes nothing; the world "
                    "and the modules send what it draws only while someone watches. q or "
                    "Ctrl-C ends the view, never the swarm. RUN_DIR (a live swarm run's "
                    "folder) gives the swarm's name, endpoint and observer credentials; "
                    "across machines give --connect and --config, as zenoh-cli takes them.")
    p.add_argument("run_dir", nargs="?", metavar="RUN_DIR",
                   help="the folder of a live swarm run (swarm run --out)")
    p.add_argument("--connect", metavar="ENDPOINT",
                   help="the world's endpoint (default: RUN_DIR's, else tcp/127.0.0.1:7447)")
    p.add_argument("--config", metavar="FILE",
                   help="a Zenoh config file: the observer's, observer.json5 of swarm run or "
                        "swarm keys (default: RUN_DIR/credentials/observer.json5)")
    p.add_argument("--name", help=f"the swarm's name (default: RUN_DIR's, else {DEFAULT_NAME})")
    p.add_argument("--every", type=int_at_least("--every", 1), default=1, metavar="K",
                   help="draw the lattice at every K-th step (default 1)")
    p.add_argument("--refresh", type=int_at_least("--refresh", 1), default=4, metavar="HZ",
                   help="redraws per second (default 4)")
    p.add_argument("--timeout", type=finite_float("--timeout"), default=10.0, metavar="S",
                   help="seconds to reach the swarm and hear its world (default 10)")
    p.add_argument("--svg", metavar="FILE",
                   help="when the view ends, write its last screen to FILE as an SVG")
    from .web import add_web_option
    add_web_option(p, "the view in a browser in place of the terminal's: ")
    p.set_defaults(func=cmd_watch)
