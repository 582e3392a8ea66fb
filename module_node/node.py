"""A module node: one robot module as its own process, talking over Zenoh.

It knows its id, an endpoint and its state folder. It learns the run's settings
from the world server's queryable, holds its own theta and random stream
(``learner.py``), and each episode: receives its observation, answers with an
action, hears what its move did, runs its condition's exchange with its neighbours,
and updates. How an agreement proceeds is ``agreeswarm/exchange.py``; the wire is
``agreeswarm/bus.py``; this file only sequences messages.

At the start of every episode it saves its state (``state.py``). The world says
which episode to be ready for (``hello``: episode e, generation g): at the start of
the run, after a resume, whenever a module died and came back, and when an episode
stalled (a message lost). Then every module goes back to its state at the start of
e, checks that it hears every other module, and says ready; the episode runs again,
exactly as before. Messages of an earlier generation are late and dropped.

Messages are filed by the handlers below. An agreement message for the exchange
under way goes to it; one for the exchange after it (a neighbour can be one ahead)
waits until that exchange starts; anything else is dropped, counted and logged.
"""
from __future__ import annotations

import os
import time
from pathlib import Path

from agreeswarm.agreement import LINK_PAIRS
from agreeswarm.bus import (BadMessage, Bus, Keys, collided, decode, encode, peer_listen,
                            session_config, use_lean_runtime)
from agreeswarm.conditions import condition
from agreeswarm.config import ConfigError, RunConfig
from agreeswarm.endpoint import Endpoint, EndpointError, open_session
from agreeswarm.exchange import Flood, Refused, Rounds, Values
from agreeswarm.gaps import rates
from agreeswarm.schemes import scheme

from .learner import Learner, central, warm_up
from .state import ModuleStates, StateError

PING_EVERY, PING_MAX = 0.1, 1.0  # seconds between pings while the swarm assembles
WIRE_KIND = {"rounds": "agree", "flood": "relay"}  # the message kind of each scheme family
# the kinds this node has code for (_update_inputs, _agree); see config.check_dispatch
HANDLES = {"reward": ("own", "mean", "running", "agreed"),
           "counts": ("own", "agreed", "central"), "family": tuple(WIRE_KIND)}


class NodeError(EndpointError):
    """The module cannot go on; the message says why."""


class Stopped(NodeError):
    """The world server stopped the run: nothing to start again for."""


EXIT_STOPPED = 3  # the exit code of a module whose world stopped the run


class Rewind(Exception):
    """The world asks everyone back to the start of episode ``e``, generation ``g``."""

    def __init__(self, e: int, g: int):
        self.e, self.g = e, g


