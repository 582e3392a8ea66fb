"""A one-line progress bar on stderr: episodes, episodes per second, recent CoM, time left."""
from __future__ import annotations

import math
import sys
import time
from collections import deque


def fmt_time(s: float) -> str:
    """Seconds as m:ss, or h:mm:ss; ``?`` when not finite."""
    if not math.isfinite(s):
        return "?"
    s = int(round(s))
    h, rest = divmod(s, 3600)
    m, sec = divmod(rest, 60)
    return f"{h}:{m:02d}:{sec:02d}" if h else f"{m}:{sec:02d}"


class Progress:
    def __init__(self, total: int, label: str = "", enabled: bool = True, every: float = 0.2,
                 done: int = 0):
        self.total, self.label, self.enabled, self.every = total, label, enabled, every
        self.t0 = self.last = time.perf_counter()
        self.done = self.first = done  # a resumed run starts where it stopped
        self.recent = deque(maxlen=100)

    def update(self, n: int = 1, com: float | list[float] | None = None) -> None:
        """``n`` more episodes done; ``com``: the last one's CoM, or a list of each one's."""
        self.done += n
        if isinstance(com, list):
            self.recent.extend(com)
        elif com is not None:
            self.recent.append(com)
        now = time.perf_counter()
        if self.enabled and (now - self.last >= self.every or self.done >= self.total):
            self.last = now
            self._draw(now)

    def _draw(self, now: float) -> None:
        el = now - self.t0
        rate = (self.done - self.first) / el if el > 0 else 0.0
        left = (self.total - self.done) / rate if rate > 0 else float("nan")
        frac = self.done / self.total if self.total else 1.0
        bar = "#" * int(frac * 20)
        com = f"  CoM(last {len(self.recent)})={sum(self.recent) / len(self.recent):+.2f}" \
            if self.recent else ""
        sys.stderr.write(f"\r{self.label}[{bar:<20}] {self.done}/{self.total} "
                         f"{rate:7.1f} ep/s{com}  left {left:5.0f}s ")
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            self._draw(time.perf_counter())
            sys.stderr.write("\n")
            sys.stderr.flush()
