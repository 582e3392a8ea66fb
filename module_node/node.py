"""A module node: one robot module as its own process, talking over Zenoh.

It knows its id and an endpoint. It learns the run's settings from the world
server's queryable, holds its own theta and random stream (``learner.py``), and
each episode: receives its observation, answers with an action, hears what its
move did, runs the condition's exchange with its neighbours, and updates. The
wire format is in ``agreeswarm/bus.py``; this file only sequences messages.

Everything that arrives goes through ``_handle``: it is decoded and checked, then
filed where the sequential code below will look for it. A message that is not
one of ours, or that is tagged with a step or round that is neither the current
one nor the next, is dropped, counted and logged; it changes nothing.
"""
from __future__ import annotations

import sys
import time

from agreeswarm.schemes import scheme as _scheme
from agreeswarm.conditions import TABLE as _C
from agreeswarm.bus import (LEAD, REPORT_EVERY, BadCounter, BadMessage, Bus, Keys, decode, deliver,
                            encode)
from agreeswarm.config import ConfigError, RunConfig
from agreeswarm.gaps import rates
STEP_EXCHANGES = 2
NEIGHBOUR_AVERAGE = 0
AGREE_EACH_STEP = {n for n, c in _C.items() if c.step_exchanges}
AGREE_AT_END = {n for n, c in _C.items() if c.agrees_at_end}
AGREED_COUNTS = {n for n, c in _C.items() if c.counts == "agreed"}

from .learner import Learner, Values, central_counts, neighbour_round, pair_round, warm_up

PING_EVERY = 0.1  # seconds, while the swarm assembles


class NodeError(RuntimeError):
    """The module cannot go on; the message says why."""


def log(text: str) -> None:
    sys.stderr.write(text + "\n")
    sys.stderr.flush()


