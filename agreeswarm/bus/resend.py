"""When to send a message again (no I/O): a retransmission timer per peer, and the round
trip it learns from the answers (RFC 6298).

The swarm's exchanges are requests that are answered: an observation by an action,
an episode's end by its ``ended``, an agreement round by the neighbour's round. A
process that has sent a request arms a timer for the peer; the answer stops it. A
timer that fires means the request, or its answer, was lost: the process sends the
request again, and the peer, hearing it twice, answers again. The first timeout is
``initial``; after it, RTO = SRTT + 4 RTTVAR from the answers of requests sent once
(Karn's rule), at least ``floor``; each try of the same request doubles it, up to
``cap``. Over a reliable link a timer that fires also doubles the RTO of the requests
after it (``shared``), and each answer to a request sent once halves it back: a peer
that is slow, not lost, is not asked again and again.

Over a reliable link the RTO is also at least ``peak`` (2) times the longest answer
lately (which fades by ``PEAK_FADE`` an answer, about half in 140): a neighbour's round
comes when that neighbour has heard all of its own, and a round's lateness has a long
tail in the rounds that carry most records, which SRTT + 4 RTTVAR does not cover (its
size at 100 modules: docs/benchmarks.md, "a neighbour's round's lateness").

A datagram's answer comes at once (an obs's act, an end's ended), a lost one holds up
the whole step for its RTO, and a copy sent for nothing costs only a datagram. So a
datagram's timer has no peak rule, a low floor, and a firing doubles only its own
request's RTO (shared, it made the step after a lost datagram wait two RTOs for its
own: docs/benchmarks.md, "15 modules on 3 hosts"). On a host that drops packets, a step
costs far less with these rules than with the reliable link's (docs/benchmarks.md, "a
host dropping a share of every packet").
"""
from __future__ import annotations

import heapq
import itertools
import math
from dataclasses import dataclass
from typing import NamedTuple

PEAK_FADE = 0.995  # of the longest answer lately, at each answer


class Timer(NamedTuple):
    """A peer's timer: its request was first sent at ``sent``, and has been sent again
    ``tries`` times; the timer fires at ``due``. ``order`` tells its Entry from stale ones."""
    sent: float
    due: float
    tries: int
    order: int


class Entry(NamedTuple):
    """A timer armed, in ``Resend._soonest``: soonest first (``order`` breaks ties)."""
    due: float
    order: int
    peer: object


class Resend:
    def __init__(self, initial: float = 0.05, floor: float = 0.005, cap: float = 1.0,
                 peak: float = 2.0, shared: bool = True):
        self.initial, self.floor, self.cap = initial, floor, cap
        self.times_peak = peak  # the RTO is at least this many times the longest answer
        self.shared = shared  # does a firing double the RTO of the requests after it?
        self.srtt: float | None = None
        self.rttvar = 0.0
        self.peak = 0.0  # the longest answer lately, fading
        self.backoff = 1  # doubled by a timer that fires, halved by a clean answer
        self.timers: dict = {}  # peer -> its Timer
        # an Entry for every timer armed, soonest first: a process that waits for N peers
        # finds the soonest in O(1), not by a scan of N timers per arrival.
        # An entry whose timer was stopped or re-armed since is stale, and skipped.
        self._soonest: list = []
        self._order = itertools.count()

    @property
    def rto(self) -> float:
        base = self.initial if self.srtt is None else max(self.srtt + 4 * self.rttvar,
                                                          self.times_peak * self.peak, self.floor)
        return min(base * self.backoff, self.cap)

    def measured(self, rtt: float) -> None:
        """A round trip of a request sent once."""
        self.peak = max(rtt, self.peak * PEAK_FADE)
        if self.srtt is None:
            self.srtt, self.rttvar = rtt, rtt / 2
        else:
            self.rttvar = 0.75 * self.rttvar + 0.25 * abs(self.srtt - rtt)
            self.srtt = 0.875 * self.srtt + 0.125 * rtt

    def _arm(self, peer, sent: float, due: float, tries: int) -> None:
        t = self.timers[peer] = Timer(sent, due, tries, next(self._order))
        heapq.heappush(self._soonest, Entry(due, t.order, peer))

    def start(self, peers, now: float) -> None:
        """Requests went to ``peers`` at ``now``: arm their timers."""
        due = now + self.rto
        for p in peers:
            self._arm(p, now, due, 0)

    def answered(self, peer, now: float) -> float | None:
        """``peer`` answered: stop its timer, and learn the round trip if the request went
        once. None when no timer was armed for it; else 0, or, when the request had to be
        sent again, how long the answer took from the first send (a recovery)."""
        t = self.timers.pop(peer, None)
        if t is None:
            return None
        if t.tries == 0:
            self.measured(now - t.sent)
            self.backoff = max(1, self.backoff // 2)
            return 0.0
        return now - t.sent

    def _drop_stale(self) -> None:
        heap = self._soonest
        while heap:
            t = self.timers.get(heap[0].peer)
            if t is not None and t.order == heap[0].order:
                return
            heapq.heappop(heap)

    def due(self, now: float) -> list:
        """The peers whose timers fired, each re-armed with its RTO doubled (``shared``:
        the RTO of every request after them too)."""
        fired = []
        heap = self._soonest
        while True:
            self._drop_stale()
            if not heap or heap[0].due > now:
                break
            fired.append(heapq.heappop(heap).peer)
        if fired:
            if self.shared and self.rto < self.cap:
                self.backoff *= 2
            for p in fired:
                t = self.timers[p]
                tries = t.tries + 1
                rto = self.rto if self.shared else min(self.rto * 2 ** tries, self.cap)
                self._arm(p, t.sent, now + rto, tries)
        return fired

    def next_at(self) -> float:
        """When the next timer fires (infinity when none is armed)."""
        self._drop_stale()
        return self._soonest[0].due if self._soonest else math.inf

    def clear(self) -> None:
        self.timers.clear()
        self._soonest.clear()


@dataclass(frozen=True)
class Delivery:
    """How hard a process works to get its messages through, by its transport.

    Over a reliable transport (TCP, TLS, QUIC's stream) a message is lost only when a
    queue that stays full drops it, or a link closes: a timer waits long before it sends
    again (a second at least: on a loaded host of 100 modules a neighbour's round is late
    by much of that, and shorter timers sent many a message twice: docs/benchmarks.md,
    "a neighbour's round's lateness"). A datagram may be lost at any time: it is sent
    again after a few round trips. (A datagram's copies sent at once, ``--copies``, are
    the Bus's: bus/session.py.)"""
    initial: float
    floor: float
    cap: float
    peak: float  # the RTO is at least this many times the longest answer lately
    shared: bool  # a firing doubles the RTO of the requests after it too

    def timer(self) -> Resend:
        return Resend(self.initial, self.floor, self.cap, self.peak, self.shared)


RELIABLE = Delivery(initial=2.0, floor=1.0, cap=8.0, peak=2.0, shared=True)
# a datagram (QUIC's best-effort link, bus/transport.py) may be lost at any time: sent
# again after SRTT + 4 RTTVAR, with a floor below a step's obs to act on a calm host
# (docs/benchmarks.md, "a QUIC round trip on loopback")
DATAGRAM = Delivery(initial=0.05, floor=0.002, cap=1.0, peak=0.0, shared=False)
