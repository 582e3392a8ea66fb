"""What the swarm's watchers see (swarm watch, the web viewer): each step's frame and each
episode's row, sent only while someone watches (``Endpoint.show``)."""
from __future__ import annotations

from agreeswarm.bus import frame_fields


class Watchers:
    def __init__(self, show, rec, episodes: int):
        self.show, self.rec, self.episodes = show, rec, episodes

    def step(self, s) -> None:
        self.show("frame", lambda: dict(e=s.e, g=s.g, t=s.t + 1,
                                        **frame_fields(s.after, s.moved, s.acts)))

    def episode(self, d) -> None:
        self.show("episode", lambda: self._row(d))

    def _row(self, d) -> dict:
        """The episode just recorded: its row of curve.csv, and more."""
        c, e = self.rec.cols, d.e
        return dict(e=e, g=d.g, com=float(c["com_displacement"][e]),
                    used=float(c["reward_used"][e]), alpha=float(c["alpha"][e]),
                    beta=float(c["beta"][e]), rounds=int(d.rounds), step_ms=float(d.step_ms),
                    episodes=self.episodes, restarts=d.restarts, wall=float(d.wall))

    def close(self) -> None:
        pass


def of(world):
    return Watchers(world.show, world.rec, world.cfg.episodes)
