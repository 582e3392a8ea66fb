"""How a module joins a run: the run's settings from the world's queryable, and the pings
that show every route works before an episode starts.

A module pings every other module (``ping(g)``) when the world's hello comes, and says
ready with each ping, naming whom it has heard; once it has heard every other module in
generation g it says ready at once. The world says hello only when every module's token
is there, and each module declares its inbox before its token: so every first ping
reaches everyone, and one ping a module is all it takes (N pings of N receivers; pinging
every 0.1 s while the others came, and again for each newcomer, was N cubed deliveries,
which starved a 2-core host of 100 modules). A module heard for the first time after my
last ping may have come after it (a slow one, when the world said hello without it):
my ping goes again a second after the last. Else again after 5 s, then every 10 s, for
one that was lost.
"""
from __future__ import annotations

from dataclasses import dataclass

from agreeswarm.bus import BadMessage, decode
from agreeswarm.rules.config import ConfigError, RunConfig

PING_AGAIN, PING_EVERY = 5.0, 10.0  # seconds to the second ping, and between later ones
PING_SOON = 1.0  # seconds from my last ping to the next, when someone new is heard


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
    """When my next ping goes, whom I had heard when the last went, and whether I have
    said that I hear everyone."""
    next_at: float = 0.0
    last: float = -PING_SOON
    every: float = PING_AGAIN
    heard: int = 0  # modules heard when my last ping went
    complete: bool = False  # my ready named every other module

    def due(self, now: float, heard: int) -> bool:
        """Is a ping due now, with ``heard`` modules heard? (Then it is sent.)"""
        if heard > self.heard:  # someone new since my last ping: it may not have heard it
            self.next_at = min(self.next_at, self.last + PING_SOON)
        if now < self.next_at:
            return False
        self.last, self.heard = now, heard
        self.next_at, self.every = now + self.every, PING_EVERY
        return True
