"""The swarm's two transports, and what each means for an endpoint, a kind and a timer.

- ``tcp`` (the default): TCP on one machine, TLS (``tls/``, with swarm keys'
  certificates) across machines. Every message is reliable. A lost packet waits for
  TCP's retransmission timer, at least 200 ms, and everything behind it on the link
  waits too.
- ``quic``: QUIC with mixed reliability: one connection that carries a reliable stream
  and best-effort datagrams (``udp/HOST:PORT?rel=1;mixed_rel=1;multistream=0`` on one
  machine, QUIC without TLS; ``quic/...`` with the same certificates across machines).
  The small messages of every step and every end (``Kind.datagram``: obs, act, end,
  ended, done) go best effort, each in a datagram, and the swarm's own timers, short
  over QUIC, send a lost one again; everything else (rounds, counts, policies, pings,
  hellos, abort, bye, the config) goes on the stream, which QUIC recovers in about a
  round trip, with no 200 ms floor. ``multistream=0`` keeps one stream: Zenoh's
  streams per priority let a message overtake the declaration of its key, and the
  router drops it (the first put on a new key; eclipse-zenoh/zenoh#2529).

docs/swarm.md says which to use when.
"""
from __future__ import annotations

import re
import socket

from .resend import DATAGRAM, RELIABLE, Delivery
from .kinds import TABLE

TRANSPORTS = ("tcp", "quic")
QUIC_OPTIONS = "rel=1;mixed_rel=1;multistream=0"
_ENDPOINT = re.compile(r"^(tcp|tls|udp|quic)/([^?#]+)(\?[^#]*)?(#.*)?$")


def endpoint_for(endpoint: str, transport: str) -> str:
    """``endpoint`` as ``transport`` takes it: a tcp/ or tls/ endpoint becomes QUIC's for
    quic (udp/ without TLS, quic/ with it, and the swarm's options); one that is QUIC
    already must carry them. ValueError names what does not fit."""
    m = _ENDPOINT.match(endpoint or "")
    if transport not in TRANSPORTS:
        raise ValueError(f"--transport must be one of {', '.join(TRANSPORTS)}, got "
                         f"{transport!r}")
    if not m:
        return endpoint  # another Zenoh link (unixsock-stream, ws): as given, over TCP's rules
    proto, address, meta, conf = m.group(1), m.group(2), m.group(3) or "", m.group(4) or ""
    if transport == "tcp":
        if proto in ("udp", "quic"):
            raise ValueError(f"{endpoint} is QUIC: give --transport quic")
        return endpoint
    if proto in ("udp", "quic"):
        options = set(meta.lstrip("?").split(";")) - {""}
        if not {"rel=1", "mixed_rel=1"} <= options:
            raise ValueError(f"{endpoint}: --transport quic needs rel=1;mixed_rel=1 in the "
                             f"endpoint (or give it as tcp/ or tls/)")
        return endpoint
    if meta:
        raise ValueError(f"{endpoint}: with --transport quic, give the endpoint without "
                         f"options (the swarm sets them)")
    return f"{'quic' if proto == 'tls' else 'udp'}/{address}?{QUIC_OPTIONS}{conf}"


def transport_of(endpoint: str | None) -> str:
    m = _ENDPOINT.match(endpoint or "")
    return "quic" if m and m.group(1) in ("udp", "quic") else "tcp"


def best_effort(kind: str, transport: str) -> bool:
    """Does a message of ``kind`` go best effort, in a datagram?"""
    return transport == "quic" and TABLE[kind].datagram


def delivery(kind: str, transport: str) -> Delivery:
    """How hard a process works to get a message of ``kind`` through: short timers for a
    datagram, long ones for what a reliable link carries (resend.py)."""
    return DATAGRAM if best_effort(kind, transport) else RELIABLE


def host_port(endpoint: str) -> tuple[str, int] | None:
    m = _ENDPOINT.match(endpoint or "")
    if not m:
        return None
    host, _, port = m.group(2).rpartition(":")
    return (host.strip("[]"), int(port)) if port.isdigit() else None


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port nobody listens on at ``host`` just now (the kernel's choice)."""
    with socket.socket() as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def listening(endpoint: str) -> bool:
    """Does something hold this endpoint already: accept TCP connections (tcp/, tls/), or
    hold its UDP port, on this machine (udp/, quic/)?"""
    m, where = _ENDPOINT.match(endpoint or ""), host_port(endpoint)
    if not m or where is None:
        return False
    if m.group(1) in ("tcp", "tls"):
        try:
            with socket.create_connection(where, timeout=1.0):
                return True
        except OSError:
            return False
    family = socket.AF_INET6 if ":" in where[0] else socket.AF_INET
    with socket.socket(family, socket.SOCK_DGRAM) as s:
        try:
            s.bind(where)
        except OSError as e:
            return e.errno == 98  # EADDRINUSE; another error (not this host's): no
    return False
