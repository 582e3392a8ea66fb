"""A module node's phase machine, driven through a scripted bus with no Zenoh: an episode
from hello to policy, going back (to the start of an episode, to the end of the run),
an exchange whose messages came early, an abort, and the world leaving."""
import time
from dataclasses import replace

import numpy as np
import pytest

from agreeswarm.bus import Keys, decode, encode
from agreeswarm.rules.config import RunConfig
from agreeswarm.module_node.node import ModuleNode, NodeError, Phase, Stopped
from agreeswarm.module_node.state import ModuleStates
from agreeswarm.bus.resend import RELIABLE
from scripted import PATIENT, RUN, ScriptedBus, alive, item

KEYS = Keys("unit")


def node(tmp_path, respond=None, timeout=3.0, i=0, delivery=PATIENT, **cfg):
    c = RunConfig(**{**dict(modules=3, shape=(3, 1), steps=4, episodes=2, condition="dgaps"),
                     **cfg}).resolved()
    config = encode("config", RUN, config=c.to_dict(), deadline=5.0, timeout=timeout, keys=[],
                    checkpoint_every=0)
    bus = ScriptedBus(KEYS, config, respond, delivery=delivery)
    bus.inbox = [alive(KEYS, None)]
    n = ModuleNode(bus, i, timeout=timeout, states=ModuleStates(tmp_path / f"m{i}", i))
    phases = []
    to = n.to

    def record(phase, **where):
        to(phase, **where)
        phases.append((phase, n.where.e, n.where.t))
    n.to = record
    return n, bus, phases, c


class World:
    """The world and the other modules, as module 0 hears them: a hello, pings, an
    observation for each action, an end after the last step, bye after the policy."""

    def __init__(self, cfg, g=0):
        self.cfg, self.g = cfg, g

    def start(self, e=0):
        g = self.g
        return [item(KEYS, "hello", e=e, g=g), item(KEYS, "ping", src=1, g=g),
                item(KEYS, "ping", src=2, g=g)]

    def obs(self, e, t):
        return item(KEYS, "obs", dst=0, e=e, g=self.g, t=t, o=t, dx=1 if t else 0,
                    missed=False, links=[])

    def __call__(self, key, payload):
        kind = KEYS.parse(key)[0]
        m = decode(kind, payload)
        T = self.cfg.steps
        if kind == "ready" and len(m.heard) == self.cfg.modules - 1 and \
                m.e < self.cfg.episodes:  # everyone hears everyone: the episode starts
            return [self.obs(m.e, 0)]
        if kind == "act":
            if m.t + 1 < T:
                return [self.obs(m.e, m.t + 1)]
            return [item(KEYS, "end", dst=0, e=m.e, g=self.g, R=3.0, mean=None, dx=1,
                         missed=False, links=[])]
        if kind == "done" and m.e + 1 < self.cfg.episodes:
            return [self.obs(m.e + 1, 0)]
        if kind == "theta":
            return [item(KEYS, "bye")]


def test_a_module_goes_from_hello_to_its_policy_through_every_phase(tmp_path):
    n, bus, phases, cfg = node(tmp_path)
    world = World(cfg)
    bus.respond = world
    bus.inbox += world.start()
    n.run()
    T, E = cfg.steps, cfg.episodes
    want = [(Phase.WAITING, 0, 0), (Phase.JOINING, 0, 0)]
    for e in range(E):
        want += [(Phase.ACTING, e, t) for t in range(T)] + [(Phase.ENDING, e, T - 1)]
    want += [(Phase.FINISHED, E, T - 1), (Phase.DONE, E, T - 1)]
    assert phases == want, phases
    acts = bus.messages("act", src=0)
    assert [(m.e, m.t) for m in acts] == [(e, t) for e in range(E) for t in range(T)]
    assert [m.R for m in bus.messages("done", src=0)] == [3.0, 3.0]
    assert len(bus.messages("theta", src=0)) == 1


def test_a_module_sends_its_status_only_while_someone_watches(tmp_path):
    """Unwatched, no status goes out; watched, one after each update, with its books."""
    for watched in (False, True):
        n, bus, phases, cfg = node(tmp_path / str(watched))
        bus.watchers = watched
        world = World(cfg)
        bus.respond = world
        bus.inbox += world.start()
        n.run()
        status = bus.messages("status", src=0)
        dones = bus.messages("done", src=0)
        if not watched:
            assert status == [] and "status" not in bus.kinds()
        else:
            assert [(m.e, m.rounds) for m in status] == \
                [(m.e, m.rounds) for m in dones]
            assert all(m.bad == m.late == 0 for m in status)


