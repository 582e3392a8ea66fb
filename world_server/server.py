"""The world server: the one process that owns the lattice. It stands for physics only.

Each timestep it publishes every module's observation on that module's key,
collects the actions (each within the deadline), and arbitrates with the
lattice's rules in the world's random order. Each module then hears its
displacement and, when an agreement follows, who it is linked to (its lattice
neighbours, or its pairwise partners); after the last step, its local reward.
Agreement itself, and deciding when it has converged, belong to the modules: the
world sees none of it. Only the paper's idealised baselines (``common-reward``,
``centralized``) are handed the true mean, by definition. It writes the same files
as ``swarm sim``.

The world is a phase machine (``Phase``; docs/protocol.md draws it). Its handlers
(the ``_on_*`` methods, at the end) record what arrives; ``transition`` makes every move:

- ASSEMBLING: once every module's token is there, hello(e, g) until every module is
  ready; then STEP 0 (POLICIES at e = E).
- STEP t: obs(t) out, then the actions until all are in or the deadline passes;
  arbitrate; STEP t + 1, or after the last step ENDING.
- ENDING: end out, then every module's done; the episode is recorded and e + 1 begins
  (POLICIES after the last).
- POLICIES: every module's final theta; then DONE.
- A module that dies in STEP, ENDING or POLICIES (its token goes), or an ENDING or
  POLICIES that lasts ``timeout`` (a message lost, a module that hung): a new
  generation, and ASSEMBLING for the same e. Everyone starts e again from its saved
  state, the world from its stream's state, so the run stays the one it would have been.
- ABORTING (the run failed) and LINGERING (after bye): the last words, then DONE.
"""
from __future__ import annotations

import enum
import time
from dataclasses import dataclass
from typing import Protocol, Sequence

import numpy as np

from agreeswarm.files import checkpoint as ck
from agreeswarm.rules import streams
from agreeswarm.bus import PROTOCOL, BadMessage, Bus, encode, floats, new_run_id
from agreeswarm.bus.kinds import sent_by_world
from agreeswarm.rules.conditions import condition
from agreeswarm.rules.config import RunConfig
from agreeswarm.bus.endpoint import Endpoint, EndpointError, Where
from agreeswarm.rules.gaps import rates
from agreeswarm.files.outputs import RunRecorder, write_config
from agreeswarm.files.run_files import Files
from agreeswarm.bus.resend import Resend
from agreeswarm.rules.schemes import scheme
from agreeswarm.files.tblog import SWARM_TAGS

from .books import Books, traffic
from .episode import Episode, warm_up
from .observers import Ended, Step, observers

HELLO_EVERY, HELLO_MAX = 0.1, 2.0  # seconds between hellos, backing off by 1.5
MAX_REPLAYS = 3  # of one episode; a stall that comes back each time is not transient
ABORT_WAIT = 3.0  # seconds for the policies of the modules still there, after abort


class Phase(enum.Enum):
    """The world's phases, in the order a run goes through them (the docstring above)."""
    ASSEMBLING, STEP, ENDING, POLICIES, ABORTING, LINGERING, DONE = range(7)


NEEDS_EVERYONE = (Phase.STEP, Phase.ENDING, Phase.POLICIES)


def ids(ids) -> str:
    """'module 3' or 'modules 1, 4', for messages."""
    ids = sorted(ids)
    return ("module " if len(ids) == 1 else "modules ") + ", ".join(map(str, ids))


@dataclass
class Clock:
    """The episode under way's clock: ``since``, when its steps began (after them, when its
    end went out; perf_counter); ``asked``, when obs(t) went out (monotonic)."""
    since: float = 0.0
    asked: float = 0.0


@dataclass(frozen=True)
class Start:
    """Where the episode under way began: episode e, and the world's stream then (a new
    generation goes back to it)."""
    e: int
    stream: dict


@dataclass(frozen=True)
class Assembly:
    """While assembling: how long the missing get, and what they are said to have done."""
    timeout: float
    missing: str


