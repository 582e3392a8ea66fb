"""The world server's phases (the module docstring of server.py lists the transitions)."""
from __future__ import annotations

import enum


class Phase(enum.Enum):
    """The world's phases, in the order a run goes through them (the docstring above)."""
    ASSEMBLING, STEP, ENDING, POLICIES, ABORTING, LINGERING, DONE = range(7)


NEEDS_EVERYONE = (Phase.STEP, Phase.ENDING, Phase.POLICIES)


def ids(ids) -> str:
    """'module 3' or 'modules 1, 4', for messages."""
    ids = sorted(ids)
    return ("module " if len(ids) == 1 else "modules ") + ", ".join(map(str, ids))
