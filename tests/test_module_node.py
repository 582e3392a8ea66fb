"""A module node driven through a scripted bus, with no Zenoh: going back to the end.

When the world loses a module after the last episode, before it has every policy, it
sends everyone back to the end of the run: hello(e = E, a new generation). A module
then has no episode to wait for. It says ready, sends its policy again, and answers
the ping of a module that joins after it stopped pinging."""
import time

import numpy as np

from agreeswarm.bus import Item, Keys, decode, encode
from agreeswarm.config import RunConfig
from agreeswarm.module_node.node import ModuleNode
from agreeswarm.module_node.state import ModuleStates

E, RUN = 3, "0123456789abcdef"


class ScriptedBus:
    """Hands out what the test queued, records what the node sends."""

    def __init__(self, keys: Keys, cfg: RunConfig):
        self.keys, self.cfg = keys, cfg
        self.inbox: list[Item] = []
        self.sent: list[tuple[str, bytes]] = []

    def query(self, key, timeout):
        return [encode("config", RUN, config=self.cfg.to_dict(), deadline=5.0, timeout=3.0,
                       checkpoint_every=0)]

    def watch(self, key):
        pass

    subscribe = token = watch

    def put(self, key, payload):
        self.sent.append((key, payload))

    def next(self, timeout):
        if self.inbox:
            return self.inbox.pop(0)
        time.sleep(min(max(timeout or 0.0, 0.0), 0.01))
        return None


def test_a_module_sent_back_to_the_end_of_the_run_sends_its_policy_again(tmp_path):
    cfg = RunConfig(modules=3, shape=(3, 1), steps=4, episodes=E).resolved()
    keys = Keys("unit")
    bus = ScriptedBus(keys, cfg)
    states = ModuleStates(tmp_path / "m0", 0)
    theta = np.full((256, 9), 0.5)
    rng = np.random.default_rng(0)
    states.save(E, RUN, cfg.to_dict(), theta, rng.bit_generator.state, 0)
    node = ModuleNode(bus, 0, timeout=3.0, states=states)
    g = 1
    bus.inbox = [Item(keys.hello, encode("hello", RUN, e=E, g=g)),
                 Item(keys.ping(1), encode("ping", RUN, src=1, g=g)),
                 Item(keys.ping(2), encode("ping", RUN, src=2, g=g))]
    # the world says goodbye once it has the policy; module 2 pings again meanwhile
    real_put = bus.put

    def put(key, payload):
        real_put(key, payload)
        if key == keys.to_world("theta", 0):
            bus.inbox += [Item(keys.ping(2), encode("ping", RUN, src=2, g=g)),
                          Item(keys.bye, encode("bye", RUN))]
    bus.put = put
    t0 = time.monotonic()
    node.run()
    assert time.monotonic() - t0 < 3.0  # not a timeout: it finished
    kinds = [k for k, _ in bus.sent]
    ready = [decode("ready", p) for k, p in bus.sent if k == keys.to_world("ready", 0)]
    policies = [decode("theta", p) for k, p in bus.sent if k == keys.to_world("theta", 0)]
    pings = [decode("ping", p) for k, p in bus.sent if k == keys.ping(0)]
    assert [(m["e"], m["g"]) for m in ready] == [(E, g)], kinds
    assert len(policies) == 1 and policies[0]["g"] == g
    assert np.array_equal(np.frombuffer(policies[0]["theta"], "<f8").reshape(256, 9), theta)
    assert len(pings) == 2  # one while joining, one for module 2 after it
