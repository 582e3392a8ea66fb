"""How a module joins a run: the run's settings from the world's queryable, and the pings
that show every route works before an episode starts.

A module pings every other module (``ping(g)``), every 0.1 s at first, backing off by
1.5 to once a second, and soon again when it hears someone new (N modules pinging N - 1
others, often, cost N squared). Once it has heard every other module in generation g,
it says ready with each ping.
"""
from __future__ import annotations

from dataclasses import dataclass

from agreeswarm.bus import BadMessage, decode
from agreeswarm.config import ConfigError, RunConfig

PING_EVERY, PING_MAX = 0.1, 1.0  # seconds between pings while the swarm assembles


class ConfigUnusable(ValueError):
    """The world's settings cannot be used by this module."""


def fetch_config(bus, i: int, timeout: float) -> tuple[dict, RunConfig]:
    """(the world's reply, the run's settings), asked until ``timeout``; TimeoutError if
    no world answers, ConfigUnusable if its settings cannot be used."""
    replies = bus.ask(bus.keys.config, timeout)
    if not replies:
        raise TimeoutError(f"module {i}: no world server answered on {bus.keys.config} "
                           f"within {timeout:g} s")
    try:
        msg = decode("config", replies[0])
        cfg = RunConfig.from_dict(msg.config, "the world's config").resolved()
    except (BadMessage, ConfigError, TypeError) as e:
        raise ConfigUnusable(f"module {i}: the world's config is unusable: {e}") from None
    if not 0 <= i < cfg.modules:
        raise ConfigUnusable(f"module id {i} is not in this run of {cfg.modules} modules "
                             f"(ids 0..{cfg.modules - 1})")
    return msg, cfg


@dataclass
class Pings:
    """When my next ping goes, and how many modules I had heard when it was set."""
    next_at: float = 0.0
    last: float = -1.0
    every: float = PING_EVERY
    heard_before: int = 0

    def due(self, now: float, heard: int) -> bool:
        """Is a ping due now, with ``heard`` modules heard so far? (Then it is sent.)"""
        if heard > self.heard_before:  # a newcomer: let it hear me soon
            self.heard_before = heard
            self.next_at = min(self.next_at, max(now, self.last + PING_EVERY / 2))
        if now < self.next_at:
            return False
        self.last, self.next_at = now, now + self.every
        self.every = min(self.every * 1.5, PING_MAX)
        return True
