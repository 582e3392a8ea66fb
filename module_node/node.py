"""A module node: one robot module as its own process, with its own theta and random
stream (``learner.py``).

Its episode reads top to bottom in ``_episode``: T timesteps (its observation in, its
action out, what its move did, and with step exchanges an agreement after each step),
then its condition's end (an agreement with its neighbours, ``_exchange``; everyone's
counts, ``_gather``; or nothing), the GAPS update (``agreeswarm/rules/inputs.py``), for
average-theta the consensus step with its neighbours (``_average``), and done.
It is a generator: where it must wait for a message it yields a ``Wait``, and the node
goes on with it once what it waits for has come. Everything that arrives is filed by
the handlers (``inbox.py``); what it sends is kept to send again (``outbox.py``).

The node's phases (``Phase``; docs/protocol.md draws them), and ``transition``:

- WAITING for the world's hello (episode e, generation g newer than mine).
- JOINING: back to my saved state at the start of e; ping every other module until
  all have reached me, saying ready with each ping; obs(e, 0) starts my episodes (at
  the end of the run, e = E, ready is all: I send my policy again, FINISHED).
- ACTING t, EXCHANGING, ENDING, GATHERING, AVERAGING: where the episode waits (its
  obs(t), a round of an exchange, its end, everyone's counts, its neighbours' thetas).
  After the last episode FINISHED.
- FINISHED: my policy sent; the world's bye (or its leaving) makes it DONE.
- A newer hello at any time: JOINING again (the episode under way is dropped). abort:
  my policy, then STOPPED.

Every waiting phase has a patience: ``timeout`` to join, twice it during an episode
(the world, which hears everyone, gives up on a stalled episode first). While the
world is away, the node waits up to ``timeout`` for it to come back instead.
"""
from __future__ import annotations

import enum
import time
from dataclasses import dataclass
from typing import Callable, Generator

from agreeswarm.rules import inputs
from agreeswarm.bus import Bus
from agreeswarm.bus.kinds import sent_by_modules
from agreeswarm.rules.conditions import condition
from agreeswarm.rules.config import RunConfig
from agreeswarm.bus.endpoint import Endpoint, EndpointError, Where
from agreeswarm.rules.exchange import Exchange, Values
from agreeswarm.rules.gaps import rates
from agreeswarm.rules.schemes import scheme
from agreeswarm.bus.signing import Signer, Verifier, for_episode

from .inbox import Exchanges, Filed, Inbox
from .joining import ConfigUnusable, Pings, fetch_config
from .learner import Learner, warm_up
from .outbox import Answers, Neighbours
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
    (CONFIG, WAITING, JOINING, ACTING, EXCHANGING, GATHERING, AVERAGING, ENDING, FINISHED,
     STOPPED, DONE) = range(11)


@dataclass
class Wait:
    """What my episode waits for: ``ready()``. Until then, each time the node is woken,
    ``meanwhile(now)`` sends again what has waited too long for its answer."""
    ready: Callable[[], bool]
    meanwhile: Callable[[float], None] = lambda now: None


Waits = Generator[Wait, None, None]


