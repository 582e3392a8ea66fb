"""The world server's phase machine, driven through a scripted bus with no Zenoh: modules
that answer at once, and the faults a swarm meets (a module lost mid-episode or after
the last one, an episode that stalls, a policy sent too early)."""
import json
from dataclasses import replace

import pytest

from agreeswarm.bus import Keys, decode
from agreeswarm.files.run_files import Files
from agreeswarm.rules.config import RunConfig
from agreeswarm.swarm.swarm_settings import defaults
from agreeswarm.world_server.server import Phase, WorldError, WorldServer
from agreeswarm.bus.resend import RELIABLE
from scripted import PATIENT, ScriptedBus, alive, item

N, E, T = 3, 2, 3
THETA = bytes(8 * 256 * 9)
BOOKS = {"bad": {}, "late": 0, "resent": {}, "duplicates": {}, "slowest_ms": 0.0}


class Modules:
    """N modules that answer the world at once: ready to the first hello of each
    generation, an action to each observation, done to each end, their policy after the
    last done, and they leave on bye. ``skip`` lists (kind, module, episode) they leave unanswered
    (("theta", module, generation) for a policy); ``extra(kind, m, i)`` may add more."""

    def __init__(self, keys, skip=(), extra=None):
        self.keys, self.skip, self.extra = keys, set(skip), extra
        self.hellos = set()

    def __call__(self, key, payload):
        kind, dst, _ = self.keys.parse(key)
        if dst is None:  # for watchers, not modules
            return []
        m = decode(kind, payload)
        run, out = m.run, []
        targets = range(N) if dst == "*" else [int(dst)]
        for i in targets:
            if (kind, i, getattr(m, "e", None)) in self.skip:
                continue
            if kind == "hello" and (m.g, i) not in self.hellos:
                self.hellos.add((m.g, i))
                out.append(item(self.keys, "ready", src=i, run=run, e=m.e, g=m.g,
                                cause="", heard=[j for j in range(N) if j != i]))
            elif kind == "obs":
                out.append(item(self.keys, "act", src=i, run=run, e=m.e, g=m.g, t=m.t,
                                a=0))
            elif kind == "end":
                out.append(item(self.keys, "done", src=i, run=run, e=m.e, g=m.g,
                                R=m.R, rounds=0))
                if m.e == E - 1 and ("theta", i, m.g) not in self.skip:
                    out.append(item(self.keys, "theta", src=i, run=run, g=m.g, theta=THETA,
                                    books=BOOKS))
            elif kind == "bye":
                out.append(alive(self.keys, i, False))  # they leave, so the world may too
            elif kind == "abort":  # their policy, for the outputs; then they leave
                out += [item(self.keys, "theta", src=i, run=run, g=0, theta=THETA, books=BOOKS),
                        alive(self.keys, i, False)]
            if self.extra:
                out += self.extra(kind, m, i) or []
        return out


def world(tmp_path, modules=None, timeout=30.0, delivery=PATIENT, rejoin_timeout=5.0, **cfg):
    keys = Keys("unit")
    bus = ScriptedBus(keys, respond=modules or Modules(keys), delivery=delivery)
    bus.inbox = [alive(keys, i) for i in range(N)]
    c = RunConfig(**{**dict(modules=N, shape=(3, 1), steps=T, episodes=E, condition="dgaps"),
                     **cfg})
    w = WorldServer(bus, c, Files(tmp_path, quiet=True),
                    defaults("world", timeout=timeout, rejoin_timeout=rejoin_timeout))
    phases = []
    to = w.to

    def record(phase, **where):
        to(phase, **where)
        phases.append((phase, w.where.e, w.where.t))
    w.to = record
    return w, bus, phases