def test_the_last_done_goes_again_with_the_policy_until_bye(tmp_path):
    """The last episode's done is lost: no next observation will say the world has it, so
    it goes again with the policy, until bye."""
    quick = replace(RELIABLE, initial=0.05, floor=0.05, cap=0.2)
    n, bus, phases, cfg = node(tmp_path, episodes=1, delivery=quick)
    world = World(cfg)
    policies = []

    def respond(key, payload):
        kind = KEYS.parse(key)[0]
        if kind == "done" and not bus.messages("done", src=0)[1:]:
            return None  # the first is lost
        if kind == "theta":
            policies.append(1)
            if not bus.messages("done", src=0)[1:]:
                return None  # the world waits for the done
        return world(key, payload)
    bus.respond = respond
    bus.inbox += world.start()
    n.run()
    dones = bus.messages("done", src=0)
    assert len(dones) >= 2 and {(m.e, m.R) for m in dones} == {(0, 3.0)}
    assert len(policies) >= 2 and phases[-1][0] is Phase.DONE


def test_a_newer_hello_mid_episode_sends_the_module_back_to_its_start(tmp_path):
    """Generation 1 asks for episode 1 again while the module is in it: it goes back to its
    saved state at the start of episode 1, and chooses the same actions again."""
    n, bus, phases, cfg = node(tmp_path)
    world = World(cfg)
    asked = []

    def respond(key, payload):
        kind = KEYS.parse(key)[0]
        m = decode(kind, payload)
        if kind == "act" and (m.e, m.t, m.g) == (1, 2, 0) and not asked:
            asked.append(1)
            world.g = 1
            return world.start(e=1)
        return world(key, payload)
    bus.respond = respond
    bus.inbox += world.start()
    n.run()
    acts = bus.messages("act", src=0)
    first = [m.a for m in acts if m.e == 1 and m.g == 0]
    again = [m.a for m in acts if m.e == 1 and m.g == 1]
    assert len(first) == 3 and again[:3] == first and len(again) == cfg.steps
    assert (Phase.JOINING, 1, 0) in phases
    # a ready with the first ping, and another once it hears everyone
    assert list(dict.fromkeys((m.e, m.g) for m in bus.messages("ready", src=0))) == \
        [(0, 0), (1, 1)]


def test_a_module_sent_back_to_the_end_of_the_run_sends_its_policy_again(tmp_path):
    """After the last episode (e = E, a new generation) there is no episode to wait for:
    it says ready and sends its policy again."""
    n, bus, phases, cfg = node(tmp_path, episodes=3)
    E, g = cfg.episodes, 1
    theta = np.full((256, 9), 0.5)
    n.states.save(E, RUN, cfg.to_dict(), theta, np.random.default_rng(0).bit_generator.state, 0)

    def respond(key, payload):
        if key == KEYS.of("theta", src=0):  # module 2 pings again; the world says goodbye
            return [item(KEYS, "ping", src=2, g=g), item(KEYS, "bye")]
    bus.respond = respond
    bus.inbox += [item(KEYS, "hello", e=E, g=g), item(KEYS, "ping", src=1, g=g),
                  item(KEYS, "ping", src=2, g=g)]
    t0 = time.monotonic()
    n.run()
    assert time.monotonic() - t0 < 3.0  # not a timeout: it finished
    ready = bus.messages("ready", src=0)
    policies = bus.messages("theta", src=0)
    assert {(m.e, m.g) for m in ready} == {(E, g)} and ready[-1].heard == [1, 2]
    assert len(policies) == 1 and policies[0].g == g
    assert np.array_equal(np.frombuffer(policies[0].theta, "<f8").reshape(256, 9), theta)
    # one, as it joined: module 2, heard already, gets no other when it pings again
    assert len(bus.messages("ping", src=0)) == 1


def test_an_exchange_whose_messages_came_early_goes_on_without_waiting(tmp_path):
    """Module 1's relays of both rounds are there before module 0's flood begins: each
    round is combined as soon as it can be, with no wait for another arrival."""
    n, bus, phases, cfg = node(tmp_path, modules=2, shape=(2, 1), steps=1, episodes=1,
                               condition="agree-reward", agreement="flood", timeout=20.0)
    g = 0
    relay = dict(e=0, g=g, cells=[b""], tallies=[b""], sigs=[b""])
    early = [item(KEYS, "relay", dst=0, src=1, round=1, complete=False, have=b"\x02", ids=[1],
                  Rs=[-1.0], ws=[2.0], **relay),
             item(KEYS, "relay", dst=0, src=1, round=2, complete=True, have=b"\x03", ids=[],
                  Rs=[], ws=[], **{**relay, "cells": [], "tallies": [], "sigs": []})]

    def respond(key, payload):
        kind = KEYS.parse(key)[0]
        if kind == "ready" and decode("ready", payload).heard == [1]:
            return [item(KEYS, "obs", dst=0, e=0, g=g, t=0, o=0, dx=0, missed=False, links=[])]
        if kind == "act":
            return [*early, item(KEYS, "end", dst=0, e=0, g=g, R=1.0, mean=None, dx=0,
                                 missed=False, links=[1])]
        if kind == "theta":
            return [item(KEYS, "bye")]
    bus.respond = respond
    bus.inbox += [item(KEYS, "hello", e=0, g=g), item(KEYS, "ping", src=1, g=g)]
    t0 = time.monotonic()
    n.run()
    assert time.monotonic() - t0 < 5.0
    (done,) = bus.messages("done", src=0)
    assert done.R == (2 * 1.0 + 2 * -1.0) / 4 and done.rounds == 2
    assert n.tally.total == 0


