"""The retransmission timer: a timer per peer, answers that stop it, round trips learnt
from requests sent once, and a timeout that doubles at each try."""
import math

from agreeswarm.bus.resend import DATAGRAM, RELIABLE, Resend


def test_a_peer_that_does_not_answer_is_due_again_and_again_each_time_later():
    r = Resend(initial=0.05, floor=0.005, cap=1.0)
    r.start([1, 2], now=0.0)
    assert r.due(0.049) == [] and r.next_at() == 0.05
    assert sorted(r.due(0.05)) == [1, 2]
    assert r.answered(2, now=0.06) == 0.06  # after a resend: a recovery, no round trip learnt
    assert r.srtt is None
    assert r.due(0.149) == [] and r.due(0.151) == [1]  # 0.05 + 2 x 0.05
    assert r.due(0.349) == [] and r.due(0.352) == [1]  # then 4 x 0.05
    assert r.answered(3, now=1.0) is None  # no timer for it


def test_a_timer_that_fires_slows_the_next_requests_until_a_clean_answer():
    r = Resend(initial=0.05, floor=0.005, cap=1.0)
    r.start([1], now=0.0)
    assert r.due(0.05) == [1] and r.rto == 0.1
    r.answered(1, now=0.07)  # after a resend: the RTO stays doubled
    r.start([1], now=1.0)
    assert r.next_at() == 1.1
    r.answered(1, now=1.01)  # a clean answer: back to the round trip's
    assert r.backoff == 1 and math.isclose(r.rto, 0.01 + 4 * 0.005)


def test_round_trips_of_requests_sent_once_set_the_timeout():
    r = Resend(initial=0.05, floor=0.005, cap=1.0)
    for k in range(50):
        r.start([7], now=float(k))
        assert r.answered(7, now=k + 0.002) == 0.0
    assert math.isclose(r.srtt, 0.002) and r.rttvar < 1e-4
    assert r.rto == 0.005  # the floor, above SRTT + 4 RTTVAR
    r.start([7], now=100.0)
    r.measured(0.4)  # a slow answer widens it
    assert 0.05 < r.rto <= 1.0
    r.measured(30.0)
    assert r.rto == 1.0  # at most the cap


def test_clear_stops_every_timer():
    r = Resend()
    r.start([4], now=10.0)
    assert r.next_at() == 10.05
    r.clear()
    assert r.next_at() == math.inf and r.due(100.0) == [] and r.answered(4, 10.25) is None


def test_the_soonest_timer_is_found_among_many_whatever_was_stopped_or_re_armed():
    """Timers kept soonest first (no scan of every peer per arrival): one stopped, one
    re-armed, one armed twice, and the order in which they fire."""
    r = Resend(initial=1.0, floor=0.005, cap=8.0)
    r.start(range(100), now=0.0)
    r.start([5], now=0.5)  # re-armed: due at 1.5, not 1.0
    for p in range(100):
        if p not in (5, 7, 9):
            r.answered(p, now=0.1)  # learnt: the RTO is the floor now
    r.answered(9, now=0.2)
    assert r.next_at() == 1.0 and r.due(0.99) == []
    assert r.due(1.0) == [7]  # once, though its entry and 5's old one were both due
    again = r.timers[7][1]  # 7 re-armed, one (doubled) RTO later
    assert again > 1.0 and r.next_at() == min(again, 1.5)
    fired = [(t, p) for t in (1.499, 1.5) for p in r.due(t)]  # 5 at 1.5; 7 once, if by then
    assert [p for _, p in fired if p == 5] == [5] and [p for _, p in fired].count(7) <= 1
    r.start([3, 3], now=2.0)  # armed twice at once: it fires once
    assert sorted(r.due(100.0)) == sorted({3, 5, 7})  # each once


def test_a_long_answer_keeps_the_timeout_above_it_for_a_while():
    """A round that came late once (its neighbours' lateness, not a lost message): the
    RTO stays at least twice it, though later answers are quick, and fades slowly."""
    r = Resend(initial=1.0, floor=0.1, cap=8.0)
    for k in range(20):
        r.start([1], now=10.0 * k)
        r.answered(1, now=10.0 * k + 0.05)
    assert abs(r.rto - 0.1) < 1e-9  # twice the quick answers: the floor
    r.start([1], now=500.0)
    r.answered(1, now=501.5)  # 1.5 s: late, but it came
    assert r.rto >= 3.0
    for k in range(20):
        r.start([1], now=600.0 + k)
        r.answered(1, now=600.0 + k + 0.05)
    assert 2.5 < r.rto < 3.0  # 20 quick answers later: it fades, slowly


def test_a_datagram_timer_follows_the_round_trips_not_the_longest_answer():
    """A lost datagram holds up a step for its RTO: after one slow answer among quick
    ones, a datagram's RTO comes back to SRTT + 4 RTTVAR, down to its 2 ms floor, where
    the same timer with a reliable link's peak rule stays above twice the slow answer."""
    datagram = DATAGRAM.timer()
    peaked = Resend(DATAGRAM.initial, DATAGRAM.floor, DATAGRAM.cap, peak=RELIABLE.peak)
    for r in (datagram, peaked):
        for k in range(50):
            r.start([1], now=float(k))
            r.answered(1, now=k + 0.0005)
    assert datagram.rto == peaked.rto == 0.002  # the floor
    for r in (datagram, peaked):
        r.start([1], now=100.0)
        r.answered(1, now=100.2)  # one answer took 0.2 s (the host was busy)
        for k in range(60):
            r.start([1], now=200.0 + k)
            r.answered(1, now=200.0 + k + 0.0005)
    assert datagram.rto < 0.003
    assert peaked.rto > 2 * 0.2 * 0.995 ** 61 > 0.29


def test_a_datagram_timer_that_fires_slows_only_its_own_request():
    """A lost datagram is sent again with its own RTO doubled at each try; the requests
    after it (the next step's) keep the RTO the round trips set, where a reliable link's
    timer doubles theirs too."""
    datagram = DATAGRAM.timer()
    shared = Resend(DATAGRAM.initial, DATAGRAM.floor, DATAGRAM.cap, DATAGRAM.peak, shared=True)
    for r in (datagram, shared):
        for k in range(50):
            r.start([1, 2], now=float(k))
            r.answered(1, now=k + 0.01)
            r.answered(2, now=k + 0.01)
        rto = r.rto
        r.start([1, 2], now=100.0)
        r.answered(2, now=100.01)
        assert r.due(100.0 + rto + 1e-9) == [1]  # 1's request, or its answer, was lost
        assert math.isclose(r.timers[1][1], 100.0 + 3 * rto)  # its next try, 2 RTO later
        assert r.due(r.timers[1][1]) == [1]
        assert math.isclose(r.timers[1][1], 100.0 + 7 * rto)  # then 4 RTO later
        r.answered(1, now=100.0 + 3 * rto + 0.01)
        r.start([1, 2], now=101.0)  # the next step
    assert math.isclose(datagram.next_at(), 101.0 + rto)
    assert shared.next_at() > 101.0 + 3 * rto  # doubled twice, by the two firings
