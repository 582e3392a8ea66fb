"""A module node: one robot module as its own process, with its own theta and random
stream (``learner.py``). Each episode it receives its observation, answers with an
action, hears what its move did, runs its condition's exchange with its neighbours
(``neighbours.py``, ``agreeswarm/exchange.py``) and updates (``agreeswarm/inputs.py``).

A phase machine (``Phase``; docs/protocol.md draws it): the handlers file what arrives
(``inbox.py``), and ``transition`` makes every move:

- WAITING for the world's hello (episode e, generation g newer than mine).
- JOINING: back to my saved state at the start of e; ping every other module until
  all have reached me, saying ready with each ping; obs(e, 0) starts ACTING (at the
  end of the run, e = E, ready is all: I send my policy again, FINISHED).
- ACTING t: obs(t) in, act(t) out; with step exchanges, EXCHANGING on step t - 1;
  then ACTING t + 1, or after the last step ENDING.
- ENDING: end(e) in; the last step exchange, then the condition's end: EXCHANGING
  (agreement), GATHERING (everyone's counts, for the central learner), or nothing.
- The update, done(e) out; ACTING 0 of e + 1, or after the last episode FINISHED.
- FINISHED: my policy sent; the world's bye (or its leaving) makes it DONE.
- A newer hello at any time: JOINING again. abort: my policy, then STOPPED.

Every waiting phase has a patience: ``timeout`` to join, twice it during an episode
(the world, which hears everyone, gives up on a stalled episode first). While the
world is away, the node waits up to ``timeout`` for it to come back instead.
"""
from __future__ import annotations

import enum
import time

from agreeswarm import inputs
from agreeswarm.bus import Bus
from agreeswarm.conditions import condition
from agreeswarm.config import RunConfig
from agreeswarm.endpoint import Endpoint, EndpointError, Where
from agreeswarm.exchange import Values
from agreeswarm.gaps import rates
from agreeswarm.schemes import scheme
from agreeswarm.signing import Signer, Verifier, for_episode

from .inbox import Inbox
from .joining import ConfigUnusable, Pings, fetch_config
from .learner import Learner, warm_up
from .neighbours import Answers, Neighbours
from .state import ModuleStates, StateError


class NodeError(EndpointError):
    """The module cannot go on; the message says why."""


class Stopped(NodeError):
    """The world server stopped the run: nothing to start again for."""


class Unusable(NodeError):
    """The module cannot run with this run's settings or its own state folder: started
    again, it would fail the same way."""


class Phase(enum.Enum):
    """The module's phases, in the order a run goes through them (the docstring above)."""
    (CONFIG, WAITING, JOINING, ACTING, EXCHANGING, GATHERING, ENDING, FINISHED, STOPPED,
     DONE) = range(10)


