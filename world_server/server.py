"""The world server: the one process that owns the lattice. It stands for physics only.

Each timestep it publishes every module's observation on that module's key,
collects the actions (each within the deadline), and arbitrates with the
lattice's rules in the world's random order. Each module then hears its
displacement and, when an agreement follows, who it is linked to (its lattice
neighbours, or its pairwise partners); after the last step, its local reward.
Agreement itself, and deciding when it has converged, belong to the modules: the
world sees none of it. Only the paper's idealised baselines (``common-reward``,
``centralized``) are handed the true mean, by definition. When every module has
updated, the next episode starts. It writes the same files as ``swarm sim``.

Faults: when a module dies during an episode, the world drops the episode, waits
for the module to come back (``rejoin_timeout``), sends everyone back to the start
of that episode (a new generation) and runs it again: every module starts it from
its own saved state, the world from its stream's state, so the run stays the one
it would have been. An episode that has not ended ``timeout`` after its end, with
every module there (a message lost, a module that hung), runs again the same way.
It writes a checkpoint every ``checkpoint_every`` episodes and when it stops;
``resume`` goes on from one.
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from agreeswarm import checkpoint as ck
from agreeswarm import streams
from agreeswarm.agreement import exchange_table, mean_of
from agreeswarm.bus import PROTOCOL, BadMessage, Bus, Keys, encode, floats, new_run_id
from agreeswarm.bus import collided, peer_listen, session_config, use_lean_runtime
from agreeswarm.conditions import condition
from agreeswarm.config import RunConfig
from agreeswarm.endpoint import Endpoint, EndpointError, open_session
from agreeswarm.gaps import rates
from agreeswarm.lattice import Lattice, local_rewards, start_positions
from agreeswarm.outputs import RunRecorder, write_config
from agreeswarm.schemes import scheme

HELLO_EVERY = 0.1  # seconds, while the swarm assembles


class WorldError(EndpointError):
    """The run cannot go on; the message says why (and names the modules)."""


class ModuleLost(Exception):
    """A module's liveliness token vanished while the run needs it."""

    def __init__(self, module: int):
        self.module = module


class Stalled(Exception):
    """Every module is there, but some did not finish the episode in time: a message
    was lost, or a module hung. The episode can run again, as after a restart."""


MAX_REPLAYS = 3  # of one episode; a stall that comes back each time is not transient


def _ids(ids) -> str:
    ids = sorted(ids)
    return ("module " if len(ids) == 1 else "modules ") + ", ".join(map(str, ids))