def test_a_run_goes_through_every_phase_in_order(tmp_path):
    w, bus, phases = world(tmp_path)
    summary = w.run()
    assert summary["status"] == "complete" and summary["episodes"] == E
    want = []
    for e in range(E):
        want += [(Phase.STEP, e, t) for t in range(T)] + [(Phase.ENDING, e, T - 1)]
    want += [(Phase.POLICIES, E, T - 1), (Phase.DONE, E, T - 1), (Phase.LINGERING, E, T - 1),
             (Phase.DONE, E, T - 1)]
    assert phases == want, phases
    assert len(bus.messages("obs", dst=0)) == E * T and len(bus.messages("end", dst=2)) == E
    assert summary["bad_messages"]["total"] == 0 and summary["missed_actions"] == 0


def test_a_policy_before_the_end_of_the_run_is_refused(tmp_path):
    keys = Keys("unit")

    def early(kind, m, i):
        if kind == "end" and m.e == 0 and i == 1:
            return [item(keys, "theta", src=1, run=m.run, g=0, theta=THETA, books=BOOKS)]
    w, bus, _ = world(tmp_path, Modules(keys, extra=early))
    summary = w.run()
    assert summary["status"] == "complete"
    assert summary["bad_messages"]["world"] == {
        "a policy before the end of the run, or a second one": 1}


def test_a_module_lost_after_the_last_episode_sends_everyone_back_to_the_end(tmp_path):
    """Module 2 dies after its last done, before its policy: everyone goes back to the end
    of the run (hello e = E, generation 1) and sends its policy again; a copy of the
    generation before is late, not taken."""
    keys = Keys("unit")
    answered = set()

    def lost(kind, m, i):
        if kind == "end" and m.e == E - 1 and m.g == 0 and i == 2:
            return [alive(keys, 2, False), alive(keys, 2, True)]
        if kind == "hello" and m.g == 1 and i not in answered:
            answered.add(i)
            stale = [item(keys, "theta", src=0, run=m.run, g=0, theta=THETA, books=BOOKS)]
            return (stale if i == 0 else []) + [
                item(keys, "theta", src=i, run=m.run, g=1, theta=THETA, books=BOOKS)]
    modules = Modules(keys, skip=[("theta", 2, 0)], extra=lost)
    w, bus, phases = world(tmp_path, modules)
    summary = w.run()
    assert summary["status"] == "complete"
    assert [(r["module"], r["episode"], r["generation"]) for r in summary["restarts"]] == \
        [(2, E, 1)]
    hellos = bus.messages("hello")
    assert {(h.e, h.g) for h in hellos} == {(0, 0), (E, 1)}
    assert summary["late_messages"] >= 1 and set(w.thetas) == {0, 1, 2}
    assert all(t.g == 1 for t in w.thetas.values())


def test_a_module_lost_mid_episode_makes_the_episode_run_again(tmp_path):
    keys = Keys("unit")

    def lost(kind, m, i):
        if kind == "obs" and (m.e, m.t, m.g) == (1, 1, 0) and i == 1:
            return [alive(keys, 1, False), alive(keys, 1, True)]
    w, bus, phases = world(tmp_path, Modules(keys, extra=lost))
    summary = w.run()
    assert summary["status"] == "complete" and summary["episodes"] == E
    assert [(r["module"], r["episode"], r["generation"]) for r in summary["restarts"]] == \
        [(1, 1, 1)]
    assert (Phase.ASSEMBLING, 1, 1) in phases
    again = [m for m in bus.messages("obs", dst=0) if m.e == 1]
    assert [(m.t, m.g) for m in again] == [(0, 0), (1, 0), (0, 1), (1, 1), (2, 1)]


def test_modules_cut_off_are_named_whether_their_tokens_went_or_not(tmp_path):
    """Behind a cut link Zenoh drops one session after another: module 2's token has gone,
    module 1's is still there but its ready never comes. Module 0 is back and says
    ready. The run fails naming 1 and 2, and not 0."""
    keys = Keys("unit")

    def cut(kind, m, i):
        if kind == "obs" and (m.e, m.t, m.g) == (1, 1, 0) and i == 2:
            return [alive(keys, 2, False)]
    modules = Modules(keys, skip=[("hello", 1, 1), ("hello", 2, 1)], extra=cut)
    w, bus, _ = world(tmp_path, modules, rejoin_timeout=0.3)
    with pytest.raises(WorldError) as failed:
        w.run()
    assert str(failed.value) == ("modules 1, 2 did not come back within 0.3 s (their tokens "
                                 "went: module 2; silent: module 1)")


