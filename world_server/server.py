"""The world server: the one process that owns the lattice and runs the episodes.

Each timestep it publishes every module's observation on that module's key,
collects the actions (each within the deadline), and arbitrates with the
lattice's rules in the world's random order. After every step each module hears
its displacement and its neighbours; after the last one, its local reward. For
the conditions that agree at the end of an episode, the world watches every
round's rewards and names the last round by MODEL.md's rule. When every module
has updated, the next episode starts. It writes the same files as ``swarm sim``.

The wire format is in ``agreeswarm/bus.py``; the rules are the lattice's,
``is_last_round`` and ``mean_of``: nothing here reimplements one.
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from agreeswarm import streams
from agreeswarm.agreement import is_last_round
from agreeswarm.bus import (LEAD, PROTOCOL, REPORT_EVERY, BadCounter, BadMessage, Bus, Keys,
                            deliver, encode, floats, new_run_id, peer_listen,
                            session_config)
from agreeswarm.config import RunConfig
from agreeswarm.agreement import mean_of
from agreeswarm.gaps import rates
from agreeswarm.conditions import TABLE as _C
STEP_EXCHANGES = 2
AGREE_EACH_STEP = {n for n, c in _C.items() if c.step_exchanges}
AGREE_AT_END = {n for n, c in _C.items() if c.agrees_at_end}
MEAN_REWARD = {n for n, c in _C.items() if c.needs_mean}
from agreeswarm.lattice import Lattice, local_rewards, start_positions
from agreeswarm.outputs import RunRecorder, write_config

HELLO_EVERY = 0.1  # seconds, while the swarm assembles


class WorldError(RuntimeError):
    """The run cannot go on; the message says why (and names the modules)."""


def log(text: str) -> None:
    sys.stderr.write(text + "\n")
    sys.stderr.flush()


def _ids(ids) -> str:
    ids = sorted(ids)
    return ("module " if len(ids) == 1 else "modules ") + ", ".join(map(str, ids))


class WorldServer:
    def __init__(self, bus: Bus, cfg: RunConfig, out: Path, *, trace: bool = False,
                 progress: bool = True, deadline: float = 5.0, timeout: float = 60.0,
                 endpoint: str = ""):
        self.bus, self.keys = bus, bus.keys
        self.cfg = cfg.resolved()
        self.out, self.trace, self.progress = Path(out), trace, progress
        self.deadline, self.timeout, self.endpoint = deadline, timeout, endpoint
        self.n = self.cfg.modules
        self.run_id = new_run_id()
        self.bad = BadCounter("world", log)
        self.alive: set[int] = set()
        self.ready: set[int] = set()
        self.running = False
        self.e = -1
        self.t = -1
        self.acts: dict[int, int] = {}
        self.reports: dict[int, dict[int, float]] = {}  # round -> module -> reward
        self.decided = 0  # rounds decided in the agreement under way
        self.agreeing = False
        self.finished: tuple[int, int] | None = None  # (episode, last round)
        self.dones: dict[int, float] = {}
        self.thetas: dict[int, dict] = {}
        self.missed = 0
        self.step_time = 0.0
        self.agree_time = 0.0
        self.agree_rounds = 0

    # --- the run ------------------------------------------------------------------------

    def run(self) -> dict:
        """Assemble the swarm, run every episode, write the outputs; return the summary."""
        cfg, k = self.cfg, self.keys
        warm_up()
        write_config(self.out, cfg.to_dict(), engine="swarm", swarm=k.name,
                     endpoint=self.endpoint, protocol=PROTOCOL)
        self.bus.serve(k.config)
        self.bus.subscribe(k.world_inbox)
        self.bus.watch(k.alive_modules)
        self.bus.token(k.alive_world)
        rec = RunRecorder(self.out, cfg.episodes, trace=self.trace, label=f"{cfg.condition} ",
                          title=f"{cfg.condition}, {cfg.modules} modules, T={cfg.steps} (swarm)")
        theta = None
        status, t0 = "complete", time.perf_counter()
        try:
            self._assemble()
            rec.start(self.progress)
            t0 = time.perf_counter()
            world_rng = streams.world(cfg.seed)
            for e in range(cfg.episodes):
                local, used, rounds, alpha, beta = self._episode(e, world_rng, rec.trace)
                rec.episode(e, local, used, alpha, beta, rounds)
            theta = self._collect_thetas()
        except KeyboardInterrupt:
            status = "interrupted"
            self._abort("the world server was interrupted")
            raise
        except WorldError as e:
            status = f"failed: {e}"
            self._abort(str(e))
            raise
        finally:
            rec.close()
            summary = rec.finish(time.perf_counter() - t0, theta, condition=cfg.condition,
                                 engine="swarm", status=status, **self._counts(rec.done))
        self._put(k.bye, "bye")
        self._linger(5.0)
        return summary

    def _linger(self, seconds: float) -> None:
        """Let the modules hear the last word before this session closes: wait (a while)
        until they have gone."""
        limit = time.monotonic() + seconds
        self.running = False
        while self.alive and time.monotonic() < limit:
            try:
                self._wait_until(lambda: not self.alive, limit, lambda: "")
            except (WorldError, BadMessage):
                pass

    def _counts(self, episodes: int) -> dict:
        modules = {str(j): t["bad"] for j, t in sorted(self.thetas.items()) if t["bad"]}
        total = self.bad.total + sum(sum(v.values()) for v in modules.values())
        steps = max(episodes * self.cfg.steps, 1)
        rounds = max(self.agree_rounds, 1)
        return {
            "bad_messages": {"total": total, "world": dict(self.bad.counts),
                             "modules": modules},
            "late_messages": self.bad.late + sum(t["late"] for t in self.thetas.values()),
            "missed_actions": self.missed,
            "mean_step_ms": round(1e3 * self.step_time / steps, 4),
            "mean_round_ms": round(1e3 * self.agree_time / rounds, 4)
            if self.agree_rounds else None,
        }

    def _assemble(self) -> None:
        """Wait for every module's token, then until each has heard all the others."""
        everyone = set(range(self.n))
        limit = time.monotonic() + self.timeout
        self._wait_until(lambda: self.alive >= everyone, limit,
                         lambda: f"{_ids(everyone - self.alive)} did not appear within "
                                 f"{self.timeout:g} s")
        next_hello = 0.0
        while self.ready < everyone:
            now = time.monotonic()
            if now >= limit:
                raise WorldError(f"{_ids(everyone - self.ready)} did not get ready within "
                                 f"{self.timeout:g} s")
            if now >= next_hello:
                self._put(self.keys.hello, "hello")
                next_hello = now + HELLO_EVERY
            item = self.bus.next(min(next_hello, limit) - time.monotonic())
            if item is not None:
                self._handle(item)
        self.running = True

    def _episode(self, e: int, world_rng, trace):
        cfg, k, n = self.cfg, self.keys, self.n
        T = cfg.steps
        alpha, beta = rates(cfg, e)
        pairwise = cfg.agreement == "pairwise"
        step_agree = cfg.condition in AGREE_EACH_STEP
        start = start_positions(*cfg.shape)
        lat = Lattice(start, T)
        orders = streams.orders(world_rng, n, T)
        outcome = [{"dx": 0, "missed": False, "nbrs": [], "partners": []} for _ in range(n)]
        self.e = e
        t_steps = time.perf_counter()
        for t in range(T):
            obs = lat.observations()
            before = lat.pos.copy()
            self.t, self.acts = t, {}
            for i in range(n):
                self._put(k.obs(i), "obs", e=e, t=t, o=int(obs[i]), **outcome[i])
            acts = self._collect_actions(e, t)
            moved = lat.step(acts, orders[t])
            if trace is not None:
                trace.step(e, t, before, obs, acts, orders[t], moved)
            dx = lat.pos[:, 0] - before[:, 0]
            for i in range(n):
                outcome[i] = {"dx": int(dx[i]), "missed": bool(acts[i] < 0),
                              "nbrs": lat.neighbours(i),
                              "partners": lat.partners(i) if pairwise else []}
        self.t = T
        self.step_time += time.perf_counter() - t_steps

        local = local_rewards(lat.pos, start)
        mean = float(mean_of(local)) if cfg.condition in MEAN_REWARD \
            else None
        agree_end = cfg.condition in AGREE_AT_END
        if agree_end:  # ready for round reports before any module can send one
            self.agreeing, self.decided, self.reports = True, 0, {}
        self.dones = {}
        t_agree = time.perf_counter()
        for i in range(n):
            self._put(k.end(i), "end", e=e, R=float(local[i]), mean=mean, **outcome[i])
        rounds = 0
        if agree_end:
            rounds = self._verdicts(e, local)
            self.agree_time += time.perf_counter() - t_agree
            self.agree_rounds += rounds
        elif step_agree:
            rounds = STEP_EXCHANGES * T
        self._wait_until(lambda: len(self.dones) == n, time.monotonic() + self.timeout,
                         lambda: f"{_ids(set(range(n)) - set(self.dones))} did not finish "
                                 f"episode {e} within {self.timeout:g} s")
        used = np.array([self.dones[i] for i in range(n)])
        if trace is not None:
            trace.end(e, lat.pos, local, used)
        return local, used, rounds, alpha, beta

    def _collect_actions(self, e: int, t: int) -> np.ndarray:
        n = self.n
        limit = time.monotonic() + self.deadline
        while len(self.acts) < n:
            left = limit - time.monotonic()
            if left <= 0:
                break
            item = self.bus.next(left)
            if item is not None:
                self._handle(item)
        acts = np.full(n, -1, dtype=np.int64)
        for i, a in self.acts.items():
            acts[i] = a
        late = sorted(set(range(n)) - set(self.acts))
        if late:
            self.missed += len(late)
            log(f"world: {_ids(late)} missed the action deadline ({self.deadline:g} s) at "
                f"episode {e} step {t}; they stay where they are")
        self.t = t + 0.5  # between steps: an action for t now is late
        return acts

    def _verdicts(self, e: int, local: np.ndarray) -> int:
        """Watch each round's rewards and apply MODEL.md's stopping rule; say which rounds
        were not the last (every REPORT_EVERY rounds), then which one was."""
        cfg, n = self.cfg, self.n
        prev, said = local, 0
        while True:
            r = self.decided + 1
            self._wait_until(lambda: len(self.reports.get(r, ())) == n,
                             time.monotonic() + self.timeout,
                             lambda: f"{_ids(set(range(n)) - set(self.reports.get(r, {})))} "
                                     f"sent no reward for round {r} of episode {e} within "
                                     f"{self.timeout:g} s")
            rep = self.reports.pop(r)
            cur = np.array([rep[i] for i in range(n)])
            last = bool(is_last_round(prev, cur, r, cfg.agree_tol, cfg.agree_max_rounds))
            self.decided = r
            if last:
                self.agreeing, self.finished = False, (e, r)
                self._put(self.keys.agreed, "agreed", e=e, round=r, last=True)
                return r
            if r - said >= REPORT_EVERY or not self._reported_beyond(r):
                self._put(self.keys.agreed, "agreed", e=e, round=r, last=False)
                said = r
            prev = cur

    def _reported_beyond(self, r: int) -> bool:
        """Has every module already reported a round after r (so more are coming)?"""
        return len(self.reports.get(r + 1, ())) == self.n

    def _collect_thetas(self) -> np.ndarray:
        n = self.n
        self._wait_until(lambda: len(self.thetas) == n, time.monotonic() + self.timeout,
                         lambda: f"{_ids(set(range(n)) - set(self.thetas))} sent no policy "
                                 f"within {self.timeout:g} s")
        return np.stack([floats(self.thetas[i]["theta"]).reshape(256, 9) for i in range(n)])

    # --- the bus ----------------------------------------------------------------------

    def _put(self, key: str, kind: str, **fields) -> None:
        self.bus.put(key, encode(kind, self.run_id, **fields))

    def _abort(self, reason: str) -> None:
        try:
            self._put(self.keys.abort, "abort", reason=reason)
            self._linger(2.0)
        except Exception:
            pass

    def _wait_until(self, ready, limit: float, why) -> None:
        while not ready():
            left = limit - time.monotonic()
            if left <= 0:
                raise WorldError(why())
            item = self.bus.next(left)
            if item is not None:
                self._handle(item)

    def _handle(self, item) -> None:
        k = self.keys
        if item.query is not None:
            self.bus.reply(item.query, k.config, encode(
                "config", self.run_id, config=self.cfg.to_dict(), deadline=float(self.deadline),
                timeout=float(self.timeout)))
            return
        if item.alive is not None:
            i = k.module_of_token(item.key)
            if i is None:
                return
            if item.alive:
                self.alive.add(i)
            else:
                self.alive.discard(i)
                if self.running and i not in self.thetas:
                    raise WorldError(f"module {i} left the swarm (its liveliness token "
                                     f"vanished) during episode {self.e}")
            return
        deliver(k, item, ("world",), "the world", self.run_id, self.n, self, self.bad)

    def _on_ready(self, m, src):
        if not self.running:
            self.ready.add(src)

    def _on_act(self, m, src):
        e, t = m["e"], m["t"]
        if e == self.e and t == self.t:
            if src in self.acts:
                raise BadMessage(f"a second action for episode {e} step {t}")
            self.acts[src] = m["a"]
        elif (e == self.e and t < self.t) or e == self.e - 1:
            self.bad.late += 1  # after its deadline: already counted as missed
        else:
            raise BadMessage(f"an action for episode {e} step {t} during episode {self.e} "
                             f"step {self.t}")

    def _on_round(self, m, src):
        e, last, R = m["e"], m["round"], m["R"]
        first = last - len(R) + 1  # batches may come in any order, each round once
        if self.agreeing and e == self.e and self.decided < first \
                and last <= self.decided + LEAD:
            rounds = range(first, last + 1)
            if any(src in self.reports.get(r, ()) for r in rounds):
                raise BadMessage(f"a second reward for a round in {first}..{last}")
            for r, v in zip(rounds, R):
                self.reports.setdefault(r, {})[src] = v
        elif self.finished is not None and e == self.finished[0] \
                and self.finished[1] < first and last < self.finished[1] + LEAD:
            self.bad.late += 1  # rounds run ahead, beyond the last: expected
        else:
            raise BadMessage(f"rewards for rounds {first}..{last} of episode {e} are neither "
                             f"the current rounds nor the next")

    def _on_done(self, m, src):
        if m["e"] != self.e or self.t != self.cfg.steps:
            raise BadMessage(f"episode {m['e']} done during episode {self.e}")
        if src in self.dones:
            raise BadMessage("a second done")
        self.dones[src] = m["R"]

    def _on_theta(self, m, src):
        if self.e != self.cfg.episodes - 1 or src in self.thetas:
            raise BadMessage("a policy before the end of the run, or a second one")
        self.thetas[src] = m