class ModuleNode(Endpoint):
    HANDLERS = {"obs": "_on_obs", "end": "_on_end", "agree": "_on_agree", "relay": "_on_relay",
                "counts": "_on_counts", "consensus": "_on_consensus", "ping": "_on_ping",
                "hello": "_on_hello", "abort": "_on_abort", "bye": "_on_bye"}
    ACCEPTS = ("*",)

    def __init__(self, bus: Bus, i: int, timeout: float, states: ModuleStates,
                 cause: str = "", signing_key: bytes | None = None):
        super().__init__(bus, f"module {i}", timeout, src=i)
        self.i, self.states, self.cause = i, states, cause
        self.signer = Signer(signing_key) if signing_key else None
        self.verifier: Verifier | None = None  # once the world's config names the keys
        self.where = Where(0, -1, Phase.CONFIG)
        self.cfg: RunConfig | None = None  # the world's settings, and what they make:
        self.cfg_dict: dict | None = None
        self.cond = self.scheme = self.learner = self.plan = None
        self.inbox: Inbox | None = None  # what came and waits to be taken
        self.nbrs: Neighbours | None = None  # my rounds and counts, sent again when late
        self.answers = Answers(self)  # my answers to the world, sent again when asked
        self.every = 0  # the world's checkpoint interval
        # what the handlers record
        self.asked: tuple[int, int] | None = None  # the world's last hello (e, g)
        self.stop_reason: str | None = None  # the world's abort
        self.bye = self.world_seen = False
        self.world_gone: float | None = None  # when the world's token vanished
        self.pings: dict[int, set[int]] = {}  # generation -> modules heard
        self.ping = Pings()
        # my episodes from the one joined (``_episodes``), and what they wait for
        self.running: Waits | None = None
        self.waiting: Wait | None = None

    # --- the run ------------------------------------------------------------------------

    def run(self) -> None:
        warm_up()
        self._fetch_config()
        k = self.keys
        # the datagram kinds' publishers before the first is needed (bus/transport.py)
        self.bus.declare(k.of(kind.name, src=self.i) for kind in sent_by_modules()
                         if kind.datagram)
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
                self.running = self._episodes()
                self._go_on(now)
            else:
                self._ping(now)
        elif phase is Phase.FINISHED:
            if self.bye or not self.world_seen:
                self.to(Phase.DONE)
            else:  # the last done too: nothing but bye says the world has it
                self.answers.due(now, "done", "theta")
        elif self.running is not None:
            self._go_on(now)

    def _go_on(self, now: float) -> None:
        """What my episode waits for has come: it goes on to its next wait. Not yet: what
        has waited too long goes again."""
        if self.waiting is None or self.waiting.ready():
            self.waiting = next(self.running, None)
        else:
            self.waiting.meanwhile(now)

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
            inbox = self.inbox
            what = {Phase.WAITING: "the world's hello", Phase.FINISHED: "the world's goodbye",
                    Phase.ACTING: f"the observation of episode {w.e} step {w.t}",
                    Phase.ENDING: f"the end of episode {w.e}",
                    Phase.GATHERING: f"the counts of modules "
                                     f"{sorted(others - set(inbox.counts))}",
                    Phase.AVERAGING: f"the thetas of modules "
                                     f"{sorted(set(inbox.neighbours) - set(inbox.thetas))}"
                    }[w.phase]
        return f"module {i}: waited {self.patience:g} s for {what}"

    # --- my episodes, top to bottom ----------------------------------------------------

    def _episodes(self) -> Waits:
        """My episodes from the one I joined at to the last; then my policy."""
        w = self.where
        while w.e < self.cfg.episodes:
            yield from self._episode(w.e)
            w.e += 1
        self._finish()

    def _episode(self, e: int) -> Waits:
        """Episode e: T timesteps, then my condition's end, the GAPS update and done."""
        cfg, cond, lr, g = self.cfg, self.cond, self.learner, self.where.g
        T = cfg.steps
        self.pings = {h: p for h, p in self.pings.items() if h > g}
        lr.clear()
        lr.draw(T)
        ep = inputs.Gathered(*rates(cfg, e), summed=cfg.central_form == "sum")
        for t in range(T):
            obs = yield from self._observation(e, t)
            if t > 0:
                self._outcome(ep, obs)  # what my move of step t - 1 did
            a = lr.choose(obs.o, ep.beta)
            self.answers.send("act", (e, t), e=e, g=g, t=t, a=a)
            if t > 0 and cond.step_exchanges:  # agreement on the running reward
                v, _ = yield from self._exchange((e, "step", t - 1),
                                                 Values.reward(ep.running), obs.links)
                ep.running = v.R
        self.to(Phase.ENDING)
        yield Wait(lambda: e in self.inbox.ends)
        end = self.inbox.take_end(e)
        self._outcome(ep, end)  # my last move
        ep.R, ep.mean, ep.links = end.R, end.mean, end.links
        if cond.step_exchanges:
            v, _ = yield from self._exchange((e, "step", T - 1), Values.reward(ep.running),
                                             end.links)
            ep.running = v.R
        rounds = cond.step_exchanges * T
        if cond.agrees_at_end:
            ep.agreed, r = yield from self._exchange(
                (e, "end", T), lr.values(ep.R, cond.counts == "agreed"), ep.links)
            rounds += r
        elif cond.counts in inputs.GATHERS_ALL:
            ep.parts = yield from self._gather(e, lr.values(ep.R, True))
        R = self._update(ep)
        if cond.average_theta:
            yield from self._average(e, ep.links)
            rounds += 1
        self._done(e, R, rounds)

    def _observation(self, e: int, t: int) -> Waits:
        """obs(e, t), once it has come. Meanwhile my last done goes again while the world
        has not gone on: its next observation says it has it."""
        self.to(Phase.ACTING, t=t)
        yield Wait(lambda: (e, t) in self.inbox.obs, lambda now: self.answers.due(now, "done"))
        self.answers.heard()
        return self.inbox.take_obs(e, t)

    def _outcome(self, ep: inputs.Gathered, m) -> None:
        """What the world did with my last action: forget it if it was never taken, and
        add my displacement to the running reward."""
        if m.missed:
            self.learner.uncount_last()
        ep.running += m.dx

    def _exchange(self, key, v: Values, links: list[int]) -> Waits:
        """Exchange ``key`` = (e, stage, t) with my links, run by my scheme's protocol round
        by round; returns (my values after it, its rounds)."""
        e, stage, t = key
        g, sch = self.where.g, self.scheme
        ex: Exchange = sch.fam.protocol.begin(
            self.i, v, links, sch, self.cfg, fixed=self.cond.step_exchanges if stage == "step"
            else 0, **for_episode(self.signer, self.verifier, self.run_id, g, e, self.i))
        self.to(Phase.EXCHANGING)
        for src, why in self.inbox.begin(key, ex):  # what came early, refused
            self.tally.bad(self.keys.of(sch.fam.wire, dst=self.i, src=src), why)
        self.nbrs.send_round(key, ex, g)
        told = 0
        while not ex.done:
            yield Wait(ex.ready, lambda now: self.nbrs.due(now, sch.fam.wire, key, ex.round,
                                                           ex.phase))
            ex.advance()
            told = self._report_forged(ex.forged, told)
            if not ex.done:
                self.to(Phase.EXCHANGING)  # a fresh patience for each round
                self.nbrs.send_round(key, ex, g)
        self.inbox.ended()
        self.nbrs.ended(key)
        return ex.result()

    def _report_forged(self, forged: list[tuple[int, int]], told: int) -> int:
        """Records whose signature is not their origin's, from ``told`` on: counted,
        logged, and told the world (so that a stall names the forger)."""
        for forger, origin in forged[told:]:
            self.tally.bad(self.keys.of("relay", dst=self.i, src=forger),
                           f"a forged record (of module {origin}, from module {forger})")
            self.send("report", e=self.where.e, g=self.where.g, forger=forger, origin=origin)
        return len(forged)

    def _gather(self, e: int, own: Values) -> Waits:
        """Everyone's own counts, for the central learner: mine to every other module;
        returns all of them, in id order."""
        others = [j for j in range(self.n) if j != self.i]
        self.nbrs.send_counts(e, self.where.g, *own.tallies(), others,
                              [j for j in others if j not in self.inbox.counts])
        self.to(Phase.GATHERING)
        yield Wait(lambda: set(others) <= set(self.inbox.counts),
                   lambda now: self.nbrs.due(now, "counts", "counts", e, 0))
        return [own if j == self.i else self.inbox.counts[j] for j in range(self.n)]

    def _update(self, ep: inputs.Gathered) -> float:
        """The GAPS update with my condition's inputs; returns the R it used."""
        cond = self.cond
        try:
            R = inputs.REWARD[cond.reward](ep)
        except ValueError as err:
            raise NodeError(f"module {self.i}: {err} for {cond.name}") from None
        C, N_o = inputs.COUNTS[cond.counts](ep)
        self.learner.update(R, ep.alpha, ep.beta, C, N_o)
        return R

    def _average(self, e: int, links: list[int]) -> Waits:
        """average-theta's consensus step: my theta after my update to each neighbour; once
        every neighbour's has come, mine becomes the weighted sum over us (learner.average)."""
        inbox = self.inbox
        inbox.neighbours = links
        self.nbrs.send_theta(e, self.where.g, self.learner.theta, links,
                             [j for j in links if j not in inbox.thetas])
        self.to(Phase.AVERAGING)
        yield Wait(lambda: set(links) <= set(inbox.thetas),
                   lambda now: self.nbrs.due(now, "consensus", "consensus", e, 0))
        got, strangers = inbox.take_thetas(links)
        for j in strangers:
            self.tally.bad(self.keys.of("consensus", dst=self.i, src=j),
                           f"a theta from module {j}, not my neighbour")
        self.learner.average(got, self.cfg.theta_weights == "metropolis")

    def _done(self, e: int, R: float, rounds: int) -> None:
        """My state saved for e + 1; done(e)."""
        g = self.where.g
        self._save(e + 1)
        self.nbrs.resend.clear()
        self.answers.send("done", e, e=e, g=g, R=float(R), rounds=rounds)
        self.show("status", lambda: dict(e=e, g=g, rounds=rounds, **self.tally.totals()))
        self.inbox.counts.clear()
        self.inbox.thetas.clear()

    def _finish(self) -> None:
        """My policy is on its way: the world may now go."""
        self._send_policy()
        self.to(Phase.FINISHED)

    def _send_policy(self) -> None:
        g = self.where.g
        self.answers.send("theta", g, g=g, theta=self.learner.theta.astype("<f8").tobytes(),
                          books={**self.tally.books(), "traffic": self.bus.traffic})

    # --- joining ---------------------------------------------------------------------------

    def _fetch_config(self) -> None:
        try:
            msg, cfg = fetch_config(self.bus, self.i, self.timeout)
        except TimeoutError as e:
            raise NodeError(str(e)) from None
        except ConfigUnusable as e:
            raise Unusable(str(e)) from None
        self.run_id, self.cfg, self.n = msg.run, cfg, cfg.modules
        self.cfg_dict = cfg.to_dict()  # what each episode's saved state records, made once
        self.timeout = max(self.timeout, float(msg.timeout))
        self.every = msg.checkpoint_every
        try:
            self.states.check(self.run_id, self.cfg_dict)
        except StateError as e:
            raise Unusable(str(e)) from None
        self.cond, self.scheme = condition(cfg.condition), scheme(cfg.agreement)
        self.plan = Exchanges(cfg.steps, bool(self.cond.step_exchanges),
                              self.cond.agrees_at_end, self.scheme.fam.wire, self.scheme.name)
        self.learner = Learner(cfg, self.i)
        self.inbox = Inbox(self.plan, 0, self.where.g)
        self.nbrs = Neighbours(self, self.i, self.scheme.fam.wire)
        if msg.keys:  # a closed swarm: relayed records are checked against these
            if len(msg.keys) != cfg.modules:
                raise Unusable(f"module {self.i}: the world's config names "
                               f"{len(msg.keys)} keys for {cfg.modules} modules")
            self.verifier = Verifier(msg.keys)

    def _join(self, e: int, g: int) -> None:
        """Back to my state at the start of e, for generation g; the pings start."""
        if self.where.phase is not Phase.WAITING:
            self.log.info(f"module {self.i}: back to episode {e} (generation {g})")
        self.where.e, self.where.g = e, g
        self._restore(e)
        self.inbox = Inbox(self.plan, e, g)
        self.nbrs.clear()
        self.answers.clear()
        self.ping = Pings()
        self.running = self.waiting = None  # the episode under way, if any, is dropped
        self.to(Phase.JOINING, t=0)

    def _ping(self, now: float) -> None:
        """Ping everyone (joining.py), and tell the world whom I hear: with each ping, and
        at once when I hear everyone. It starts once everyone hears everyone, and names
        those no one reaches. At the end of the run, ready is all."""
        w, ping = self.where, self.ping
        heard = self.pings.get(w.g, set()) - {self.i}
        complete = len(heard) == self.n - 1
        pinged = ping.due(now, len(heard))
        if pinged:
            self.send("ping", g=w.g)
        if pinged or (complete and not ping.complete):
            ping.complete = complete
            self.send("ready", e=w.e, g=w.g, heard=sorted(heard), cause=self.cause)
            if w.e == self.cfg.episodes and complete:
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
        self.states.save(e, self.run_id, self.cfg_dict, self.learner.theta,
                         self.learner.rng.bit_generator.state, self.every)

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
        filed = self.inbox.file_obs(m)
        if filed is Filed.LATE:
            self.tally.late += 1
        elif filed is Filed.COPY:  # the world has not heard my action
            self.answers.copy("obs", "act", (m.e, m.t))

    def _on_end(self, m, src):
        filed = self.inbox.file_end(m, self.where.e)
        if filed is Filed.LATE:
            self.tally.late += 1
            return
        ended = self.message("ended", e=m.e, g=m.g)  # the world may stop sending it
        if filed is Filed.COPY:  # it has not heard my ended, or my done
            self.again(ended, "ended", answer=True)
            self.answers.copy("end", "done", m.e)
        else:
            self.bus.put(*ended)

    def _on_agree(self, m, src):
        self._on_round("agree", (m.e, m.stage, m.t), m.phase, src, m)

    def _on_relay(self, m, src):
        self._on_round("relay", (m.e, "end", self.cfg.steps), 0, src, m)

    def _on_round(self, kind: str, key, phase: int, src: int, m) -> None:
        filed = self.inbox.file_agreement(kind, key, src, m)
        if filed is Filed.NEW:
            # its timer stops only when the message I wait for has come: an early one (its
            # next round) says it has mine, not that I have its, which a POKE must still fetch
            x = self.inbox.exchange
            if x is not None and x[0] == key and src not in x[1].missing():
                self.nbrs.heard(src)
        elif filed is Filed.COPY:
            self.nbrs.copy(kind, key, m.round, phase, src)
        else:
            self.tally.late += 1

    def _on_counts(self, m, src):
        self._on_gathered("counts", self.inbox.file_counts(
            m, src, self.where.e, self.cond.counts in inputs.GATHERS_ALL), m.e, src)

    def _on_consensus(self, m, src):
        self._on_gathered("consensus", self.inbox.file_theta(
            m, src, self.where.e, self.cond.average_theta), m.e, src)

    def _on_gathered(self, kind: str, filed: Filed, e: int, src: int) -> None:
        """What filing a module's counts or theta of episode e did: its timer stops; a copy
        is answered with mine; a late one counted."""
        if filed is Filed.NEW:
            self.nbrs.heard(src)
        elif filed is Filed.COPY:
            self.nbrs.copy(kind, kind, e, 0, src)
        else:
            self.tally.late += 1

    def _on_hello(self, m, src):
        newest = max(self.where.g, self.asked[1] if self.asked else -1)
        if m.g < newest:
            self.tally.late += 1
            return
        self.asked = (m.e, m.g)

    def _on_ping(self, m, src):
        heard = self.pings.setdefault(m.g, set())
        if self.where.phase is Phase.FINISHED and m.g == self.where.g and src not in heard:
            # back at the end, I ping no more: a module that joins late must hear me too
            self.send("ping", g=self.where.g)
        heard.add(src)

    def _on_abort(self, m, src):
        self.stop_reason = m.reason

    def _on_bye(self, m, src):
        self.bye = True
