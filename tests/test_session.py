"""Opening a session: a router that comes up during an attempt is not a refusal."""
import pytest
import zenoh

from agreeswarm.bus import session as endpoint
from agreeswarm.bus.session import ConnectError as EndpointError
from agreeswarm.bus.session import open_session

EP = "tls/10.0.0.1:7447"


def scripted(monkeypatch, opens, up):
    """zenoh.open fails or succeeds as ``opens`` says, in turn; ``listening`` answers
    from ``up``, in turn. Returns the list of calls made to zenoh.open."""
    opens, up, calls = list(opens), list(up), []

    def fake_open(conf):
        calls.append(conf)
        if opens.pop(0):
            return "session"
        raise zenoh.ZError("Unable to connect to any of [Single(tls/10.0.0.1:7447)]!")
    monkeypatch.setattr(zenoh, "open", fake_open)
    monkeypatch.setattr(endpoint, "listening", lambda ep: up.pop(0))
    monkeypatch.setattr(endpoint.time, "sleep", lambda s: None)
    return calls


def test_a_router_that_comes_up_during_an_attempt_gets_another(monkeypatch):
    # down at the first failure, up at the second: it came up while attempt 2 ran
    calls = scripted(monkeypatch, [False, False, True], [False, True])
    assert open_session({}, "reach it", retry_for=60, connect=EP, who="module 1") == "session"
    assert len(calls) == 3


def test_a_router_up_before_the_attempt_that_fails_is_a_refusal(monkeypatch):
    calls = scripted(monkeypatch, [False, False, False], [True, True])
    with pytest.raises(EndpointError, match="module 1: the router at .* refused"):
        open_session({}, "reach it", retry_for=60, connect=EP, who="module 1")
    assert len(calls) == 2


def test_without_retrying_a_router_that_is_up_still_gets_a_second_attempt(monkeypatch):
    calls = scripted(monkeypatch, [False, True], [True])
    assert open_session({}, "reach it", retry_for=0, connect=EP, who="the world") == "session"
    assert len(calls) == 2


def test_a_router_that_never_comes_up_fails_after_the_wait(monkeypatch):
    scripted(monkeypatch, [False] * 3, [False] * 3)
    with pytest.raises(EndpointError, match="cannot reach it: Unable to connect"):
        open_session({}, "reach it", retry_for=0, connect=EP, who="module 1")


@pytest.mark.parametrize("connect,listen", [
    ("tcp/127.0.0.1:7447", ["tcp/127.0.0.1:0"]),
    ("tcp/[::1]:7447", ["tcp/[::1]:0"]),
    ("tcp/localhost:7447", ["tcp/localhost:0"]),
    ("tcp/127.0.0.2:7447", ["tcp/127.0.0.2:0"]),
    ("tls/127.0.0.1:7447", []),  # a closed swarm's peers do not listen
])
def test_a_peer_of_a_router_on_loopback_listens_on_loopback_only(connect, listen):
    from agreeswarm.bus.session import peer_listen
    assert peer_listen(connect) == listen


def test_a_peer_of_a_distant_router_listens_on_the_address_it_reaches_it_from():
    """Not on every interface: on the one the route to the router leaves by."""
    from agreeswarm.bus.session import peer_listen
    (ep,) = peer_listen("tcp/192.0.2.77:7447")  # TEST-NET-1: routed by the default route
    assert not ep.startswith("tcp/0.0.0.0") and not ep.startswith("tcp/[::]")