def warm_up() -> None:
    """Load the compiled rules now, not in the first episode's critical path."""
    lat = Lattice(start_positions(2, 1), 1)
    lat.step(np.zeros(2, dtype=np.int64), np.arange(2))
    lat.observations(), lat.neighbours(0), lat.partners(0), local_rewards(lat.pos, lat.pos)
    is_last_round(np.zeros(2), np.zeros(2), 1, 0.0, 1), mean_of(np.zeros(2))


def run_world(cfg: RunConfig, out: Path, *, name: str, connect: str | None, listen: str | None,
              trace: bool, progress: bool, deadline: float, timeout: float) -> dict:
    """Open the session (a router when ``listen``, else a client of ``connect``) and run."""
    import zenoh
    if listen:
        conf = session_config("router", listen=[listen])
    else:
        conf = session_config("peer", connect=[connect], listen=peer_listen(connect))
    try:
        session = zenoh.open(conf)
    except Exception as e:
        where = f"listen on {listen}" if listen else f"connect to {connect}"
        raise WorldError(f"cannot {where}: {str(e).split('  at ')[0]}") from None
    with session:
        b = Bus(session, Keys(name))
        try:
            return WorldServer(b, cfg, out, trace=trace, progress=progress, deadline=deadline,
                               timeout=timeout, endpoint=listen or connect).run()
        finally:
            b.close()