class WorldServer(Endpoint):
    HANDLERS = {"ready": "_on_ready", "act": "_on_act", "done": "_on_done",
                "theta": "_on_theta"}
    ACCEPTS = ("world",)
    Error = WorldError

    def __init__(self, bus: Bus, cfg: RunConfig, out: Path, *, trace: bool = False,
                 progress: bool = True, deadline: float = 5.0, timeout: float = 60.0,
                 endpoint: str = "", rejoin_timeout: float = 60.0, checkpoint_every: int = 10,
                 resume: ck.Checkpoint | None = None):
        super().__init__(bus, "world", timeout)
        self.cfg = cfg.resolved()
        self.cond, self.scheme = condition(self.cfg.condition), scheme(self.cfg.agreement)
        self.out, self.trace, self.progress = Path(out), trace, progress
        self.deadline, self.endpoint = deadline, endpoint
        self.rejoin_timeout, self.every, self.resumed = rejoin_timeout, checkpoint_every, resume
        self.n = self.cfg.modules
        self.run_id = resume.meta["run"] if resume else new_run_id()
        self.g = resume.meta["g"] + 1 if resume else 0  # the generation under way
        self.restarts: list[dict] = resume.meta["restarts"] if resume else []
        self.replays: list[dict] = resume.meta.get("replays", []) if resume else []
        self.alive: set[int] = set()
        self.ready: set[int] = set()
        self.running = False
        self.aborting = False
        self.e = -1
        self.t = -1
        self.acts: dict[int, int] = {}
        self.phases = [0.0, 0.0, 0.0]  # of the timesteps: send, wait for actions, arbitrate
        self.dones: dict[int, dict] = {}
        self.thetas: dict[int, dict] = {}
        if resume:
            c = resume.meta["counts"]
            self.missed, self.step_time = c["missed"], c["step_time"]
            self.end_time, self.end_rounds = c.get("end_time", 0.0), c.get("end_rounds", 0)
            self.bad.counts, self.bad.late = dict(c["bad"]), c["late"]
        else:
            self.missed, self.step_time, self.end_time, self.end_rounds = 0, 0.0, 0.0, 0

    # --- the run ------------------------------------------------------------------------

    def run(self) -> dict:
        """Assemble the swarm, run every episode, write the outputs; return the summary."""
        cfg, k = self.cfg, self.keys
        warm_up()
        rec = RunRecorder(self.out, cfg.episodes, trace=self.trace, label=f"{cfg.condition} ",
                          title=f"{cfg.condition}, {cfg.modules} modules, T={cfg.steps} (swarm)",
                          resume=(self.resumed.episode, self.resumed.meta["outputs"])
                          if self.resumed else None)
        write_config(self.out, cfg.to_dict(), engine="swarm", swarm=k.name,
                     endpoint=self.endpoint, protocol=PROTOCOL)
        self.bus.serve(k.config)
        self.bus.subscribe(k.world_inbox)
        self.bus.watch(k.alive_modules)
        self.bus.token(k.alive_world)
        world_rng = streams.world(cfg.seed)
        e = rec.done
        if self.resumed:
            world_rng.bit_generator.state = self.resumed.meta["world"]
        self.start = (e, world_rng.bit_generator.state)  # the episode under way, as it began
        theta, status = None, "complete"
        wall0 = self.resumed.meta["wall_time"] if self.resumed else 0.0
        t0 = time.perf_counter()
        try:
            self._assemble(e, self.timeout, "did not appear")
            rec.start(self.progress)
            t0 = time.perf_counter()
            while e < cfg.episodes:
                self.start = (e, world_rng.bit_generator.state)
                if self.every and e % self.every == 0:
                    self._checkpoint(rec, wall0 + time.perf_counter() - t0)
                try:
                    rec.episode(e, *self._episode(e, world_rng, rec.trace))
                    e += 1
                except (ModuleLost, Stalled) as fault:
                    world_rng.bit_generator.state = self.start[1]
                    if rec.trace:
                        rec.trace.drop()
                    self._run_again(e, fault)
            self.start = (e, world_rng.bit_generator.state)
            while theta is None:
                try:
                    theta = self._collect_thetas()
                except (ModuleLost, Stalled) as fault:  # a policy not in: back to the end
                    self._run_again(e, fault)
        except KeyboardInterrupt:  # the modules are being stopped too: no policies to wait for
            status = "interrupted"
            theta = self._abort("the world server was interrupted", collect=False)
            raise
        except WorldError as err:
            status = f"failed: {err}"
            theta = self._abort(str(err))
            raise
        finally:
            wall = wall0 + time.perf_counter() - t0
            self._checkpoint(rec, wall)
            rec.close()
            summary = rec.finish(wall, theta, condition=cfg.condition, engine="swarm",
                                 status=status, **self._counts(rec.done))
        self.put(k.bye, "bye")
        self._linger(5.0)
        return summary

    def _checkpoint(self, rec: RunRecorder, wall: float) -> None:
        """Everything the world needs to go on from the start of the episode under way."""
        e, state = self.start
        ck.Checkpoint(e, self.cfg.to_dict(), {
            "run": self.run_id, "g": self.g, "world": state, "outputs": rec.offsets(),
            "trace": self.trace, "restarts": self.restarts, "replays": self.replays,
            "wall_time": wall,
            "counts": {"missed": self.missed, "step_time": self.step_time,
                       "end_time": self.end_time, "end_rounds": self.end_rounds,
                       "bad": dict(self.bad.counts), "late": self.bad.late},
        }).save(self.out / ck.NAME)

    def _linger(self, seconds: float) -> None:
        """Let the modules hear the last word before this session closes: wait (a while)
        until they have gone."""
        limit = time.monotonic() + seconds
        self.running = False
        while self.alive and time.monotonic() < limit:
            try:
                self.wait(lambda: not self.alive, timeout=limit - time.monotonic())
            except (WorldError, BadMessage):
                pass

    def _counts(self, episodes: int) -> dict:
        modules = {str(j): t["bad"] for j, t in sorted(self.thetas.items()) if t["bad"]}
        total = self.bad.total + sum(sum(v.values()) for v in modules.values())
        steps = max(episodes * self.cfg.steps, 1)
        return {
            "bad_messages": {"total": total, "world": dict(self.bad.counts),
                             "modules": modules},
            "late_messages": self.bad.late,
            "missed_actions": self.missed,
            "mean_step_ms": round(1e3 * self.step_time / steps, 4),
            # where a timestep's time goes, as the world sees it
            "step_phases_ms": {k: round(1e3 * v / steps, 4) for k, v in
                               zip(("observe_and_send", "wait_for_actions", "arbitrate"),
                                   self.phases)},
            # from the episode's end to every module's update: agreement, and the update
            "mean_end_ms": round(1e3 * self.end_time / max(episodes, 1), 4),
            "mean_round_ms": round(1e3 * self.end_time / self.end_rounds, 4)
            if self.end_rounds else None,
            "restarts": self.restarts,
            "replays": self.replays,
        }

    def _assemble(self, e: int, timeout: float, missing: str) -> None:
        """Say hello (episode e, generation g) until every module's token is there and
        each says it is ready for it: back at the start of e, hearing all the others.
        The modules that are there go back at once; those missing get ``timeout``."""
        everyone = set(range(self.n))
        self.running, self.ready, self.e = False, set(), e
        t0 = time.monotonic()
        next_hello = 0.0
        while self.ready < everyone:
            now = time.monotonic()
            if everyone - self.alive and now >= t0 + timeout:
                raise WorldError(f"{_ids(everyone - self.alive)} {missing} within "
                                 f"{timeout:g} s")
            if not everyone - self.alive and now >= t0 + timeout + self.timeout:
                raise WorldError(f"{_ids(everyone - self.ready)} did not get ready within "
                                 f"{self.timeout:g} s")
            if now >= next_hello:
                self.put(self.keys.hello, "hello", e=e, g=self.g)
                next_hello = now + HELLO_EVERY
            item = self.bus.next(max(0.0, next_hello - time.monotonic()))
            if item is not None:
                self.handle(item)
        self.running = True

    def _run_again(self, e: int, fault: ModuleLost | Stalled) -> None:
        if isinstance(fault, ModuleLost):
            self._recover(e, fault.module)
        else:
            self._replay(e, str(fault))

    def _recover(self, e: int, module: int) -> None:
        """A module left during episode e: everyone back to e, once it is back."""
        self.restarts.append({"module": module, "episode": e, "generation": self.g + 1,
                              "cause": "its liveliness token vanished"})
        self._go_back(e, f"module {module} left during episode {e}; waiting "
                         f"{self.rejoin_timeout:g} s for it to come back, then episode {e} "
                         f"runs again (generation {self.g + 1})")

    def _replay(self, e: int, cause: str) -> None:
        """Episode e stalled with everyone there: everyone back to e at once."""
        if sum(r["episode"] == e for r in self.replays) >= MAX_REPLAYS:
            raise WorldError(f"{cause} ({MAX_REPLAYS} times)")
        self.replays.append({"episode": e, "generation": self.g + 1, "cause": cause})
        self._go_back(e, f"{cause}; episode {e} runs again (generation {self.g + 1})")

    def _go_back(self, e: int, why: str) -> None:
        """A new generation: the attempt at e is dropped, and everyone goes back to e."""
        self.g += 1
        self.thetas.clear()  # any sent belong to the attempt dropped
        self.log.warning(f"world: {why}")
        self._assemble(e, self.rejoin_timeout, "did not come back")

    def _episode(self, e: int, world_rng, trace):
        """One episode; returns what the run records of it."""
        cfg, k, n, cond, g = self.cfg, self.keys, self.n, self.cond, self.g
        T = cfg.steps
        alpha, beta = rates(cfg, e)
        start = start_positions(*cfg.shape)
        lat = Lattice(start, T, cfg.physics())
        orders = streams.orders(world_rng, n, T)
        dx, missed, links = np.zeros(n, dtype=np.int64), np.zeros(n, dtype=bool), [[]] * n
        self.e = e
        t_steps = time.perf_counter()
        clock = self.phases
        for t in range(T):
            t0 = time.perf_counter()
            obs = lat.observations()
            before = lat.pos.copy()
            self.t, self.acts = t, {}
            for i in range(n):
                self.put(k.obs(i), "obs", e=e, g=g, t=t, o=int(obs[i]), dx=int(dx[i]),
                         missed=bool(missed[i]), links=links[i])
            t1 = time.perf_counter()
            acts = self._collect_actions(e, t)
            t2 = time.perf_counter()
            moved = lat.step(acts, orders[t])
            if trace is not None:
                trace.step(e, t, before, obs, acts, orders[t], moved)
            dx, missed = lat.pos[:, 0] - before[:, 0], acts < 0
            if cond.step_exchanges:
                links = self._links(lat)
            t3 = time.perf_counter()
            clock[0] += t1 - t0  # observing and sending
            clock[1] += t2 - t1  # until every action is in
            clock[2] += t3 - t2  # arbitrating and the rest
        self.t = T
        self.step_time += time.perf_counter() - t_steps

        local = local_rewards(lat.pos, start)
        mean = float(mean_of(local)) if cond.needs_mean else None
        links = self._links(lat) if cond.agrees_at_end or cond.step_exchanges else [[]] * n
        self.dones = {}
        t_end = time.perf_counter()
        for i in range(n):
            self.put(k.end(i), "end", e=e, g=g, R=float(local[i]), mean=mean, dx=int(dx[i]),
                     missed=bool(missed[i]), links=links[i])
        self._wait_all(self.dones, f"did not finish episode {e}")
        used = np.array([self.dones[i]["R"] for i in range(n)])
        # the rounds of the module that finished last (MODEL.md)
        rounds = max(d["rounds"] for d in self.dones.values())
        self.end_time += time.perf_counter() - t_end
        self.end_rounds += rounds - cond.step_exchanges * T
        if trace is not None:
            trace.end(e, lat.pos, local, used)
        return local, used, alpha, beta, rounds

    def _links(self, lat: Lattice) -> list[list[int]]:
        """Each module's links for its scheme: neighbours, or pairwise partners."""
        table, counts = exchange_table(lat.grid, lat.ox, lat.pos, self.scheme.links,
                                       lat.phys.connectivity == 8)
        return [table[i, :counts[i]].tolist() for i in range(self.n)]

    def _collect_actions(self, e: int, t: int) -> np.ndarray:
        n = self.n
        limit = time.monotonic() + self.deadline
        while len(self.acts) < n:
            left = limit - time.monotonic()
            if left <= 0:
                break  # the ones missing stay where they are
            item = self.bus.next(left)
            if item is not None:
                self.handle(item)
        acts = np.full(n, -1, dtype=np.int64)
        for i, a in self.acts.items():
            acts[i] = a
        late = sorted(set(range(n)) - set(self.acts))
        if late:
            self.missed += len(late)
            self.log.warning(f"world: {_ids(late)} missed the action deadline "
                             f"({self.deadline:g} s) at episode {e} step {t}; they stay where "
                             f"they are")
        self.t = t + 0.5  # between steps: an action for t now is late
        return acts

    def _collect_thetas(self) -> np.ndarray:
        self._wait_all(self.thetas, "sent no policy")
        return self._thetas()

    def _wait_all(self, heard: dict, missing: str) -> None:
        """Until every module is in ``heard``; after the timeout, with every module
        there, the attempt has stalled (Stalled names those missing)."""
        everyone = set(range(self.n))
        try:
            self.wait(lambda: len(heard) == self.n,
                      fail=lambda: f"{_ids(everyone - set(heard))} {missing} within "
                                   f"{self.timeout:g} s")
        except WorldError as err:
            raise Stalled(str(err)) from None

    def _thetas(self) -> np.ndarray:
        """The policies heard; NaN for a module that sent none."""
        out = np.full((self.n, 256, 9), np.nan)
        for i, m in self.thetas.items():
            out[i] = floats(m["theta"]).reshape(256, 9)
        return out

    # --- the bus ----------------------------------------------------------------------

    def _abort(self, reason: str, collect: bool = True) -> np.ndarray | None:
        """Stop the modules; keep the policies of those that answer (``collect``)."""
        self.aborting, self.running = True, False
        try:
            self.put(self.keys.abort, "abort", reason=reason)
            there = set(self.alive) if collect else set()  # policies may come after tokens go
            try:
                self.wait(lambda: there <= set(self.thetas), timeout=3.0)
            except WorldError:
                pass
            self._linger(2.0 if collect else 0.5)
        except Exception:
            pass
        return self._thetas() if self.thetas else None

    def on_query(self, query) -> None:
        self.bus.reply(query, self.keys.config, encode(
            "config", self.run_id, config=self.cfg.to_dict(), deadline=float(self.deadline),
            timeout=float(self.timeout), checkpoint_every=int(self.every)))

    def on_alive(self, key: str, alive: bool) -> None:
        i = self.keys.module_of_token(key)
        if i is None:
            return
        if alive:
            self.alive.add(i)
        else:
            self.alive.discard(i)
            self.ready.discard(i)  # a new process must say ready again
            if self.running and not self.aborting and i not in self.thetas:
                raise ModuleLost(i)
            if not self.running and not self.aborting:  # while the swarm (re)assembles
                self.restarts.append({"module": i, "episode": self.e, "generation": self.g,
                                      "cause": "its liveliness token vanished while the "
                                               "swarm assembled"})

    def _on_ready(self, m, src):
        if self.running or (m["e"], m["g"]) != (self.e, self.g):
            self.bad.late += 1  # a ready for an earlier hello
            return
        self.ready.add(src)
        if m["cause"]:
            for r in reversed(self.restarts):
                if r["module"] == src:
                    r["cause"] = m["cause"]
                    break

    def _on_act(self, m, src):
        e, t = m["e"], m["t"]
        if m["g"] != self.g:
            self.bad.late += 1  # of a generation dropped
        elif e == self.e and t == self.t:
            if src in self.acts:
                raise BadMessage(f"a second action for episode {e} step {t}")
            self.acts[src] = m["a"]
        elif (e == self.e and t < self.t) or e == self.e - 1:
            self.bad.late += 1  # after its deadline: already counted as missed
        else:
            raise BadMessage(f"an action for episode {e} step {t} during episode {self.e} "
                             f"step {self.t}")

    def _on_done(self, m, src):
        if m["g"] != self.g:
            self.bad.late += 1
            return
        if m["e"] != self.e or self.t != self.cfg.steps:
            raise BadMessage(f"episode {m['e']} done during episode {self.e}")
        if src in self.dones:
            raise BadMessage("a second done")
        self.dones[src] = m

    def _on_theta(self, m, src):
        if m["g"] != self.g and not self.aborting:
            self.bad.late += 1  # sent before everyone went back to an episode
            return
        E = self.cfg.episodes
        # after the last episode's end, or after everyone went back to the end of the run
        last = (self.e == E - 1 and self.t == self.cfg.steps) or self.e == E
        if not (self.aborting or last) or src in self.thetas:
            raise BadMessage("a policy before the end of the run, or a second one")
        self.thetas[src] = m