class ModuleNode(Endpoint):
    HANDLERS = {"obs": "_on_obs", "end": "_on_end", "agree": "_on_agree", "relay": "_on_relay",
                "counts": "_on_counts", "ping": "_on_ping", "hello": "_on_hello",
                "abort": "_on_abort", "bye": "_on_bye"}
    ACCEPTS = ("*",)
    Error = NodeError

    def __init__(self, bus: Bus, i: int, timeout: float, states: ModuleStates,
                 cause: str = ""):
        super().__init__(bus, f"module {i}", timeout)
        self.i, self.states, self.cause = i, states, cause
        self.cfg: RunConfig | None = None
        self.e, self.g = 0, -1
        self.world_seen = False
        self.world_gone: float | None = None  # when the world's token vanished
        self.asked: tuple[int, int] | None = None  # the world's last hello (e, g)
        self.pings: dict[int, set[int]] = {}  # generation -> modules heard
        self.bye = False
        self.finishing = False
        self._reset_buffers()

    def _reset_buffers(self) -> None:
        self.want_obs = (self.e, 0)
        self.obs_buf: dict = {}
        self.end_buf: dict = {}
        self.counts_buf: dict = {}
        self.exchange = None  # (key, the exchange under way)
        self.next_x = None  # key of the exchange under way or next: (e, stage, t)
        self.early: dict = {}  # key -> [(src, message)] for the exchange after it

    @property
    def address(self) -> str:
        return str(self.i)

    # --- the run ------------------------------------------------------------------------

    def run(self) -> None:
        warm_up()
        self._fetch_config()
        k = self.keys
        self.bus.watch(k.alive_world)
        self.bus.subscribe(k.module_inbox(self.i))
        self.bus.token(k.alive_module(self.i))
        while True:
            try:
                self._join()
                while self.e < self.cfg.episodes:
                    self._episode(self.e)
                    self.e += 1
                self._finish()
                return
            except Rewind as r:
                self.log.info(f"module {self.i}: back to episode {r.e} (generation {r.g})")

    def _fetch_config(self) -> None:
        limit = time.monotonic() + self.timeout
        while True:
            replies = self.bus.query(self.keys.config, timeout=1.0)
            if replies:
                break
            if time.monotonic() >= limit:
                raise NodeError(f"module {self.i}: no world server answered on "
                                f"{self.keys.config} within {self.timeout:g} s")
            time.sleep(0.2)
        try:
            msg = decode("config", replies[0])
            cfg = RunConfig.from_dict(msg["config"], "the world's config").resolved()
        except (BadMessage, ConfigError, TypeError) as e:
            raise NodeError(f"module {self.i}: the world's config is unusable: {e}") from None
        if not 0 <= self.i < cfg.modules:
            raise NodeError(f"module id {self.i} is not in this run of {cfg.modules} modules "
                            f"(ids 0..{cfg.modules - 1})")
        self.run_id, self.cfg, self.n = msg["run"], cfg, cfg.modules
        self.timeout = max(self.timeout, float(msg["timeout"]))
        self.every = msg["checkpoint_every"]
        try:
            self.states.check(self.run_id, cfg.to_dict())
        except StateError as e:
            raise NodeError(str(e)) from None
        self.cond, self.scheme = condition(cfg.condition), scheme(cfg.agreement)
        self.learner = Learner(cfg, self.i)
        self.k_act = self.keys.to_world("act", self.i)

    def _join(self) -> None:
        """Wait for the world's hello; go back to my state at the start of its episode;
        ping every other module until all have reached me; say ready. The episode's
        first observation (of this generation) starts it. Back at the end of the run
        (e = E, the world lost a module before it had every policy), saying ready is
        all: what is left is to send my policy again."""
        self.wait(lambda: self.asked is not None and self.asked[1] > self.g,
                  "the world's hello")
        self.e, self.g = self.asked
        self.finishing = False
        self._restore(self.e)
        self._reset_buffers()
        self.next_x = self._first_exchange(self.e)
        others = set(range(self.n)) - {self.i}
        limit = time.monotonic() + self.timeout
        next_ping, last_ping, every, heard_before = 0.0, -1.0, PING_EVERY, 0
        while (self.e, 0) not in self.obs_buf:
            now = time.monotonic()
            heard = self.pings.get(self.g, set())
            if now >= limit:
                raise NodeError(f"module {self.i}: episode {self.e} did not start within "
                                f"{self.timeout:g} s (no ping from modules "
                                f"{sorted(others - heard)})")
            if len(heard) > heard_before:  # a newcomer: let it hear me soon
                heard_before = len(heard)
                next_ping = min(next_ping, max(now, last_ping + PING_EVERY / 2))
            if now >= next_ping:
                self.put(self.keys.ping(self.i), "ping", src=self.i, g=self.g)
                if heard >= others:
                    self.put(self.keys.to_world("ready", self.i), "ready", src=self.i, e=self.e,
                             g=self.g, cause=self.cause)
                    if self.e == self.cfg.episodes:
                        break
                # pings back off: N modules pinging N - 1 others, often, cost N squared
                last_ping, next_ping, every = now, now + every, min(every * 1.5, PING_MAX)
            item = self.bus.next(min(next_ping, limit) - time.monotonic())
            if item is not None:
                self.handle(item)
        self.pings = {g: p for g, p in self.pings.items() if g > self.g}

    def _restore(self, e: int) -> None:
        if e == 0 and not self.states.episodes():
            self.learner = Learner(self.cfg, self.i)  # a fresh run
            self._save(0)
            return
        try:
            theta, rng = self.states.load(e)
        except StateError as err:
            raise NodeError(str(err)) from None
        self.learner.restore(theta, rng)

    def _save(self, e: int) -> None:
        """What episode e needs to run again, saved before the world can start it (after
        the last episode: the final policy, to send again if I must)."""
        self.states.save(e, self.run_id, self.cfg.to_dict(), self.learner.theta,
                         self.learner.rng.bit_generator.state, self.every)

    def _episode(self, e: int) -> None:
        cfg, learner, cond = self.cfg, self.learner, self.cond
        T = cfg.steps
        alpha, beta = rates(cfg, e)
        learner.clear()
        running = 0.0  # agree-reward-step's estimate
        for t in range(T):
            m = self._take_obs(e, t)
            if t > 0:
                running = self._outcome(m, running)
            a = learner.choose(m["o"], beta)
            self.put(self.k_act, "act", src=self.i, e=e, g=self.g, t=t, a=a)
            if t > 0 and cond.step_exchanges:
                running = self._agree("step", t - 1, Values.reward(running), m["links"])[0].R
        self.wait(lambda: e in self.end_buf, f"the end of episode {e}", self.patience)
        m = self.end_buf.pop(e)
        running = self._outcome(m, running)
        if cond.step_exchanges:
            running = self._agree("step", T - 1, Values.reward(running), m["links"])[0].R
        used, C, N_o, rounds = self._update_inputs(m, running)
        learner.update(used, alpha, beta, C, N_o)
        self._save(e + 1)
        self.put(self.keys.to_world("done", self.i), "done", src=self.i, e=e, g=self.g,
                 R=float(used), rounds=rounds)
        self.counts_buf.clear()

    def _update_inputs(self, m: dict, running: float):
        """(R, C, N_o, rounds) for the update, as the condition's record says."""
        cond, T = self.cond, self.cfg.steps
        rounds = cond.step_exchanges * T
        agreed = None
        if cond.agrees_at_end:
            agreed, r = self._agree("end", T, self.learner.values(m["R"],
                                                                  cond.counts == "agreed"),
                                    m["links"])
            rounds += r
        if cond.reward == "own":
            R = m["R"]
        elif cond.reward == "mean":
            if m["mean"] is None:
                raise NodeError(f"module {self.i}: the world sent no mean reward for "
                                f"{cond.name}")
            R = m["mean"]
        elif cond.reward == "running":
            R = running
        else:  # agreed
            R = agreed.R
        C = N_o = None
        if cond.counts == "agreed":
            C, N_o = agreed.dense()
        elif cond.counts == "central":
            C, N_o = self._central(self.learner.values(m["R"], True))
        return R, C, N_o, rounds

    def _finish(self) -> None:
        self.finishing = True  # my policy is on its way: the world may now go
        self._send_policy()
        self.wait(lambda: self.bye or not self.world_seen, "the world's goodbye")

    def _send_policy(self) -> None:
        self.put(self.keys.to_world("theta", self.i), "theta", src=self.i, g=self.g,
                 theta=self.learner.theta.astype("<f8").tobytes(), bad=dict(self.bad.counts))

    # --- pieces of an episode ----------------------------------------------------------

    def _take_obs(self, e: int, t: int) -> dict:
        self.wait(lambda: (e, t) in self.obs_buf, f"the observation of episode {e} step {t}",
                  self.patience)
        self.want_obs = (e, t + 1) if t + 1 < self.cfg.steps else (e + 1, 0)
        return self.obs_buf.pop((e, t))

    def _outcome(self, m: dict, r: float) -> float:
        """What the world did with my last action: forget it if it was never taken,
        and add my displacement to the running reward."""
        if m["missed"]:
            self.learner.uncount_last()
        return r + m["dx"]

    def _agree(self, stage: str, t: int, v: Values, links: list[int]) -> tuple[Values, int]:
        """One exchange with my links, run by the scheme's protocol: (my values after it,
        the rounds it took)."""
        sch, cfg = self.scheme, self.cfg
        key = (self.e, stage, t)
        if sch.family == "rounds":
            ex = Rounds(self.i, v, links, sch.links == LINK_PAIRS, n_modules=self.n,
                        tol=cfg.agree_tol, max_rounds=cfg.agree_max_rounds,
                        fixed=self.cond.step_exchanges if stage == "step" else 0)
        else:
            ex = Flood(self.i, v, links, n_modules=self.n, unit=sch.unit_weights)
        kind = WIRE_KIND[sch.family]
        self.exchange = (key, ex)
        for src, m in self.early.pop(key, []):  # filed before this exchange began
            try:
                ex.accept(src, m)
            except Refused as e:
                self.bad.bad(self._key(kind, self.i, src), str(e))
        extra = {"stage": stage, "t": t} if kind == "agree" else {}
        while not ex.done:
            sent = {}
            for dst, fields in ex.outgoing():
                payload = sent.get(id(fields))  # the same message to every neighbour
                if payload is None:
                    payload = sent[id(fields)] = encode(kind, self.run_id, src=self.i,
                                                        e=self.e, g=self.g, **extra, **fields)
                self.bus.put(self._key(kind, dst, self.i), payload)
            self.wait(lambda: ex.ready() or ex.done,
                      f"round {ex.round} ({stage} {t}) from modules {ex.partners()}",
                      self.patience)
            ex.advance()
        self.exchange = None
        self.next_x = self._after(key)
        return ex.result()

    def _key(self, kind: str, dst: int, src: int) -> str:
        return self.keys.agree(dst, src) if kind == "agree" else self.keys.relay(dst, src)

    def _first_exchange(self, e: int):
        if self.cond.step_exchanges:
            return (e, "step", 0)
        return (e, "end", self.cfg.steps) if self.cond.agrees_at_end else None

    def _after(self, key):
        """The exchange that follows ``key`` (a neighbour may already be in it)."""
        e, stage, t = key
        T = self.cfg.steps
        if stage == "step" and t + 1 < T:
            return (e, "step", t + 1)
        if stage == "step" and self.cond.agrees_at_end:
            return (e, "end", T)
        return self._first_exchange(e + 1)

    def _central(self, own: Values):
        rows, vals = own.wire()
        self.put(self.keys.counts(self.i), "counts", src=self.i, e=self.e, g=self.g, rows=rows,
                 vals=vals)
        others = set(range(self.n)) - {self.i}
        self.wait(lambda: others <= set(self.counts_buf), timeout=self.patience,
                  fail=lambda: f"module {self.i}: waited {self.patience:g} s for the counts of "
                               f"modules {sorted(others - set(self.counts_buf))}")
        parts = [own if j == self.i else self.counts_buf[j] for j in range(self.n)]
        return central(parts, self.cfg.central_form == "sum")

    # --- the bus ------------------------------------------------------------------------

    @property
    def patience(self) -> float:
        """How long I wait for a message during an episode. The world, which hears every
        module, gives up on a stalled episode first, after its --timeout, and runs it
        again (a lost message, a module that hung); I give up only after twice that."""
        return 2 * self.timeout

    def wait(self, ready, what: str = "", timeout: float | None = None, fail=None) -> None:
        """As Endpoint.wait; while the world is away, wait for it to come back instead."""
        def ready_or_world_gone():
            return ready() or self.world_gone is not None
        while True:
            super().wait(ready_or_world_gone, what, timeout, fail)
            if self.world_gone is None or ready():
                return
            super().wait(lambda: self.world_gone is None, timeout=self.timeout,
                         fail=lambda: f"module {self.i}: the world server left the swarm and "
                                      f"did not come back within {self.timeout:g} s")

    def on_alive(self, key: str, alive: bool) -> None:
        if key != self.keys.alive_world:
            return
        if alive:
            self.world_seen, self.world_gone = True, None
        elif self.world_seen:
            self.world_seen = False
            if not self.finishing:
                self.log.warning(f"module {self.i}: the world server left; waiting "
                                 f"{self.timeout:g} s for it to come back")
                self.world_gone = time.monotonic()

    def _current(self, m, what: str) -> bool:
        """Is this message of the generation under way? An older one is late (dropped
        and counted as such); a newer one cannot be (the world starts none before all
        are ready)."""
        if m["g"] < self.g:
            self.bad.late += 1
            return False
        if m["g"] > self.g:
            raise BadMessage(f"{what} of generation {m['g']} during generation {self.g}")
        return True

    # each _on_<kind> files a checked message, or raises BadMessage with the reason

    def _on_obs(self, m, src):
        if not self._current(m, "an observation"):
            return
        key = (m["e"], m["t"])
        e, t = self.want_obs
        nxt = (e, t + 1) if t + 1 < self.cfg.steps else (e + 1, 0)
        if key not in (self.want_obs, nxt):
            raise BadMessage(f"step {key} is neither the current {self.want_obs} nor the next")
        if key in self.obs_buf:
            raise BadMessage(f"a second observation for step {key}")
        self.obs_buf[key] = m

    def _on_end(self, m, src):
        if not self._current(m, "an episode's end"):
            return
        if m["e"] != self.e:
            raise BadMessage(f"end of episode {m['e']} during episode {self.e}")
        if m["e"] in self.end_buf:
            raise BadMessage("a second end of episode")
        self.end_buf[m["e"]] = m

    def _on_agree(self, m, src):
        if self._current(m, "an agreement message"):
            self._file((m["e"], m["stage"], m["t"]), src, m, "agree")

    def _on_relay(self, m, src):
        if self._current(m, "a relay"):
            self._file((m["e"], "end", self.cfg.steps), src, m, "relay")

    def _file(self, key, src, m, kind):
        """Hand a message to the exchange under way, or keep it for the next one."""
        if kind != WIRE_KIND[self.scheme.family]:
            raise BadMessage(f"{kind} messages are not used by {self.scheme.name}")
        if self.exchange is not None and self.exchange[0] == key:
            self.exchange[1].accept(src, m)
            return
        ahead = self.next_x if self.exchange is None else self._after(self.exchange[0])
        if key != ahead or self.next_x is None:
            raise BadMessage(f"an exchange {key} that is neither the one under way nor the "
                             f"next ({self.next_x})")
        queued = self.early.setdefault(key, [])
        if any(s == src and q == m for s, q in queued):
            raise BadMessage("a second message for the same exchange")
        if len(queued) >= 8 * 8:  # no neighbour sends more than a round ahead
            raise BadMessage(f"too many early messages for the exchange {key}")
        queued.append((src, m))

    def _on_counts(self, m, src):
        if src == self.i or not self._current(m, "counts"):
            return  # my own broadcast, come back to me; or a late one
        if self.cond.counts != "central" or m["e"] != self.e:
            raise BadMessage(f"counts of episode {m['e']} are not expected now")
        if src in self.counts_buf:
            raise BadMessage("a second set of counts")
        self.counts_buf[src] = Values.from_wire(0.0, m["rows"], m["vals"], True)

    def _on_hello(self, m, src):
        newest = max(self.g, self.asked[1] if self.asked else -1)
        if m["g"] < newest:
            self.bad.late += 1
            return
        self.asked = (m["e"], m["g"])
        if m["g"] > self.g >= 0:  # the world goes back while I am in a generation
            raise Rewind(m["e"], m["g"])

    def _on_ping(self, m, src):
        heard = self.pings.setdefault(m["g"], set())
        if self.finishing and m["g"] == self.g and src not in heard:
            # back at the end, I ping no more: a module that joins late must hear me too
            self.put(self.keys.ping(self.i), "ping", src=self.i, g=self.g)
        heard.add(src)

    def _on_abort(self, m, src):
        if self.cfg is not None and not self.finishing:  # my policy, for the outputs
            self._send_policy()
        raise Stopped(f"module {self.i}: the world server stopped the run: {m['reason']}")

    def _on_bye(self, m, src):
        self.bye = True


