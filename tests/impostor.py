"""An impostor on a host, and a watcher that sees what it lets through, for
tests/test_swarm_hosts.py.

    python impostor.py speak --connect EP --credentials FILE --name NAME --own I --as J
                             --to V [--to V ...] [--tls-only]
    python impostor.py watch (--config OBSERVER.json5 | --connect EP --credentials FILE)
                             --name NAME KEY...

Each tries for a minute to reach its router. ``speak``: a client session with real
credentials (a module's, or with ``--tls-only`` just the TLS certificate of a router's
file, without its access list) that asks the world's config for the run id, then,
every 20 ms until killed, says as module J what J says (an action, a done, an agree and
a relay to each module V, its books), and, as a control, module I's books, which those
credentials may say. Each message carries the
attachment ``impostor`` (as J) or ``impostor-ok`` (as I). It prints ``sending`` once it
has the run id.

``watch``: the observer (or a module, with its credentials), subscribed to each KEY
under ``swarm/NAME/``; it prints ``ready`` once subscribed, then a JSON line
``[key, attachment]`` for every sample that carries an impostor's attachment.
"""
from __future__ import annotations

import json
import queue
import sys
import time

import zenoh

from agreeswarm import bus
from agreeswarm.bus import security

BOOKS = {"bad": {}, "late": 0, "resent": {}, "duplicates": {}, "slowest_ms": 0.0}


def _opt(args: list[str], flag: str) -> str:
    return args[args.index(flag) + 1]


def _open(conf):
    """A session, once its router is up (tried for a minute)."""
    limit = time.monotonic() + 60
    while True:
        try:
            return zenoh.open(conf)
        except zenoh.ZError:
            if time.monotonic() > limit:
                raise
            time.sleep(0.2)


def speak(args: list[str]) -> None:
    name, me, j = _opt(args, "--name"), int(_opt(args, "--own")), int(_opt(args, "--as"))
    to = [int(args[k + 1]) for k, a in enumerate(args) if a == "--to"]
    keys = security.load(_opt(args, "--credentials"))
    if "--tls-only" in args:  # a router's certificate, none of its router's config
        keys = {"transport": {"link": {"tls": keys["transport"]["link"]["tls"]}}}
    conf = bus.session_config("client", connect=[_opt(args, "--connect")], security=keys)
    with _open(conf) as s:
        run = None
        while run is None:
            for reply in s.get(f"swarm/{name}/config", timeout=1.0):
                if reply.ok is not None:
                    run = bus.decode("config", reply.ok.payload.to_bytes()).run
        print("sending", flush=True)
        base = {"src": j, "g": 0}
        while True:
            for e in range(3):
                said = [("act", f"world/act/{j}", {"e": e, "t": 0, "a": 0}),
                        ("done", f"world/done/{j}", {"e": e, "R": 9.0, "rounds": 1})]
                for v in to:
                    said += [("agree", f"module/{v}/agree/{j}", {
                        "e": e, "stage": "end", "t": 8, "round": 1, "phase": 0, "R": 9.0,
                        "rows": b"", "vals": b"", "quiet": b""}),
                        ("relay", f"module/{v}/relay/{j}", {
                            "e": e, "round": 1, "complete": True, "have": b"\0", "ids": [j],
                            "Rs": [9.0], "ws": [1.0], "cells": [b""], "tallies": [b""],
                            "sigs": [b""]})]
                for kind, key, m in said:
                    s.put(f"swarm/{name}/{key}", bus.encode(kind, run, **base, **m),
                          attachment=b"impostor")
            for who, tag in ((j, b"impostor"), (me, b"impostor-ok")):
                s.put(f"swarm/{name}/watch/module/{who}", b"books", attachment=tag)
            time.sleep(0.02)


def watch(args: list[str]) -> None:
    name = _opt(args, "--name")
    keys = args[args.index("--name") + 2:]
    q: queue.SimpleQueue = queue.SimpleQueue()
    if "--config" in args:
        conf = zenoh.Config.from_file(_opt(args, "--config"))
    else:
        conf = bus.session_config("client", connect=[_opt(args, "--connect")],
                                  security=security.load(_opt(args, "--credentials")))
    with _open(conf) as s:
        subs = [s.declare_subscriber(f"swarm/{name}/{k}", q.put) for k in keys]
        print("ready", flush=True)
        while subs:
            x = q.get()
            tag = x.attachment.to_bytes() if x.attachment is not None else b""
            if tag.startswith(b"impostor"):
                print(json.dumps([str(x.key_expr), tag.decode()]), flush=True)


if __name__ == "__main__":
    {"speak": speak, "watch": watch}[sys.argv[1]](sys.argv[2:])