class WorldSettings(Protocol):
    """What the world reads of the swarm's settings (``swarm/swarm_settings.py``'s
    ``SwarmSettings``, which the CLI above reads and checks): its endpoint, its timeouts,
    how often it writes a checkpoint."""
    listen: str | None
    connect: str | None
    deadline: float
    timeout: float
    rejoin_timeout: float
    checkpoint_every: int


class WorldError(EndpointError):
    """The run cannot go on; the message says why (and names the modules)."""


class WorldServer(Endpoint):
    HANDLERS = {"ready": "_on_ready", "act": "_on_act", "ended": "_on_ended", "done": "_on_done",
                "theta": "_on_theta", "report": "_on_report", "status": "_on_status"}
    ACCEPTS = ("world", None)  # None: the watchers' keys, of which it hears status (--rerun)

    def __init__(self, bus: Bus, cfg: RunConfig, files: Files, swarm: WorldSettings, *,
                 resume: ck.Checkpoint | None = None, verify_keys: Sequence[bytes] = ()):
        """The run ``cfg`` into ``files`` (a resumed run keeps the trace it had), with the
        world's ``swarm`` settings; ``resume``: the checkpoint to go on from."""
        super().__init__(bus, "world", swarm.timeout)
        self.cfg = cfg.resolved()
        self.cond, self.scheme = condition(self.cfg.condition), scheme(self.cfg.agreement)
        self.files, self.out = files, files.out
        self.trace = resume.meta["trace"] if resume else files.trace
        self.deadline, self.endpoint = swarm.deadline, swarm.listen or swarm.connect or ""
        self.rejoin_timeout, self.every = swarm.rejoin_timeout, swarm.checkpoint_every
        self.resumed = resume
        self.n = self.cfg.modules
        self.everyone = set(range(self.n))
        self.verify_keys = list(verify_keys)  # handed to the modules: signed records
        self.run_id = resume.meta["run"] if resume else new_run_id()
        g = resume.meta["g"] + 1 if resume else 0
        self.where = Where(resume.episode if resume else 0, g, Phase.ASSEMBLING)
        self.books = Books.resumed(resume.meta, self.tally) if resume else Books()
        # what the handlers record
        self.alive: set[int] = set()
        self.ready: set[int] = set()
        self.reached: set[int] = set()  # whose ready has come, in this generation
        self.lost: set[int] = set()  # modules whose token went while the run needed them
        self.acts: dict[int, int] = {}
        self.dones: dict[int, dict] = {}
        self.thetas: dict[int, dict] = {}
        self.theta_bytes: dict[int, int] = {}
        self.assembly = Assembly(self.timeout, "did not appear")
        self.hello_at, self.hello_every = 0.0, HELLO_EVERY
        self.there: set[int] = set()  # ABORTING: the modules whose policies are awaited
        self.linger_for = self.linger_until = 0.0
        self.ep: Episode | None = None
        # what the world asked each module last (obs, end), sent again when its answer
        # (act, ended) does not come in time, by a timer of the request's kind (an end's
        # round trip is not a step's); a module sends its done and its policy again until
        # the world goes on
        self.timers = {kind: bus.timer(kind) for kind in ("obs", "end")}
        self.asked: dict[int, tuple[str, bytes]] = {}
        self.taken: dict[tuple, set[int]] = {}  # (e, t) -> modules whose action was taken
        self.clock = Clock()

    # --- the run ------------------------------------------------------------------------

    def run(self) -> dict:
        """Assemble the swarm, run every episode, write the outputs; return the summary."""
        cfg, k = self.cfg, self.keys
        warm_up()
        resume = self.resumed
        self.rec = RunRecorder(self.out, cfg.episodes, trace=self.trace,
                               label=f"{cfg.condition} ",
                               title=f"{cfg.condition}, {cfg.modules} modules, T={cfg.steps} "
                                     f"(swarm)",
                               resume=(resume.episode, resume.meta["outputs"]) if resume
                               else None, shape=cfg.shape, images=self.files.tensorboard or 0,
                               tensorboard=None if self.files.tensorboard is None
                               else SWARM_TAGS, rerun=self.files.rerun, steps=cfg.steps,
                               swarm=True)
        self.observers = observers(self)
        write_config(self.out, cfg.to_dict(), engine="swarm", swarm=k.name,
                     endpoint=self.endpoint, protocol=PROTOCOL)
        # the datagram kinds' publishers before the first is needed (bus/transport.py)
        self.bus.declare(k.of(kind.name, dst=i) for kind in sent_by_world() if kind.datagram
                         for i in range(self.n))
        self.bus.serve(k.config)
        self.bus.subscribe(k.world_inbox)
        self.bus.watch(k.alive_modules)
        if self.rec.rerun:  # each module's books, for the recording: they send them then
            self.bus.subscribe(k.of("status"))
        self.bus.token(k.alive_world)
        self.world_rng = streams.world(cfg.seed)
        if resume:
            self.world_rng.bit_generator.state = resume.meta["world"]
        self.start = Start(self.where.e, self.world_rng.bit_generator.state)
        self.wall0 = resume.meta["wall_time"] if resume else 0.0
        self.t0 = time.perf_counter()
        self.where.since = time.monotonic()
        status = "complete"
        try:
            self.loop()
            self.send("bye")  # every policy is in: the modules may go while the world writes
        except KeyboardInterrupt:  # the modules are being stopped too: no policies to wait for
            status = "interrupted"
            self._abort("the world server was interrupted", collect=False)
            raise
        except WorldError as err:
            status = f"failed: {err}"
            self._abort(str(err))
            raise
        finally:
            summary = self._write(status)
        self._linger(5.0)  # the modules hear the last word before the session closes
        self.loop()
        return summary

    def transition(self, now: float) -> None:
        """Every transition of the world, in one place (the module docstring lists them)."""
        w = self.where
        phase = w.phase
        if phase in NEEDS_EVERYONE and self.lost:
            self._recover(sorted(self.lost))
        elif phase is Phase.ASSEMBLING:
            if self.ready >= self.everyone:
                self._begin(w.e)
            else:
                self._check_assembly(now)
                if now >= self.hello_at and (self.alive >= self.everyone or
                                             now >= w.since + self.assembly.timeout / 2):
                    self._hello(now)
        elif phase is Phase.STEP:
            if len(self.acts) == self.n or now >= self.clock.asked + self.deadline:
                self._arbitrate()
            else:
                self._ask_again(now, "obs")
        elif phase is Phase.ENDING:
            if len(self.dones) == self.n:
                self._record_episode()
                self._begin(w.e + 1)
            elif now >= w.since + self.timeout:
                self._replay(f"{ids(self.everyone - set(self.dones))} did not finish "
                             f"episode {w.e} within {self.timeout:g} s")
            else:
                self._ask_again(now, "end")
        elif phase is Phase.POLICIES:
            if len(self.thetas) == self.n:
                self.to(Phase.DONE)
            elif now >= w.since + self.timeout:
                self._replay(f"{ids(self.everyone - set(self.thetas))} sent no policy "
                             f"within {self.timeout:g} s")
        elif phase is Phase.ABORTING:
            if self.there <= set(self.thetas) or now >= w.since + ABORT_WAIT:
                self._linger(self.linger_for)
        elif phase is Phase.LINGERING:
            if not self.alive or now >= self.linger_until:
                self.to(Phase.DONE)

    def wake(self, now: float) -> float | None:
        w = self.where
        if w.phase is Phase.DONE:
            return None
        if w.phase is Phase.ASSEMBLING:  # the next hello (with tokens missing, from half
            # the assembly's timeout on: the modules there say ready, the silent ones not)
            return max(self.hello_at, w.since + self.assembly.timeout / 2) \
                if self.alive < self.everyone else self.hello_at
        if w.phase is Phase.STEP:
            return min(self.clock.asked + self.deadline, self.resend.next_at())
        if w.phase is Phase.LINGERING:
            return self.linger_until
        if w.phase is Phase.ABORTING:
            return w.since + ABORT_WAIT
        return min(w.since + self.timeout, self.resend.next_at())

    @property
    def resend(self) -> Resend:
        """The timer of what the world asks in this phase: obs in a step, end after it."""
        return self.timers["obs" if self.where.phase is Phase.STEP else "end"]

    def _ask_again(self, now: float, kind: str) -> None:
        """Ask again the modules whose answer has not come in time."""
        for i in self.resend.due(now):
            self.again(self.asked[i], kind)



    def _hello(self, now: float) -> None:
        """Be ready for episode e in generation g: said once every module's token is
        there, so that every module, its inbox declared before its token, hears everyone's
        first ping (one ping each, not a storm while the others come: N squared pings of
        N receivers starved a 2-core host). Again, less and less often, for one lost. With
        tokens still missing at half the assembly's timeout, said anyway: who answers is
        reached, and the failure can name the silent ones."""
        w = self.where
        self.send("hello", e=w.e, g=w.g)
        self.hello_at = now + self.hello_every
        self.hello_every = min(self.hello_every * 1.5, HELLO_MAX)

    def _linger(self, seconds: float) -> None:
        """LINGERING: until every module's token has gone, for ``seconds`` at most."""
        self.linger_until = time.monotonic() + seconds
        self.to(Phase.LINGERING)

    # --- assembling, and going back -----------------------------------------------------

    def _check_assembly(self, now: float) -> None:
        """Missing tokens after the assembly's timeout end the run, naming the modules lost:
        those, and those whose ready never came (behind a cut link, Zenoh closes one
        session after another, each a lease apart: their tokens are there, but silent).
        Modules all there but not ready a --timeout later end it too."""
        timeout, missing = self.assembly.timeout, self.assembly.missing
        since = self.where.since
        gone = self.everyone - self.alive
        if gone and now >= since + timeout:
            silent = self.everyone - self.reached - gone
            why = f" (their tokens went: {ids(gone)}; silent: {ids(silent)})" if silent else ""
            raise WorldError(f"{ids(gone | silent)} {missing} within {timeout:g} s{why}")
        if not self.everyone - self.alive and now >= since + timeout + self.timeout:
            raise WorldError(f"{ids(self.everyone - self.ready)} did not get ready within "
                             f"{self.timeout:g} s")

    def _recover(self, modules: list[int]) -> None:
        """Modules left during episode e: everyone back to e, once they are back."""
        e = self.where.e
        for i in modules:
            self.books.restart(i, e, self.where.g + 1, "its liveliness token vanished")
        during, again = (f"episode {e}", f"episode {e} runs again") if e < self.cfg.episodes \
            else ("the end of the run", "everyone sends its policy again")
        self._go_back(f"{ids(modules)} left during {during}; waiting "
                      f"{self.rejoin_timeout:g} s for it to come back, then {again} "
                      f"(generation {self.where.g + 1})")

    def _replay(self, cause: str) -> None:
        """Episode e stalled with everyone there: everyone back to e at once."""
        e = self.where.e
        replays = self.books.replays
        forgers = self.books.forgers(e)
        if forgers:  # a stall behind a forger: it is the one to name
            cause += f"; {forgers}"
        if sum(r["episode"] == e for r in replays) >= MAX_REPLAYS:
            raise WorldError(f"{cause} ({MAX_REPLAYS} times)")
        replays.append({"episode": e, "generation": self.where.g + 1, "cause": cause})
        self._go_back(f"{cause}; episode {e} runs again (generation {self.where.g + 1})")

    def _go_back(self, why: str) -> None:
        """A new generation: the attempt at e is dropped, and everyone goes back to e; the
        world's stream goes back to where it was when e began."""
        self.log.warning(f"world: {why}")
        self.world_rng.bit_generator.state = self.start.stream
        self.lost.clear()
        for timer in self.timers.values():
            timer.clear()
        self.thetas.clear()  # any sent belong to the attempt dropped
        self.theta_bytes.clear()
        self.ready, self.reached = set(), set()
        self.assembly = Assembly(self.rejoin_timeout, "did not come back")
        self.to(Phase.ASSEMBLING, g=self.where.g + 1)
        self.hello_at, self.hello_every = 0.0, HELLO_EVERY

    # --- an episode ---------------------------------------------------------------------

    def _begin(self, e: int) -> None:
        """Episode e's first step (or, at e = E, the policies)."""
        if self.rec.bar is None:  # the swarm is there: the run's clock starts
            self.rec.start(not self.files.quiet)
            self.t0 = time.perf_counter()
        self.start = Start(e, self.world_rng.bit_generator.state)
        if e == self.cfg.episodes:
            self.to(Phase.POLICIES, e=e)
            return
        if self.every and e % self.every == 0:
            self._checkpoint()
        cfg = self.cfg
        self.ep = Episode(cfg, self.cond, self.scheme,
                          streams.orders(self.world_rng, self.n, cfg.steps), *rates(cfg, e))
        self.taken = {k: v for k, v in self.taken.items() if k[0] == e - 1}
        self.clock = Clock(since=time.perf_counter())  # the steps begin
        self.to(Phase.STEP, e=e, t=0)
        self._observe()

    def _observe(self) -> None:
        """obs(t) to every module: its observation, and what its last move did."""
        ep, w = self.ep, self.where
        t0 = time.perf_counter()
        obs = ep.observe()
        self.acts = {}
        e, g, t, links = w.e, w.g, w.t, ep.links
        # as Python's ints and bools at once, not a numpy scalar a field a module
        for i, (o, dx, missed) in enumerate(zip(obs.tolist(), ep.dx.tolist(),
                                                ep.missed.tolist())):
            self.asked[i] = self.send("obs", dst=i, e=e, g=g, t=t, o=o, dx=dx, missed=missed,
                                      links=links[i])
        self.books.phases.observe_and_send += time.perf_counter() - t0
        self.clock.asked = time.monotonic()
        self.resend.start(self.everyone, self.clock.asked)

    def _arbitrate(self) -> None:
        """Every action of step t is in, or its deadline passed: the moves; then obs(t + 1),
        or after the last step, end."""
        ep, w = self.ep, self.where
        t1 = time.perf_counter()
        self.books.phases.wait_for_actions += time.monotonic() - self.clock.asked
        self.resend.clear()
        self.taken[(w.e, w.t)] = set(self.acts)
        taken = [-1] * self.n
        for i, a in self.acts.items():
            taken[i] = a
        acts = np.array(taken, dtype=np.int64)
        late = sorted(self.everyone - set(self.acts))
        if late:
            self.books.missed += len(late)
            self.log.warning(f"world: {ids(late)} missed the action deadline "
                             f"({self.deadline:g} s) at episode {w.e} step {w.t}; they stay "
                             f"where they are")
        before, obs = ep.before, ep.obs
        moved = ep.step(w.t, acts)
        step = Step(w.e, w.g, w.t, before, ep.lat.pos, obs, acts, ep.orders[w.t], moved)
        for o in self.observers:
            o.step(step)
        self.books.phases.arbitrate += time.perf_counter() - t1
        if w.t + 1 < self.cfg.steps:
            self.to(Phase.STEP, t=w.t + 1)
            self._observe()
        else:
            self._end()

    def _end(self) -> None:
        """end to every module: its local reward, its last outcome, its final links."""
        ep, w = self.ep, self.where
        ep.step_s = time.perf_counter() - self.clock.since
        self.books.step_time += ep.step_s
        local, mean, links = ep.end()
        self.dones = {}
        self.clock.since = time.perf_counter()  # the end goes out
        for i, (R, dx, missed) in enumerate(zip(local.astype(float).tolist(), ep.dx.tolist(),
                                                ep.missed.tolist())):
            self.asked[i] = self.send("end", dst=i, e=w.e, g=w.g, R=R, mean=mean, dx=dx,
                                      missed=missed, links=links[i])
        self.to(Phase.ENDING)
        self.resend.start(self.everyone, time.monotonic())

    def _record_episode(self) -> None:
        ep, w = self.ep, self.where
        used = np.array([self.dones[i].R for i in range(self.n)])
        rounds = max(d.rounds for d in self.dones.values())  # the last to finish's
        self.books.end_time += time.perf_counter() - self.clock.since
        self.books.end_rounds += rounds - self.cond.step_exchanges * self.cfg.steps
        ended = Ended(w.e, w.g, ep.lat.pos, ep.local, used, ep.alpha, ep.beta, rounds,
                      [self.dones[i].rounds for i in range(self.n)], self._restarts(),
                      1e3 * ep.step_s / self.cfg.steps,
                      self.wall0 + time.perf_counter() - self.t0)
        for o in self.observers:
            o.episode(ended)

    def _restarts(self) -> list[int]:
        """Each module's restarts so far, by id."""
        restarts = [0] * self.n
        for r in self.books.restarts:
            restarts[r["module"]] += 1
        return restarts

    # --- the end of the run ---------------------------------------------------------------

    def _abort(self, reason: str, collect: bool = True) -> None:
        """Stop the modules; keep the policies of those that answer (``collect``)."""
        import zenoh
        self.there = set(self.alive) if collect else set()  # policies may come after tokens
        self.to(Phase.ABORTING)
        self.linger_for = 2.0 if collect else 0.5
        try:
            self.send("abort", reason=reason)
            self.loop()
        except zenoh.ZError as e:  # the session is going: what the world has is written
            self.log.warning(f"world: could not tell the modules the run stopped: {e}")

    def _write(self, status: str) -> dict:
        wall = self.wall0 + time.perf_counter() - self.t0
        self._checkpoint(wall)
        for o in self.observers:
            o.close()
        self.rec.close()
        theta = self._thetas() if self.thetas else None
        modules = {j: t.books for j, t in self.thetas.items()}
        sent = [self.bus.traffic, *(b.get("traffic", {}) for b in modules.values()),
                {"theta": [len(self.theta_bytes), sum(self.theta_bytes.values())]}]
        return self.rec.finish(wall, theta, condition=self.cfg.condition, engine="swarm",
                               status=status, traffic=traffic(sent), **self.books.summary(
                                   self.rec.done, self.cfg.steps, self.tally, modules))

    def _checkpoint(self, wall: float | None = None) -> None:
        """Everything the world needs to go on from the start of the episode under way."""
        e, state = self.start.e, self.start.stream
        if wall is None:
            wall = self.wall0 + time.perf_counter() - self.t0
        ck.Checkpoint(e, self.cfg.to_dict(), {
            "run": self.run_id, "g": self.where.g, "world": state,
            "outputs": self.rec.offsets(), "trace": self.trace, "wall_time": wall,
            **self.books.meta(self.tally)}).save(self.out / ck.NAME)

    def _thetas(self) -> np.ndarray:
        """The policies heard; NaN for a module that sent none."""
        out = np.full((self.n, 256, 9), np.nan)
        for i, m in self.thetas.items():
            out[i] = floats(m.theta).reshape(256, 9)
        return out

    # --- the handlers: each records what arrived, or refuses it (BadMessage) ------------
    # None changes the flow, which ``transition`` decides. A message of an older generation
    # is late: dropped, and counted apart. A copy of one taken already (a module sent it
    # again, its POKE or its ANSWER) is a duplicate: dropped, and counted as one, not as bad.

    def on_query(self, query) -> None:
        self.bus.reply(query, self.keys.config, encode(
            "config", self.run_id, config=self.cfg.to_dict(), deadline=float(self.deadline),
            timeout=float(self.timeout), checkpoint_every=int(self.every),
            keys=self.verify_keys))

    def on_alive(self, key: str, alive: bool) -> None:
        i = self.keys.module_of_token(key)
        if i is None or i >= self.n:  # not a module of this run
            return
        w = self.where
        if alive:
            self.alive.add(i)
            return
        self.alive.discard(i)
        self.ready.discard(i)  # a new process must say ready again
        self.reached.discard(i)
        if w.phase in NEEDS_EVERYONE and not (w.phase is Phase.POLICIES and i in self.thetas):
            self.lost.add(i)
        elif w.phase is Phase.ASSEMBLING:
            self.books.restart(i, w.e, w.g, "its liveliness token vanished while the swarm "
                                            "assembled")

    def _on_ready(self, m, src):
        w = self.where
        if w.phase is not Phase.ASSEMBLING or (m.e, m.g) != (w.e, w.g):
            self.tally.late += 1  # a ready for an earlier hello
            return
        self.reached.add(src)
        if set(m.heard) | {src} == self.everyone:
            self.ready.add(src)
        if m.cause:
            self.books.cause_of_restart(src, m.cause)

    def _answered(self, src: int) -> bool:
        """Module src answered the world's last request to it: its timer stops. False when
        none was armed (the answer came before, and this is its copy)."""
        took = self.resend.answered(src, time.monotonic())
        if took:
            self.tally.recovered(took)
        return took is not None

    def _on_act(self, m, src):
        w, e, t = self.where, m.e, m.t
        if m.g != w.g:
            self.tally.late += 1  # of a generation dropped
        elif w.phase is Phase.STEP and (e, t) == (w.e, w.t):
            if src in self.acts and self.acts[src] != m.a:
                raise BadMessage(f"a second action for episode {e} step {t}")
            if src in self.acts:
                self.tally.duplicate("act")
                return
            self.acts[src] = m.a
            self._answered(src)
        elif src in self.taken.get((e, t), ()):
            self.tally.duplicate("act")  # taken already: a copy, sent again
        elif (e == w.e and (t < w.t or w.phase is not Phase.STEP)) or e == w.e - 1:
            self.tally.late += 1  # after its deadline: already counted as missed
        else:
            raise BadMessage(f"an action for episode {e} step {t} during episode {w.e} "
                             f"step {w.t}")

    def _on_ended(self, m, src):
        w = self.where
        if m.g != w.g:
            self.tally.late += 1
        elif m.e > w.e:
            raise BadMessage(f"episode {m.e} ended during episode {w.e}")
        elif not (m.e == w.e and w.phase is Phase.ENDING and src not in self.dones
                  and self._answered(src)):
            self.tally.duplicate("ended")

    def _on_done(self, m, src):
        w = self.where
        if m.g != w.g:
            self.tally.late += 1
        elif m.e < w.e or (m.e == w.e and src in self.dones and self.dones[src] == m):
            self.tally.duplicate("done")  # sent again, its end having come twice
        elif m.e != w.e or w.phase is not Phase.ENDING:
            raise BadMessage(f"episode {m.e} done during episode {w.e}")
        elif src in self.dones:
            raise BadMessage("a second done")
        else:
            self.dones[src] = m
            self._answered(src)

    def _on_theta(self, m, src):
        w = self.where
        aborting = w.phase is Phase.ABORTING
        if m.g != w.g and not aborting:
            self.tally.late += 1  # sent before everyone went back to an episode
            return
        if src in self.thetas and self.thetas[src] == m:
            self.tally.duplicate("theta")
            return
        E = self.cfg.episodes
        # after the last episode's end, or after everyone went back to the end of the run
        last = (w.e == E - 1 and w.phase is Phase.ENDING) or w.e == E
        if not (aborting or last) or src in self.thetas:
            raise BadMessage("a policy before the end of the run, or a second one")
        self.thetas[src] = m
        self.theta_bytes[src] = self.size  # its own books cannot count it
        self._answered(src)

    def _on_status(self, m, src):
        """Module src's books after its update of episode m.e: for the recording only."""
        if self.rec.rerun:
            self.rec.rerun.status(src, m.e, bad=m.bad, late=m.late, resent=m.resent)

    def _on_report(self, m, src):
        """Module src dropped a record that module m.forger sent as module
        m.origin's, with a signature that is not the origin's."""
        if self.books.forgery(m.forger, m.origin, src, m.e):
            self.log.warning(f"world: module {src} reports that module {m.forger} sent a "
                             f"record of module {m.origin} that module {m.origin} did "
                             f"not sign (episode {m.e})")