def warm_up() -> None:
    """Load the compiled rules now, not in the first episode's critical path."""
    lat = Lattice(start_positions(2, 1), 1)
    lat.step(np.zeros(2, dtype=np.int64), np.arange(2))
    lat.observations(), local_rewards(lat.pos, lat.pos), mean_of(np.zeros(2))
    for links in (0, 1):
        exchange_table(lat.grid, lat.ox, lat.pos, links, False)


def run_world(cfg: RunConfig, out: Path, *, name: str, connect: str | None, listen: str | None,
              trace: bool, progress: bool, deadline: float, timeout: float,
              rejoin_timeout: float, checkpoint_every: int,
              resume: ck.Checkpoint | None = None, credentials: str | None = None,
              user_config: str | None = None) -> dict:
    """Open the session (a router when ``listen``, else a client of ``connect``) and run.
    With ``credentials`` (the world's, a closed swarm), a client of the router; or, as
    the router itself, the one that checks everyone's."""
    import logging

    from agreeswarm import security
    auth = security.load(credentials, "world") if credentials else None
    clash: list[str] = []
    try:
        if listen:
            conf = session_config("router", listen=[listen], security=auth,
                                  user_config=user_config, collisions=clash)
            what = f"listen on {listen}"
        else:  # not the router: a lean runtime (a router carries everyone's messages)
            use_lean_runtime()
            mode = "client" if auth else "peer"
            conf = session_config(mode, connect=[connect], listen=[] if auth else
                                  peer_listen(connect), security=auth,
                                  user_config=user_config, collisions=clash)
            what = f"connect to {connect}"
        session = open_session(conf, what, connect=connect if auth else None, who="the world")
    except (EndpointError, ValueError) as e:
        raise WorldError(str(e)) from None
    for key in clash:
        logging.getLogger("agreeswarm").warning(f"swarm world: {collided(key)}")
    with session:
        b = Bus(session, Keys(name))
        try:
            return WorldServer(b, cfg, out, trace=trace, progress=progress, deadline=deadline,
                               timeout=timeout, endpoint=listen or connect,
                               rejoin_timeout=rejoin_timeout, checkpoint_every=checkpoint_every,
                               resume=resume).run()
        finally:
            b.close()