def run_module(i: int, connect: str, name: str, mode: str, timeout: float, state: str,
               cause: str = "", credentials: str | None = None,
               user_config: str | None = None) -> int:
    """Open a session to ``connect`` and run module ``i`` of swarm ``name``; exit code.
    With ``credentials`` (module i's, a closed swarm) it joins as a client of the router."""
    import logging

    from agreeswarm import security
    log = logging.getLogger("agreeswarm")
    auth = None
    if credentials:
        try:
            auth = security.load(credentials, security.role_of_module(i))
        except security.SecurityError as e:
            log.error(f"swarm module: module {i}: {e}")
            return 1
        mode = "client"  # through the router, which enforces the access list
    listen = peer_listen(connect) if mode == "peer" else []
    clash: list[str] = []
    use_lean_runtime()
    try:  # who I am now, for whoever looks after this module
        Path(state).mkdir(parents=True, exist_ok=True)
        (Path(state) / "pid").write_text(f"{os.getpid()}\n")
    except OSError as e:
        log.error(f"swarm module: module {i}: cannot use its state folder {state}: {e.strerror}")
        return 1
    try:  # the router or world may come up after the module
        conf = session_config(mode, connect=[connect], listen=listen, security=auth,
                              user_config=user_config, collisions=clash)
        session = open_session(conf, f"reach {connect} within {timeout:g} s", retry_for=timeout,
                               connect=connect if auth else None, who=f"module {i}")
    except (EndpointError, ValueError) as e:
        who = "" if str(e).startswith(f"module {i}:") else f"module {i}: "
        log.error(f"swarm module: {who}{e}")
        return 1
    for key in clash:
        log.warning(f"swarm module: module {i}: {collided(key)}")
    with session:
        b = Bus(session, Keys(name))
        try:
            ModuleNode(b, i, timeout, ModuleStates(state, i), cause).run()
            return 0
        except Stopped as e:
            log.error(f"swarm module: {e}")
            return EXIT_STOPPED
        except NodeError as e:
            log.error(f"swarm module: {e}")
            return 1
        except KeyboardInterrupt:
            return 130
        finally:
            b.close()
