"""Agreement is the modules' own: a listener on every key of a live swarm sees agreement
messages pass between modules only, never to or from the world server, and the run
still equals the engine's, round counts included."""
import queue
import threading

import pytest

from agreeswarm import bus
from swarmutil import (SMALL, Group, assert_same_run, free_port, observer_config,
                       open_when_up, run, sim, swarm_cmd, unique_name)

pytestmark = pytest.mark.swarm  # every test here starts a swarm

AGREEMENT_KINDS = {"agree", "relay", "counts"}


def listen(out, name: str, stop: threading.Event, seen: "queue.SimpleQueue"):
    """The swarm's observer (a closed swarm: read-only credentials) hears every key."""
    session = open_when_up(observer_config(out), stop)
    if session is None:
        return
    with session:
        sub = session.declare_subscriber(f"swarm/{name}/**",
                                         lambda s: seen.put(str(s.key_expr)))
        stop.wait()
        sub.undeclare()


def test_no_agreement_message_goes_to_or_from_the_world(tmp_path):
    name, port = unique_name("agree"), free_port()
    ep = f"tcp/127.0.0.1:{port}"
    args = [*SMALL, "--episodes", "4", "--condition", "agree-all", "--agreement",
            "neighbour-average", "--seed", "31"]
    sim(tmp_path / "sim", args)
    seen: queue.SimpleQueue = queue.SimpleQueue()
    stop = threading.Event()
    t = threading.Thread(target=listen, args=(tmp_path / "swarm", name, stop, seen),
                         daemon=True)
    t.start()
    try:
        with Group() as g:
            code, out, err = run(g, swarm_cmd(
                "run", *args, "--trace", "--quiet", "--out", str(tmp_path / "swarm"),
                "--listen", ep, "--name", name), timeout=180)
    finally:
        stop.set()
        t.join(timeout=10)
    assert code == 0, err
    assert_same_run(tmp_path / "swarm", tmp_path / "sim")
    keys = []
    while not seen.empty():
        keys.append(seen.get())
    k = bus.Keys(name)
    kinds = [(key, k.parse(key)) for key in keys]
    agreement = [(key, kind, dst, src) for key, (kind, dst, src) in kinds
                 if kind in AGREEMENT_KINDS]
    assert len(agreement) > 100  # the listener heard the agreement itself
    for key, kind, dst, src in agreement:
        assert dst != "world" and src is not None, key  # module to module
    to_world = {kind for _, (kind, dst, _) in kinds if dst == "world"}
    from_world = {kind for _, (kind, dst, src) in kinds if dst != "world" and src is None}
    assert to_world <= {"ready", "act", "ended", "done", "theta", "report"}, to_world
    # subscribed to swarm/<name>/**, the listener is a watcher: it gets the watch/ kinds
    assert from_world <= {"obs", "end", "hello", "bye", "frame", "episode"}, from_world
    assert {"frame", "episode"} <= from_world
