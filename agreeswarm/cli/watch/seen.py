"""What a watcher knows of a live run: the latest frame of the lattice, the curve so far,
each module's books, how fast it goes. Built from decoded messages only (no I/O)."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ...bus import frame_arrays

RATE_WINDOW = 20.0  # seconds of episodes behind the episodes per second shown
GONE_AFTER = 2.0  # seconds without the world's token that end a watcher (not a blink)
WORLD_GONE = "the world has gone: the run is over or stopped"


@dataclass
class Gone:
    """Since when the world's token has been gone, from a watcher's looks at it."""
    since: float | None = None

    def over(self, alive: bool, now: float) -> bool:
        """Has the world been gone for more than GONE_AFTER seconds at ``now``?"""
        self.since = None if alive else (self.since or now)
        return self.since is not None and now - self.since > GONE_AFTER


@dataclass
class Frame:
    """The lattice at time t of episode e (after step t - 1), generation g."""
    e: int
    g: int
    t: int
    positions: np.ndarray  # (N, 2)
    moved: np.ndarray  # (N,) bool
    actions: np.ndarray  # (N,), -1 where none was taken


@dataclass
class ModuleBooks:
    alive: bool = False
    restarts: int = 0
    bad: int = 0
    late: int = 0
    resent: int = 0
    rounds: int | None = None  # of the last episode it reported
    e: int | None = None


@dataclass
class Seen:
    """A run as a watcher has heard it. ``config`` is the world's (its ``config`` reply)."""
    config: dict
    every: int = 1  # frames shown: t = 0, every, 2 * every, ... and the last
    frame: Frame | None = None
    curve: dict[int, float] = field(default_factory=dict)  # episode -> CoM displacement
    last: dict | None = None  # the newest episode message
    world_alive: bool = True
    bad: int = 0  # messages the watcher could not read
    messages: list = field(default_factory=list)  # the swarm's last lines (swarm run --watch)
    clock: list = field(default_factory=list)  # (wall, e) of recent episodes

    def __post_init__(self):
        self.modules = [ModuleBooks() for _ in range(self.n)]

    @property
    def n(self) -> int:
        return int(self.config["modules"])

    @property
    def episodes(self) -> int:
        return int(self.config["episodes"])

    @property
    def steps(self) -> int:
        return int(self.config["steps"])

    def on(self, kind: str, msg, src: int | None = None) -> None:
        """A message of ``kind``, decoded and checked."""
        if kind == "frame":
            self._on_frame(msg)
        elif kind == "episode":
            self._on_episode(msg)
        elif kind == "status":
            b = self.modules[src]
            b.bad, b.late, b.resent, b.rounds, b.e = (msg.bad, msg.late, msg.resent,
                                                      msg.rounds, msg.e)

    def _on_frame(self, msg) -> None:
        f = self.frame
        if f is not None and (msg.g, msg.e, msg.t) < (f.g, f.e, f.t):
            return  # older than what is shown (a new generation replays from step 0)
        t = msg.t
        if t % self.every and t != self.steps:
            return
        pos, moved, acts = frame_arrays(msg)
        if len(pos) != self.n:
            self.bad += 1
            return
        self.frame = Frame(msg.e, msg.g, t, pos, moved, acts)

    def _on_episode(self, msg) -> None:
        self.curve[msg.e] = msg.com
        self.last = msg
        for b, r in zip(self.modules, msg.restarts):
            b.restarts = r
        self.clock.append((msg.wall, msg.e))
        while self.clock and self.clock[0][0] < msg.wall - RATE_WINDOW and \
                len(self.clock) > 2:
            self.clock.pop(0)

    def backfill(self, com: np.ndarray) -> None:
        """The episodes a run folder's curve.csv holds already (joined late)."""
        for e, c in enumerate(np.asarray(com, dtype=float).tolist()):
            self.curve.setdefault(e, c)

    def on_alive(self, module: int | None, alive: bool) -> None:
        """A liveliness token: module ``module``'s, or the world's (None)."""
        if module is None:
            self.world_alive = alive
        elif 0 <= module < self.n:
            self.modules[module].alive = alive

    def rate(self) -> float | None:
        """Episodes per second over the last RATE_WINDOW seconds of the run."""
        if len(self.clock) < 2:
            return None
        (w0, e0), (w1, e1) = self.clock[0], self.clock[-1]
        return (e1 - e0) / (w1 - w0) if w1 > w0 else None

    def done(self) -> int:
        """Episodes finished, as the newest episode message says."""
        return self.last.e + 1 if self.last else 0

    def left(self) -> float | None:
        """Seconds left at the current rate."""
        r = self.rate()
        return (self.episodes - self.done()) / r if r else None

    def curve_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """(episodes, CoM displacements) heard, in order."""
        e = np.array(sorted(self.curve), dtype=np.int64)
        return e, np.array([self.curve[k] for k in e.tolist()], dtype=float)
