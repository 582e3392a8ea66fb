"""A scripted bus, for driving the world server or a module node without Zenoh.

It hands the process what the test queued, in order, and records what the process
sends; ``respond(key, payload)`` may queue more in answer to each send, as the rest of
a swarm would. Time passes only as the process waits: ``next`` sleeps at most
``step`` seconds when nothing is queued.
"""
from __future__ import annotations

import time
from dataclasses import replace

from agreeswarm.bus import Item, Keys, decode, encode
from agreeswarm.bus.resend import RELIABLE, Delivery

PATIENT = replace(RELIABLE, initial=60.0, floor=60.0, cap=60.0)  # nothing goes again

RUN = "0123456789abcdef"


class ScriptedBus:
    def __init__(self, keys: Keys, config: bytes | None = None, respond=None,
                 step: float = 0.005, delivery: Delivery = PATIENT):
        self.keys, self.config, self.respond, self.step = keys, config, respond, step
        self.delivery = delivery
        self.inbox: list[Item] = []
        self.sent: list[tuple[str, bytes]] = []
        self.replies: list[bytes] = []
        self.watchers = False  # does anyone subscribe to the watch/... kinds?
        self.traffic: dict[str, list[int]] = {}  # as Bus.traffic (the tests count nothing)

    def watched(self, key):
        return self.watchers

    def timer(self, kind):
        return self.delivery.timer()

    def declare(self, keys):
        pass

    def query(self, key, timeout):
        return [self.config] if self.config is not None else []

    ask = query  # no process to wait for here: the config is there, or it never comes

    def watch(self, key):
        pass

    subscribe = token = serve = watch

    def close(self):
        pass

    def put(self, key, payload, tag=None):
        self.sent.append((key, payload))
        if self.respond is not None:
            self.inbox += self.respond(key, payload) or []

    def reply(self, query, key, payload):
        self.replies.append(payload)

    def next(self, timeout):
        if self.inbox:
            return self.inbox.pop(0)
        time.sleep(min(max(timeout or 0.0, 0.0), self.step))
        return None

    # what the test reads back
    def kinds(self, prefix: str = "") -> list[str]:
        return [self.keys.parse(k)[0] for k, _ in self.sent if k.startswith(prefix)]

    def messages(self, kind: str, **key) -> list[dict]:
        want = self.keys.of(kind, **key) if key else None
        out = []
        for k, p in self.sent:
            if (want is None and self.keys.parse(k)[0] == kind) or k == want:
                out.append(decode(kind, p))
        return out


def item(keys: Keys, kind: str, dst=None, src=None, run=RUN, **fields) -> Item:
    """A message of ``kind`` as it arrives."""
    if src is not None:
        fields.setdefault("src", src)
    return Item(keys.of(kind, dst=dst, src=src), encode(kind, run, **fields))


def alive(keys: Keys, i: int | None, up: bool = True) -> Item:
    """A liveliness change: module i's token (the world's, for None)."""
    key = keys.alive_world if i is None else keys.alive_module(i)
    return Item(key, None, alive=up)