def test_a_round_lost_before_its_next_came_is_asked_for_again(tmp_path):
    """Module 1's relay of round 1 is lost and its round 2 comes (it has mine): module 0
    still waits for round 1, and sends its own again until module 1 answers with it.
    Stopping the timer on the early round 2 left both waiting for ever (issue 30)."""
    fast = replace(RELIABLE, initial=0.02, floor=0.01, cap=0.05)
    n, bus, phases, cfg = node(tmp_path, modules=2, shape=(2, 1), steps=1, episodes=1,
                               condition="agree-reward", agreement="flood", timeout=2.0,
                               delivery=fast)
    g = 0
    relay = dict(e=0, g=g, cells=[b""], tallies=[b""], sigs=[b""])
    first = item(KEYS, "relay", dst=0, src=1, round=1, complete=False, have=b"\x02", ids=[1],
                 Rs=[-1.0], ws=[2.0], **relay)
    second = item(KEYS, "relay", dst=0, src=1, round=2, complete=True, have=b"\x03", ids=[],
                  Rs=[], ws=[], **{**relay, "cells": [], "tallies": [], "sigs": []})
    mine = []

    def respond(key, payload):
        kind = KEYS.parse(key)[0]
        if kind == "ready" and decode("ready", payload).heard == [1]:
            return [item(KEYS, "obs", dst=0, e=0, g=g, t=0, o=0, dx=0, missed=False, links=[])]
        if kind == "act":
            return [item(KEYS, "end", dst=0, e=0, g=g, R=1.0, mean=None, dx=0, missed=False,
                         links=[1])]
        if kind == "relay" and decode("relay", payload).round == 1:
            mine.append(payload)  # the first: module 1 takes it; its round 1 is lost
            return [second] if len(mine) == 1 else [first]  # a copy: the answer comes
        if kind == "theta":
            return [item(KEYS, "bye")]
    bus.respond = respond
    bus.inbox += [item(KEYS, "hello", e=0, g=g), item(KEYS, "ping", src=1, g=g)]
    n.run()
    assert len(mine) >= 2
    (done,) = bus.messages("done", src=0)
    assert done.R == (2 * 1.0 + 2 * -1.0) / 4 and done.rounds == 2


def test_abort_sends_the_policy_and_stops(tmp_path):
    n, bus, phases, cfg = node(tmp_path)
    world = World(cfg)

    def respond(key, payload):
        if KEYS.parse(key)[0] == "act":
            return [item(KEYS, "abort", reason="the world gave up")]
        return world(key, payload)
    bus.respond = respond
    bus.inbox += world.start()
    with pytest.raises(Stopped, match="the world server stopped the run: the world gave up"):
        n.run()
    assert phases[-1][0] is Phase.STOPPED
    assert len(bus.messages("theta", src=0)) == 1


def test_a_world_that_leaves_is_waited_for_then_given_up_on(tmp_path):
    n, bus, phases, cfg = node(tmp_path, timeout=0.5)
    world = World(cfg)

    def respond(key, payload):
        if KEYS.parse(key)[0] == "act":
            return [alive(KEYS, None, False)]  # and it never comes back
        return world(key, payload)
    bus.respond = respond
    bus.inbox += world.start()
    t0 = time.monotonic()
    with pytest.raises(NodeError, match="the world server left the swarm and did not come "
                                        "back within 0.5 s"):
        n.run()
    assert 0.4 < time.monotonic() - t0 < 3.0