class ModuleNode:
    def __init__(self, bus: Bus, i: int, timeout: float):
        self.bus, self.keys, self.i = bus, bus.keys, i
        self.timeout = timeout
        self.bad = BadCounter(f"module {i}", log)
        self.run_id: str | None = None
        self.cfg: RunConfig | None = None
        self.n = None
        self.e = 0
        self.started = False
        self.world_seen = False
        self.hello = False
        self.pings: set[int] = set()
        self.bye = False
        self.finishing = False
        self.want_obs = (0, 0)
        self.obs_buf: dict = {}
        self.end_buf: dict = {}
        self.agree_buf: dict = {}
        self.counts_buf: dict = {}
        self.cont = 0  # the world said rounds 1..cont were not the last
        self.last: int | None = None  # the world said this round is the last
        self.finished: tuple[int, int] | None = None  # (episode, last round) of the last agreement
        self.xt = 0  # the step whose exchanges come next (agree-reward-step)
        self.xr = 1  # the end-of-episode round under way

    # --- the run ------------------------------------------------------------------------

    def run(self) -> None:
        warm_up()
        self._fetch_config()
        k = self.keys
        self.bus.watch(k.alive_world)
        self.bus.subscribe(k.module_inbox(self.i))
        self.bus.token(k.alive_module(self.i))
        self._startup()
        for e in range(self.cfg.episodes):
            self._episode(e)
        self._finish()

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
        self.cond = cfg.condition
        self.scheme = _scheme(cfg.agreement).links
        self.learner = Learner(cfg, self.i)
        self.k_act = self.keys.to_world("act", self.i)
        self.k_round = self.keys.to_world("round", self.i)

    def _startup(self) -> None:
        """Ping every other module until all of them have reached me and the world has
        too; then say ready. The world's first observation starts the run."""
        others = set(range(self.n)) - {self.i}
        limit = time.monotonic() + self.timeout
        next_ping = 0.0
        while (0, 0) not in self.obs_buf:
            now = time.monotonic()
            if now >= limit:
                missing = sorted(others - self.pings)
                raise NodeError(f"module {self.i}: the run did not start within "
                                f"{self.timeout:g} s (world heard: {self.hello}; no ping from "
                                f"modules {missing})")
            if now >= next_ping:
                self._put(self.keys.ping(self.i), "ping", src=self.i)
                if self.hello and self.pings >= others:
                    self._put(self.keys.to_world("ready", self.i), "ready", src=self.i)
                next_ping = now + PING_EVERY
            item = self.bus.next(min(next_ping, limit) - time.monotonic())
            if item is not None:
                self._handle(item)
        self.started = True

    def _episode(self, e: int) -> None:
        cfg, learner = self.cfg, self.learner
        T = cfg.steps
        alpha, beta = rates(cfg, e)
        self.e, self.xt, self.xr, self.cont, self.last = e, 0, 1, 0, None
        step_agree = self.cond in AGREE_EACH_STEP
        r = 0.0  # agree-reward-step's running estimate
        for t in range(T):
            m = self._take_obs(e, t)
            if t > 0:
                r = self._outcome(m, r)
            a = learner.choose(m["o"], beta)
            self._put(self.k_act, "act", src=self.i, e=e, t=t, a=a)
            if t > 0 and step_agree:
                r = self._step_exchanges(t - 1, m, r)
        self._wait(lambda: e in self.end_buf, f"the end of episode {e}")
        m = self.end_buf.pop(e)
        r = self._outcome(m, r)
        if step_agree:
            r = self._step_exchanges(T - 1, m, r)

        R, C, N_o = m["R"], None, None
        if self.cond == "dgaps":
            used = R
        elif self.cond == "common-reward":
            used = self._mean(m)
        elif step_agree:
            used = r
        elif self.cond == "agree-reward":
            used = self._agree_end(Values.reward(R), m).R
        elif self.cond == "agree-all":
            v = self._agree_end(learner.counts(R), m)
            used, (C, N_o) = v.R, v.dense()
        else:  # centralized: everyone's counts, the mean reward, the one central update
            used = self._mean(m)
            C, N_o = self._central(learner.counts(R))
        learner.update(used, alpha, beta, C, N_o)
        self._put(self.keys.to_world("done", self.i), "done", src=self.i, e=e, R=float(used))
        learner.clear()
        self.agree_buf.clear()
        self.counts_buf.clear()

    def _finish(self) -> None:
        self.finishing = True  # my policy is on its way: the world may now go
        self._put(self.keys.to_world("theta", self.i), "theta", src=self.i,
                  theta=self.learner.theta.astype("<f8").tobytes(), bad=dict(self.bad.counts),
                  late=self.bad.late)
        self._wait(lambda: self.bye or not self.world_seen, "the world's goodbye")

    # --- pieces of an episode ----------------------------------------------------------

    def _take_obs(self, e: int, t: int) -> dict:
        self._wait(lambda: (e, t) in self.obs_buf, f"the observation of episode {e} step {t}")
        self.want_obs = (e, t + 1) if t + 1 < self.cfg.steps else (e + 1, 0)
        return self.obs_buf.pop((e, t))

    def _outcome(self, m: dict, r: float) -> float:
        """What the world did with my last action: forget it if it was never taken,
        and add my displacement to the running reward."""
        if m["missed"]:
            self.learner.uncount_last()
        return r + m["dx"]

    def _mean(self, m: dict) -> float:
        if m["mean"] is None:
            raise NodeError(f"module {self.i}: the world sent no mean reward for {self.cond}")
        return m["mean"]

    def _step_exchanges(self, t: int, m: dict, r: float) -> float:
        """agree-reward-step: two rounds on r with the neighbours after step t."""
        v = Values.reward(r)
        for k in range(1, STEP_EXCHANGES + 1):
            v = self._exchange("step", t, k, v, m)
        self.xt = t + 1
        return v.R

    def _agree_end(self, v: Values, m: dict) -> Values:
        """Rounds with the final neighbours until the world names the last one.

        My rewards go to the world in batches; I keep my last LEAD results, since
        the last round may lie up to LEAD - 1 rounds behind the one I am at.
        """
        e, cap = self.e, self.cfg.agree_max_rounds
        hist = {0: v}
        pending: list[float] = []  # rewards of my rounds not yet reported
        r = 0

        def report():
            if pending:
                self._put(self.k_round, "round", src=self.i, e=e, round=r, R=pending.copy())
                pending.clear()

        while self.last is None or self.last > r:
            nxt = r + 1
            if not (nxt <= cap and self.cont >= nxt - LEAD):
                report()  # the world cannot answer without them
                self._wait(lambda: self.last is not None or
                           (nxt <= cap and self.cont >= nxt - LEAD),
                           f"the world's verdict on round {nxt - LEAD} of episode {e}")
                if self.last is not None and self.last <= r:
                    break
            self.xr = nxt
            y = self._exchange("end", self.cfg.steps, nxt, v, m,
                               stop=lambda: self.last is not None and self.last < nxt)
            if y is None:
                break
            hist[nxt] = v = y
            hist.pop(nxt - LEAD, None)
            r = nxt
            pending.append(y.R)
            if r % REPORT_EVERY == 0 or r == cap:
                report()
        self.finished = (e, self.last)
        return hist[self.last]

    def _exchange(self, stage: str, t: int, rnd: int, v: Values, m: dict, stop=None):
        """One round of the scheme with the neighbours (or partners) in ``m``.

        Returns my new values, or None when ``stop()`` turned true first.
        """
        e = self.e
        buf = self.agree_buf
        if self.scheme == NEIGHBOUR_AVERAGE:
            nbrs = m["nbrs"]
            self._send_values(nbrs, stage, t, rnd, 0, v)
            want = [(e, stage, t, rnd, 0, j) for j in nbrs]
            self._wait(lambda: all(k in buf for k in want) or (stop is not None and stop()),
                       f"round {rnd} ({stage} {t}) from modules {nbrs}")
            if not all(k in buf for k in want):
                return None
            return neighbour_round(v, [self._values(buf.pop(k)) for k in want])
        partners = m["partners"]
        if len(partners) != 4:
            raise NodeError(f"module {self.i}: the world sent no pairwise partners")
        for phase, j in enumerate(partners):
            if j < 0:
                continue  # no partner in this phase: my values stay as they are
            self._send_values((j,), stage, t, rnd, phase, v)
            k = (e, stage, t, rnd, phase, j)
            self._wait(lambda: k in buf or (stop is not None and stop()),
                       f"round {rnd} phase {phase} ({stage} {t}) from module {j}")
            if k not in buf:
                return None
            v = pair_round(v, self._values(buf.pop(k)))
        return v

    def _central(self, own: Values):
        rows, vals = own.wire()
        self._put(self.keys.counts(self.i), "counts", src=self.i, e=self.e, rows=rows,
                  vals=vals)
        others = set(range(self.n)) - {self.i}
        self._wait(lambda: others <= set(self.counts_buf),
                   f"the counts of modules {sorted(others - set(self.counts_buf))}")
        parts = [own if j == self.i else self.counts_buf[j] for j in range(self.n)]
        return central_counts(parts, self.cfg.central_form == "sum")

    # --- the bus ----------------------------------------------------------------------

    def _put(self, key: str, kind: str, **fields) -> None:
        self.bus.put(key, encode(kind, self.run_id, **fields))

    def _send_values(self, dsts, stage: str, t: int, rnd: int, phase: int, v: Values):
        """The same message to each of ``dsts``: my values entering this exchange."""
        rows, vals = v.wire()
        payload = encode("agree", self.run_id, src=self.i, e=self.e, stage=stage, t=t,
                         round=rnd, phase=phase, R=v.R, rows=rows, vals=vals)
        for j in dsts:
            self.bus.put(self.keys.agree(j, self.i), payload)

    def _values(self, m: dict) -> Values:
        counts = self.cond == "agree-all" or self.cond == "centralized"
        return Values.from_wire(m["R"], m["rows"], m["vals"], counts)

    def _wait(self, ready, what: str) -> None:
        """Handle arrivals until ``ready()``; give up after the timeout."""
        limit = time.monotonic() + self.timeout
        while not ready():
            left = limit - time.monotonic()
            if left <= 0:
                raise NodeError(f"module {self.i}: waited {self.timeout:g} s for {what}")
            item = self.bus.next(left)
            if item is not None:
                self._handle(item)

    def _handle(self, item) -> None:
        if item.alive is not None:
            if item.key == self.keys.alive_world:
                if item.alive:
                    self.world_seen = True
                elif self.world_seen:
                    if not self.finishing:
                        raise NodeError(f"module {self.i}: the world server left the swarm")
                    self.world_seen = False
            return
        if item.query is not None:
            return
        deliver(self.keys, item, ("*", str(self.i)), "this module", self.run_id, self.n, self,
                self.bad)

    # each _on_<kind> files a checked message, or raises BadMessage with the reason

    def _on_obs(self, m, src):
        key = (m["e"], m["t"])
        e, t = self.want_obs
        nxt = (e, t + 1) if t + 1 < self.cfg.steps else (e + 1, 0)
        if key not in (self.want_obs, nxt):
            raise BadMessage(f"step {key} is neither the current {self.want_obs} nor the next")
        if key in self.obs_buf:
            raise BadMessage(f"a second observation for step {key}")
        self.obs_buf[key] = m

    def _on_end(self, m, src):
        if m["e"] != self.e or not self.started:
            raise BadMessage(f"end of episode {m['e']} during episode {self.e}")
        if m["e"] in self.end_buf:
            raise BadMessage("a second end of episode")
        self.end_buf[m["e"]] = m

    def _on_agree(self, m, src):
        e, stage, rnd, t = m["e"], m["stage"], m["round"], m["t"]
        if stage == "step":
            if self.cond not in AGREE_EACH_STEP:
                raise BadMessage(f"no step exchanges in {self.cond}")
            if e != self.e or t not in (self.xt, self.xt + 1) or rnd > STEP_EXCHANGES:
                raise BadMessage(f"step exchange (episode {e}, step {t}, round {rnd}) is "
                                 f"neither the current step {self.xt} nor the next")
        else:
            if self.cond not in AGREE_AT_END:
                raise BadMessage(f"no end-of-episode agreement in {self.cond}")
            fin = self.finished
            if fin is not None and e == fin[0] and rnd <= fin[1] + LEAD and t == self.cfg.steps:
                self.bad.late += 1  # a neighbour ran ahead, beyond the last round: expected
                return
            if e != self.e or rnd not in (self.xr, self.xr + 1) or t != self.cfg.steps:
                raise BadMessage(f"round {rnd} of episode {e} is neither the current round "
                                 f"{self.xr} of episode {self.e} nor the next")
        if self.scheme == NEIGHBOUR_AVERAGE and m["phase"] != 0:
            raise BadMessage("a phase other than 0 in neighbour-average")
        if m["rows"] and not (stage == "end" and self.cond in AGREED_COUNTS):
            raise BadMessage("counts where only a reward is agreed on")
        k = (e, stage, t, rnd, m["phase"], src)
        if k in self.agree_buf:
            raise BadMessage("a second message for the same exchange")
        self.agree_buf[k] = m

    def _on_counts(self, m, src):
        if src == self.i:
            return  # my own broadcast, come back to me
        if self.cond != "centralized" or m["e"] != self.e:
            raise BadMessage(f"counts of episode {m['e']} are not expected now")
        if src in self.counts_buf:
            raise BadMessage("a second set of counts")
        self.counts_buf[src] = self._values({**m, "R": 0.0})

    def _on_agreed(self, m, src):
        if m["e"] != self.e or self.cond not in AGREE_AT_END:
            raise BadMessage(f"a verdict for episode {m['e']} during episode {self.e}")
        r = m["round"]  # verdicts may come in any order; they must agree with each other
        if m["last"]:
            if (self.last is not None and self.last != r) or r <= self.cont:
                raise BadMessage(f"round {r} cannot be the last after the verdicts before")
            self.last = r
        else:
            if self.last is not None and r >= self.last:
                raise BadMessage(f"round {r} comes after the last round {self.last}")
            self.cont = max(self.cont, r)

    def _on_hello(self, m, src):
        self.hello = True

    def _on_ping(self, m, src):
        if not self.started:
            self.pings.add(src)

    def _on_abort(self, m, src):
        raise NodeError(f"module {self.i}: the world server stopped the run: {m['reason']}")

    def _on_bye(self, m, src):
        self.bye = True


def run_module(i: int, connect: str, name: str, mode: str, timeout: float) -> int:
    """Open a session to ``connect`` and run module ``i`` of swarm ``name``; exit code."""
    import zenoh
    from agreeswarm import bus as wire
    keys = Keys(name)
    listen = wire.peer_listen(connect) if mode == "peer" else []
    conf = wire.session_config(mode, connect=[connect], listen=listen)
    limit = time.monotonic() + timeout
    while True:  # the router or world may come up after the module
        try:
            session = zenoh.open(conf)
            break
        except Exception as e:
            if time.monotonic() >= limit:
                log(f"swarm module: module {i}: cannot reach {connect} within {timeout:g} s: "
                    f"{str(e).split('  at ')[0]}")
                return 1
            time.sleep(0.5)
    with session:
        b = Bus(session, keys)
        try:
            ModuleNode(b, i, timeout).run()
            return 0
        except NodeError as e:
            log(f"swarm module: {e}")
            return 1
        except KeyboardInterrupt:
            return 130
        finally:
            b.close()