class ModuleNode(Endpoint):
    HANDLERS = {"obs": "_on_obs", "end": "_on_end", "agree": "_on_agree", "relay": "_on_relay",
                "counts": "_on_counts", "ping": "_on_ping", "hello": "_on_hello",
                "abort": "_on_abort", "bye": "_on_bye"}
    ACCEPTS = ("*",)
    Error = NodeError

    def __init__(self, bus: Bus, i: int, timeout: float, states: ModuleStates,
                 cause: str = "", signing_key: bytes | None = None):
        super().__init__(bus, f"module {i}", timeout, src=i)
        self.i, self.states, self.cause = i, states, cause
        self.signer = Signer(signing_key) if signing_key else None
        self.verifier: Verifier | None = None  # once the world's config names the keys
        self.where = Where(0, -1, Phase.CONFIG)
        self.cfg: RunConfig | None = None
        self.cond = self.scheme = self.learner = None
        self.every = 0  # the world's checkpoint interval
        # what the handlers record
        self.asked: tuple[int, int] | None = None  # the world's last hello (e, g)
        self.stop_reason: str | None = None  # the world's abort
        self.bye = self.world_seen = False
        self.world_gone: float | None = None  # when the world's token vanished
        self.pings: dict[int, set[int]] = {}  # generation -> modules heard
        self.ping = Pings()
        self.inbox: Inbox | None = None  # what came and waits to be taken
        self.ep: inputs.Gathered | None = None  # the episode under way
        self.nbrs = Neighbours(self)  # my rounds and counts, sent again when late
        self.answers = Answers(self)  # my answers to the world, sent again when asked

    # --- the run ------------------------------------------------------------------------

    def run(self) -> None:
        warm_up()
        self._fetch_config()
        k = self.keys
        self.bus.watch(k.alive_world)
        self.bus.subscribe(k.module_inbox(self.i))
        self.bus.token(k.alive_module(self.i))
        self.to(Phase.WAITING)
        self.loop()
        if self.where.phase is Phase.STOPPED:
            raise Stopped(f"module {self.i}: the world server stopped the run: "
                          f"{self.stop_reason}")

    def transition(self, now: float) -> None:
        """Every transition of the module, in one place (the module docstring lists them)."""
        w = self.where
        phase = w.phase
        if phase in (Phase.STOPPED, Phase.DONE):
            return
        if self.stop_reason is not None:
            if phase is not Phase.FINISHED:
                self._send_policy()  # for the outputs
            self.to(Phase.STOPPED)
        elif self.asked is not None and self.asked[1] > w.g:
            self._join(*self.asked)
        elif phase is Phase.JOINING:
            if (w.e, 0) in self.inbox.obs:
                self._begin_episode()
            else:
                self._ping(now)
        elif phase is Phase.ACTING:
            if (w.e, w.t) in self.inbox.obs:
                self.answers.heard()
                self._act(w.t)
            else:
                self.answers.due(now, "done")
        elif phase is Phase.EXCHANGING:
            done = self.nbrs.step()
            if done == "round":
                self.to(Phase.EXCHANGING)  # a fresh patience for each round
            elif done is not None:
                self._exchanged(*done)
            else:
                key, ex = self.inbox.exchange
                self.nbrs.due(now, self.scheme.fam.wire, key, ex.round, ex.phase)
        elif phase is Phase.ENDING:
            if w.e in self.inbox.ends:
                self._ended()
        elif phase is Phase.GATHERING:
            if set(range(self.n)) - {self.i} <= set(self.inbox.counts):
                self._update()
            else:
                self.nbrs.due(now, "counts", "counts", w.e, 0)
        elif phase is Phase.FINISHED:
            if self.bye or not self.world_seen:
                self.to(Phase.DONE)
            else:  # the last done too: nothing but bye says the world has it
                self.answers.due(now, "done", "theta")

    def wake(self, now: float) -> float | None:
        if self.where.phase in (Phase.STOPPED, Phase.DONE):
            return None
        limit = self._limit()
        if now >= limit:
            raise NodeError(self._late())
        if self.where.phase is Phase.JOINING:
            return min(limit, self.ping.next_at)
        return min(limit, self.nbrs.resend.next_at(), self.answers.until_heard.next_at())

    @property
    def patience(self) -> float:
        """How long I wait in this phase. During an episode it is twice the world's
        --timeout: the world, which hears every module, gives up on a stalled episode
        first and runs it again (a lost message, a module that hung)."""
        short = self.where.phase in (Phase.WAITING, Phase.JOINING, Phase.FINISHED)
        return self.timeout if short else 2 * self.timeout

    def _limit(self) -> float:
        """When waiting in this phase has lasted too long."""
        if self.world_gone is not None:
            return self.world_gone + self.timeout
        return self.where.since + self.patience

    def _late(self) -> str:
        """What was waited for too long, for the error."""
        w, i, others = self.where, self.i, set(range(self.n)) - {self.i}
        if self.world_gone is not None:
            return (f"module {i}: the world server left the swarm and did not come back "
                    f"within {self.timeout:g} s")
        if w.phase is Phase.JOINING:
            return (f"module {i}: episode {w.e} did not start within {self.timeout:g} s (no "
                    f"ping from modules {sorted(others - self.pings.get(w.g, set()))})")
        if w.phase is Phase.EXCHANGING:
            (e, stage, t), ex = self.inbox.exchange
            what = f"round {ex.round} ({stage} {t}) from modules {ex.partners()}"
        else:
            what = {Phase.WAITING: "the world's hello", Phase.FINISHED: "the world's goodbye",
                    Phase.ACTING: f"the observation of episode {w.e} step {w.t}",
                    Phase.ENDING: f"the end of episode {w.e}",
                    Phase.GATHERING: f"the counts of modules "
                                     f"{sorted(others - set(self.inbox.counts))}"}[w.phase]
        return f"module {i}: waited {self.patience:g} s for {what}"

    # --- joining ---------------------------------------------------------------------------

    def _fetch_config(self) -> None:
        try:
            msg, cfg = fetch_config(self.bus, self.i, self.timeout)
        except TimeoutError as e:
            raise NodeError(str(e)) from None
        except ConfigUnusable as e:
            raise Unusable(str(e)) from None
        self.run_id, self.cfg, self.n = msg["run"], cfg, cfg.modules
        self.timeout = max(self.timeout, float(msg["timeout"]))
        self.every = msg["checkpoint_every"]
        try:
            self.states.check(self.run_id, cfg.to_dict())
        except StateError as e:
            raise Unusable(str(e)) from None
        self.cond, self.scheme = condition(cfg.condition), scheme(cfg.agreement)
        self.learner = Learner(cfg, self.i)
        self.inbox = Inbox(self)
        if msg["keys"]:  # a closed swarm: relayed records are checked against these
            if len(msg["keys"]) != cfg.modules:
                raise Unusable(f"module {self.i}: the world's config names "
                               f"{len(msg['keys'])} keys for {cfg.modules} modules")
            self.verifier = Verifier(msg["keys"])

    def _join(self, e: int, g: int) -> None:
        """Back to my state at the start of e, for generation g; the pings start."""
        if self.where.phase is not Phase.WAITING:
            self.log.info(f"module {self.i}: back to episode {e} (generation {g})")
        self.where.e, self.where.g = e, g
        self._restore(e)
        self.inbox = Inbox(self, e)
        self.nbrs.clear()
        self.answers.clear()
        self.ping = Pings()
        self.to(Phase.JOINING, t=0)

    def _ping(self, now: float) -> None:
        """Ping everyone (joining.py), and tell the world whom I hear: it starts once
        everyone hears everyone, and names those no one reaches. At the end of the run,
        ready is all."""
        w = self.where
        heard = self.pings.get(w.g, set())
        if self.ping.due(now, len(heard)):
            self.send("ping", g=w.g)
            self.send("ready", e=w.e, g=w.g, heard=sorted(heard - {self.i}), cause=self.cause)
            if w.e == self.cfg.episodes and heard >= set(range(self.n)) - {self.i}:
                self._finish()

    def _restore(self, e: int) -> None:
        try:
            if e == 0 and not self.states.episodes():  # a fresh run
                self.learner = Learner(self.cfg, self.i)
                self._save(0)
            else:
                self.learner.restore(*self.states.load(e))
        except StateError as err:
            raise Unusable(str(err)) from None

    def _save(self, e: int) -> None:
        """What episode e needs to run again, saved before the world can start it (after
        the last episode: the final policy, to send again if I must)."""
        self.states.save(e, self.run_id, self.cfg.to_dict(), self.learner.theta,
                         self.learner.rng.bit_generator.state, self.every)

    # --- an episode --------------------------------------------------------------------

    def _begin_episode(self) -> None:
        self.pings = {g: p for g, p in self.pings.items() if g > self.where.g}
        self.learner.clear()
        self.ep = inputs.Gathered(*rates(self.cfg, self.where.e),
                                  summed=self.cfg.central_form == "sum")
        self.to(Phase.ACTING, t=0)

    def _act(self, t: int) -> None:
        """obs(t) is in: what my last move did, then my action for step t."""
        w = self.where
        m = self.inbox.take_obs(w.e, t)
        if t > 0:
            self._outcome(m)
        a = self.learner.choose(m["o"], self.ep.beta)
        self.answers.send("act", (w.e, t), e=w.e, g=w.g, t=t, a=a)
        if t > 0 and self.cond.step_exchanges:
            self._begin_exchange("step", t - 1, Values.reward(self.ep.running), m["links"])
        else:
            self._after_step(t)

    def _after_step(self, t: int) -> None:
        if t + 1 < self.cfg.steps:
            self.to(Phase.ACTING, t=t + 1)
        else:
            self.to(Phase.ENDING)

    def _outcome(self, m: dict) -> None:
        """What the world did with my last action: forget it if it was never taken,
        and add my displacement to the running reward."""
        if m["missed"]:
            self.learner.uncount_last()
        self.ep.running += m["dx"]

    def _ended(self) -> None:
        """end(e) is in: the last step's outcome and exchange, then the condition's end."""
        m, ep = self.inbox.take_end(self.where.e), self.ep
        self._outcome(m)
        ep.R, ep.mean, ep.links = m["R"], m["mean"], m["links"]
        if self.cond.step_exchanges:
            self._begin_exchange("step", self.cfg.steps - 1, Values.reward(ep.running),
                                 m["links"])
        else:
            self._condition_end()

    def _condition_end(self) -> None:
        """Agreement at the end, everyone's counts, or straight to the update."""
        cond, ep = self.cond, self.ep
        if cond.agrees_at_end:
            self._begin_exchange("end", self.cfg.steps,
                                 self.learner.values(ep.R, cond.counts == "agreed"), ep.links)
        elif cond.counts in inputs.GATHERS_ALL:
            self.nbrs.send_counts(*self.learner.values(ep.R, True).wire())
            self.to(Phase.GATHERING)
        else:
            self._update()

    def _update(self, rounds: int = 0) -> None:
        """The GAPS update with the condition's inputs; done(e); the next episode."""
        w, cond, ep = self.where, self.cond, self.ep
        if w.phase is Phase.GATHERING:
            own = self.learner.values(ep.R, True)
            ep.parts = [own if j == self.i else self.inbox.counts[j] for j in range(self.n)]
        try:
            R = inputs.REWARD[cond.reward](ep)
        except ValueError as e:
            raise NodeError(f"module {self.i}: {e} for {cond.name}") from None
        C, N_o = inputs.COUNTS[cond.counts](ep)
        self.learner.update(R, ep.alpha, ep.beta, C, N_o)
        self._save(w.e + 1)
        self.nbrs.resend.clear()
        rounds += cond.step_exchanges * self.cfg.steps
        self.answers.send("done", w.e, e=w.e, g=w.g, R=float(R), rounds=rounds)
        self.show("status", lambda: dict(e=w.e, g=w.g, rounds=rounds, **self.tally.totals()))
        self.inbox.counts.clear()
        w.e += 1
        if w.e == self.cfg.episodes:
            self._finish()
        else:
            self._begin_episode()

    def _finish(self) -> None:
        """My policy is on its way: the world may now go."""
        self._send_policy()
        self.to(Phase.FINISHED)

    def _send_policy(self) -> None:
        g = self.where.g
        self.answers.send("theta", g, g=g, theta=self.learner.theta.astype("<f8").tobytes(),
                          books=self.tally.books())

    # --- an exchange ------------------------------------------------------------------

    def _begin_exchange(self, stage: str, t: int, v: Values, links: list[int]) -> None:
        """One exchange with my links, run by the scheme family's protocol."""
        sch = self.scheme
        fixed = self.cond.step_exchanges if stage == "step" else 0
        ex = sch.fam.protocol.begin(self.i, v, links, sch, self.cfg, fixed=fixed,
                                    **for_episode(self.signer, self.verifier, self.run_id,
                                                  self.where.g, self.where.e, self.i))
        self.to(Phase.EXCHANGING)
        self.nbrs.begin((self.where.e, stage, t), ex)

    def _exchanged(self, key, values: Values, rounds: int) -> None:
        """An exchange is over: what it leads to."""
        e, stage, t = key
        if stage == "end":
            self.ep.agreed = values
            self._update(rounds)
            return
        self.ep.running = values.R
        if t == self.cfg.steps - 1:
            self._condition_end()
        else:
            self._after_step(t + 1)

    # --- the handlers: each files what arrived, or refuses it ------------------------

    def on_alive(self, key: str, alive: bool) -> None:
        if key != self.keys.alive_world:
            return
        if alive:
            if self.world_gone is not None:
                self.where.since = time.monotonic()  # a fresh patience, now it is back
            self.world_seen, self.world_gone = True, None
        elif self.world_seen:
            self.world_seen = False
            if self.where.phase is not Phase.FINISHED:
                self.log.warning(f"module {self.i}: the world server left; waiting "
                                 f"{self.timeout:g} s for it to come back")
                self.world_gone = time.monotonic()

    def _on_obs(self, m, src):
        if self.inbox.file_obs(m) is False:  # the world has not heard my action
            self.answers.copy("obs", "act", (m["e"], m["t"]))

    def _on_end(self, m, src):
        filed = self.inbox.file_end(m)
        if filed is None:
            return
        self.send("ended", e=m["e"], g=m["g"])  # the world may stop sending it
        if filed is False:
            self.answers.copy("end", "done", m["e"])

    def _on_agree(self, m, src):
        self._on_round("agree", (m["e"], m["stage"], m["t"]), m["phase"], src, m)

    def _on_relay(self, m, src):
        self._on_round("relay", (m["e"], "end", self.cfg.steps), 0, src, m)

    def _on_round(self, kind: str, key, phase: int, src: int, m) -> None:
        filed = self.inbox.file_agreement(kind, key, src, m)
        if filed:
            x = self.inbox.exchange
            if x is not None and x[0] == key:
                self.nbrs.heard(src)
        elif filed is False:
            self.nbrs.copy(kind, key, m["round"], phase, src)

    def _on_counts(self, m, src):
        filed = self.inbox.file_counts(m, src, self.cond.counts in inputs.GATHERS_ALL)
        if filed:
            self.nbrs.heard(src)
        elif filed is False:
            self.nbrs.copy("counts", "counts", m["e"], 0, src)

    def _on_hello(self, m, src):
        newest = max(self.where.g, self.asked[1] if self.asked else -1)
        if m["g"] < newest:
            self.tally.late += 1
            return
        self.asked = (m["e"], m["g"])

    def _on_ping(self, m, src):
        heard = self.pings.setdefault(m["g"], set())
        if self.where.phase is Phase.FINISHED and m["g"] == self.where.g and src not in heard:
            # back at the end, I ping no more: a module that joins late must hear me too
            self.send("ping", g=self.where.g)
        heard.add(src)

    def _on_abort(self, m, src):
        self.stop_reason = m["reason"]

    def _on_bye(self, m, src):
        self.bye = True
