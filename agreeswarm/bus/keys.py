"""The key expressions of one swarm, ``swarm/<name>/...``, built and parsed from the table
of kinds (``kinds.py``)."""
from __future__ import annotations

import re

from . import kinds as K
from .kinds import BadMessage

DEFAULT_NAME = "default"
NAME_RE = re.compile(r"^[A-Za-z0-9_.-]+$")
MAX_ID_DIGITS = 6


def check_name(name: str) -> str:
    if not NAME_RE.match(name or ""):
        raise ValueError(f"--name must be letters, digits, '.', '_' or '-', got {name!r}")
    return name


def _id(text: str) -> int:
    if not text.isdigit() or len(text) > MAX_ID_DIGITS:
        raise BadMessage(f"module id {text!r} in the key is not a number")
    return int(text)


class Keys:
    """The keys of swarm ``name``: ``of(kind, dst=, src=)`` builds one, ``parse`` reads one."""

    def __init__(self, name: str):
        self.name = check_name(name)
        self.root = f"swarm/{name}"
        r = self.root
        self.config = f"{r}/config"
        self.world_inbox = f"{r}/world/**"  # what the world subscribes to
        self.alive_world = f"{r}/alive/world"
        self.alive_modules = f"{r}/alive/module/*"
        self._parsed: dict[str, tuple] = {}
        self._built: dict[tuple, str] = {}
        self._version = -1

    def of(self, kind: str, dst: int | None = None, src: int | None = None) -> str:
        """The key of a message of ``kind`` to module ``dst`` (if the kind has one) from
        module ``src`` (if a module sends it)."""
        memo = (kind, dst, src)
        key = self._built.get(memo)
        if key is not None:
            return key
        parts = []
        for s in K.kind(kind).segments:
            if s == "<dst>":
                s = str(dst) if dst is not None else "*"
            elif s == "<src>":
                s = str(src) if src is not None else "*"
            parts.append(s)
        key = self._built[memo] = f"{self.root}/{'/'.join(parts)}"
        return key

    def module_inbox(self, i: int) -> str:
        """What module i subscribes to: its own keys, and (they match) the broadcasts."""
        return f"{self.root}/module/{i}/**"

    def alive_module(self, i: int) -> str:
        return f"{self.root}/alive/module/{i}"

    def module_of_token(self, key: str) -> int | None:
        """The id in a module's liveliness key, or None for any other key."""
        prefix = f"{self.root}/alive/module/"
        rest = key[len(prefix):] if key.startswith(prefix) else ""
        return int(rest) if rest.isdigit() and len(rest) <= MAX_ID_DIGITS else None

    def parse(self, key: str) -> tuple[str, str, int | None]:
        """(kind, destination 'world' | '<i>' | '*', sender id or None) of one of our keys;
        BadMessage otherwise. Keys repeat, so each is parsed once."""
        if self._version != K.version[0]:
            self._parsed, self._version = {}, K.version[0]
        hit = self._parsed.get(key)
        if hit is None:
            if len(self._parsed) > 100_000:  # junk on random keys must not fill memory
                self._parsed.clear()
            hit = self._parsed[key] = self._match(key)
        if isinstance(hit, BadMessage):
            raise hit
        return hit

    def _match(self, key: str):
        prefix = self.root + "/"
        if not key.startswith(prefix):
            return BadMessage("not a key of this swarm")
        parts = key[len(prefix):].split("/")
        for k in K.TABLE.values():
            if len(k.segments) != len(parts):
                continue
            dst, src = ("world" if parts[0] == "world" else None), None
            try:
                for pat, s in zip(k.segments, parts):
                    if pat == "<dst>":
                        dst = s if s == "*" else str(_id(s))
                    elif pat == "<src>":
                        src = _id(s)
                    elif pat == "*" and s == "*":
                        dst = "*"
                    elif pat != s:
                        break
                else:
                    return k.name, "world" if k.query else dst, src
            except BadMessage as e:
                return e
        return BadMessage("unknown key")