def test_a_stalled_episode_runs_again_and_ends_the_run_after_three(tmp_path):
    keys = Keys("unit")
    w, bus, phases = world(tmp_path, Modules(keys, skip=[("end", 2, 0)]), timeout=0.2)
    with pytest.raises(WorldError, match=r"module 2 did not finish episode 0 within 0.2 s "
                                         r"\(3 times\)"):
        w.run()
    assert [r["generation"] for r in w.books.replays] == [1, 2, 3]
    s = json.loads((tmp_path / "summary.json").read_text())  # written as the run fails
    assert s["status"].startswith("failed: module 2 did not finish episode 0")
    assert len(s["replays"]) == 3


def test_copies_and_unexpected_actions_are_told_apart(tmp_path):
    """A copy of an action taken already is a duplicate, dropped and counted apart; one
    for a step that is not under way, or another action for the same step, is refused."""
    keys = Keys("unit")

    def odd(kind, m, i):
        if kind == "obs" and i == 0 and (m.e, m.t) == (0, 1):
            run = m.run
            return [item(keys, "act", src=0, run=run, e=0, g=0, t=0, a=0),  # a copy
                    item(keys, "act", src=0, run=run, e=0, g=0, t=2, a=1),  # not yet
                    item(keys, "act", src=0, run=run, e=0, g=0, t=1, a=0),  # step 1's
                    item(keys, "act", src=0, run=run, e=0, g=0, t=1, a=0),  # its copy
                    item(keys, "act", src=0, run=run, e=0, g=0, t=1, a=5)]  # another
    w, bus, _ = world(tmp_path, Modules(keys, extra=odd))
    summary = w.run()
    assert summary["late_messages"] == 0
    assert summary["recovered"]["world"]["duplicates"] == {"act": 3}
    bad = summary["bad_messages"]["world"]
    assert bad == {"an action for episode 0 step 2 during episode 0 step 1": 1,
                   "a second action for episode 0 step 1": 1}, bad


def test_an_observation_whose_action_does_not_come_is_sent_again(tmp_path):
    """Module 1's action of step 1 is lost, once: the world sends the observation again
    when its timer fires, gets the action, and the run completes with nothing missed."""
    keys = Keys("unit")
    lost = []

    class Lossy(Modules):
        def __call__(self, key, payload):
            out = super().__call__(key, payload)
            kind, dst, _ = self.keys.parse(key)
            m = decode(kind, payload)
            if kind == "obs" and dst == "1" and (m.e, m.t) == (0, 1) and not lost:
                lost.append(1)
                return [x for x in out if not x.key.endswith("/act/1")]
            return out
    quick = replace(RELIABLE, initial=0.05, floor=0.01, cap=0.2)
    w, bus, _ = world(tmp_path, Lossy(keys), delivery=quick)
    summary = w.run()
    assert summary["status"] == "complete" and summary["missed_actions"] == 0
    obs = [m for m in bus.messages("obs", dst=1) if (m.e, m.t) == (0, 1)]
    assert len(obs) == 2  # the first, and the one sent again
    assert summary["recovered"]["world"]["resent"]["obs"] == 1
    assert 0.0 < summary["recovered"]["slowest_ms"] < 1000


def test_a_token_of_a_module_outside_the_run_changes_nothing(tmp_path):
    """An open swarm's token alive/module/99 (or 6, with N = 3) that comes and goes is not a
    module of this run: no restart is recorded, and no episode runs again."""
    keys = Keys("unit")

    def strangers(kind, m, i):
        if kind == "obs" and i == 0 and (m.e, m.t) == (0, 1):
            return [alive(keys, 99), alive(keys, 99, False), alive(keys, N),
                    alive(keys, N, False)]
    w, bus, phases = world(tmp_path, Modules(keys, extra=strangers))
    summary = w.run()
    assert summary["status"] == "complete"
    assert summary["restarts"] == [] and summary["replays"] == []
    assert Phase.ASSEMBLING not in [p for p, *_ in phases]