def _average_theta_world(cfg, neighbour_theta, lose_first=False):
    """Module 0 of a line of 3 in average-theta: its end names module 1, its only
    neighbour, whose theta (with 2 neighbours of its own) comes before that end, or
    (``lose_first``) only when module 0 sends its own again; after module 0's done, a copy
    of module 1's theta, as module 1 sends it when it has not heard module 0's."""
    world = World(cfg)
    theirs = item(KEYS, "consensus", dst=0, src=1, e=0, g=0, degree=2,
                  theta=neighbour_theta.astype("<f8").tobytes())
    mine = []

    def respond(key, payload):
        kind = KEYS.parse(key)[0]
        m = decode(kind, payload)
        if kind == "act" and m.t + 1 == cfg.steps:
            end = item(KEYS, "end", dst=0, e=0, g=0, R=3.0, mean=None, dx=1, missed=False,
                       links=[1])
            return [end] if lose_first else [theirs, end]
        if kind == "consensus":
            mine.append(m)
            return [theirs] if lose_first and len(mine) == 2 else None
        if kind == "done":
            return [theirs]
        return world(key, payload)
    return respond, mine, world


@pytest.mark.parametrize("weights", ["metropolis", "mean"])
def test_a_module_averages_its_theta_with_its_neighbours_before_it_says_done(tmp_path,
                                                                            weights):
    """average-theta: after its update, module 0 sends its theta to its neighbour, takes
    the neighbour's (here come before its own end), and only then says done; its theta
    is the weighted sum of the two, in id order, and the consensus step is one round."""
    from agreeswarm.rules.gaps import rates
    from agreeswarm.module_node.learner import Learner
    n, bus, phases, cfg = node(tmp_path, condition="average-theta", episodes=1,
                               theta_weights=weights)
    theirs = np.random.default_rng(1).random((256, 9))
    respond, mine, world = _average_theta_world(cfg, theirs)
    bus.respond = respond
    bus.inbox += world.start()
    n.run()
    lr = Learner(cfg, 0)  # module 0's update, made again
    alpha, beta = rates(cfg, 0)
    assert [m.a for m in bus.messages("act", src=0)] == [lr.choose(t, beta)
                                                         for t in range(cfg.steps)]
    lr.update(3.0, alpha, beta)
    sent = mine[0]  # and again, as the answer to module 1's copy after the done
    assert len(mine) == 2 and mine[1] == sent and sent.degree == 1 and sent.e == 0
    assert np.array_equal(np.frombuffer(sent.theta, "<f8").reshape(256, 9), lr.theta)
    w1 = 1.0 / (1.0 + 2) if weights == "metropolis" else 1.0 / 2
    w0 = 1.0 - w1 if weights == "metropolis" else 1.0 / 2
    (policy,) = bus.messages("theta", src=0)
    assert np.array_equal(np.frombuffer(policy.theta, "<f8").reshape(256, 9),
                          w0 * lr.theta + w1 * theirs)
    kinds = bus.kinds()
    assert kinds.index("consensus") < kinds.index("done")
    (done,) = bus.messages("done", src=0)
    assert done.R == 3.0 and done.rounds == 1
    assert (Phase.AVERAGING, 0, cfg.steps - 1) in phases
    assert n.tally.total == 0


def test_a_theta_lost_goes_again_and_a_neighbours_copy_is_answered(tmp_path):
    """Module 1's theta does not come: module 0's goes again until it does. After module
    0's done, module 1's copy (it has not heard module 0) is answered with module 0's,
    again."""
    quick = replace(RELIABLE, initial=0.05, floor=0.05, cap=0.2)
    n, bus, phases, cfg = node(tmp_path, condition="average-theta", episodes=1,
                               delivery=quick)
    respond, mine, world = _average_theta_world(cfg, np.zeros((256, 9)), lose_first=True)
    bus.respond = respond
    bus.inbox += world.start()
    n.run()
    assert len(mine) == 3 and len({m.theta for m in mine}) == 1
    assert n.tally.resent == {"consensus": 2} and n.tally.duplicates == {"consensus": 1}
    assert len(bus.messages("done", src=0)) == 1 and phases[-1][0] is Phase.DONE


def test_my_done_waits_as_long_as_the_world_took_to_go_on():
    """The done timer learns the round trip of each episode's done (until the world goes
    on): after a wait of 0.2 s its RTO covers 0.2 s, where its first guess (a datagram's
    50 ms) would send the done again within the world's wait."""
    from agreeswarm.bus.resend import DATAGRAM
    from agreeswarm.module_node.outbox import Answers

    class Out:
        class bus:
            @staticmethod
            def timer(kind):
                return DATAGRAM.timer()
        sent: list = []

        def send(self, kind, **fields):
            self.sent.append(kind)
            return ("key", b"")

    answers = Answers(Out())
    assert answers.until_heard.rto == DATAGRAM.initial
    answers.send("done", 0, e=0)
    time.sleep(0.2)
    answers.heard()
    assert answers.until_heard.srtt >= 0.2 and answers.until_heard.rto >= 0.2
    assert answers.until_heard.timers == {}  # nothing armed once heard