def test_the_world_sends_frames_and_episodes_only_while_someone_watches(tmp_path):
    """Unwatched, nothing of the watch/... kinds goes out. Watched, a frame after every
    step (the configuration trace.jsonl holds next) and each episode's row of curve.csv."""
    from agreeswarm.bus import frame_arrays
    from agreeswarm.files.outputs import read_curve, read_trace
    for d in ("unwatched", "watched"):
        (tmp_path / d).mkdir()
    w, bus, _ = world(tmp_path / "unwatched")
    w.run()
    assert not {"frame", "episode"} & set(bus.kinds())
    w, bus, _ = world(tmp_path / "watched")
    w.trace = True
    bus.watchers = True
    w.run()
    frames = bus.messages("frame")
    assert [(m.e, m.t) for m in frames] == [(e, t) for e in range(E)
                                                  for t in range(1, T + 1)]
    trace = read_trace(tmp_path / "watched" / "trace.jsonl")
    after = [r["positions"] for r in trace if r.get("end") or r["t"] > 0]
    assert [frame_arrays(m)[0].tolist() for m in frames] == after
    curve = read_curve(tmp_path / "watched" / "curve.csv")
    episodes = bus.messages("episode")
    assert [m.com for m in episodes] == curve["com_displacement"].tolist()
    assert [m.restarts for m in episodes] == [[0] * N] * E


@pytest.mark.parametrize("condition,links", [("average-theta", "neighbours"),
                                             ("agree-reward", "partners"), ("dgaps", "none")])
def test_an_end_carries_the_lattice_neighbours_for_the_consensus_step(condition, links):
    """average-theta's modules average with their lattice neighbours, whatever the scheme:
    with pairwise set, its end still names the neighbours, where an agreement's names
    the partners of each phase, and dgaps's nobody."""
    import numpy as np

    from agreeswarm.rules.conditions import condition as cond
    from agreeswarm.rules.lattice import Lattice
    from agreeswarm.rules.schemes import scheme
    from agreeswarm.world_server.episode import Episode
    cfg = RunConfig(modules=6, shape=(3, 2), steps=1, episodes=1, condition=condition,
                    agreement="pairwise").resolved()
    ep = Episode(cfg, cond(condition), scheme("pairwise"), np.array([np.arange(6)]), 0.1, 1.0)
    ep.observe()
    ep.step(0, np.zeros(6, np.int64))
    lat = Lattice(ep.lat.pos.copy())
    want = {"neighbours": [lat.neighbours(i) for i in range(6)],
            "partners": [lat.partners(i) for i in range(6)], "none": [[]] * 6}[links]
    assert ep.end()[2] == want


def test_an_observer_added_by_one_line_hears_every_step_and_every_episode(tmp_path,
                                                                          monkeypatch):
    """A new recorder is one file and one line in observers.MAKERS: this one, a test's,
    hears each step of each episode in order, each episode once, then close."""
    from agreeswarm.world_server import observers

    class Heard:
        def __init__(self):
            self.steps, self.episodes, self.closed = [], [], False

        def step(self, s):
            self.steps.append((s.e, s.t))

        def episode(self, d):
            self.episodes.append(d.e)
            assert len(d.local) == len(d.used) == len(d.module_rounds) == N

        def close(self):
            self.closed = True
    heard = Heard()
    monkeypatch.setattr(observers, "MAKERS", (*observers.MAKERS, lambda world: heard))
    w, bus, phases = world(tmp_path)
    assert w.run()["status"] == "complete"
    assert heard.steps == [(e, t) for e in range(E) for t in range(T)]
    assert heard.episodes == list(range(E)) and heard.closed
