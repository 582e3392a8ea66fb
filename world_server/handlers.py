"""What the world takes of each kind of message: each handler records what arrived, or
refuses it (BadMessage); none changes the flow, which ``WorldServer.transition`` decides.

A message of an older generation is late: dropped, and counted apart. A copy of one
taken already (a module sent it again, its POKE or its ANSWER) is a duplicate: dropped,
and counted as one, not as bad.
"""
from __future__ import annotations

import time

from agreeswarm.bus import BadMessage

from .phases import NEEDS_EVERYONE, Phase


class Handlers:
    """The world's handlers, a part of WorldServer."""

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
        if w.phase is not Phase.ASSEMBLING or (m["e"], m["g"]) != (w.e, w.g):
            self.tally.late += 1  # a ready for an earlier hello
            return
        self.reached.add(src)
        if set(m["heard"]) | {src} == self.everyone:
            self.ready.add(src)
        if m["cause"]:
            self.books.cause_of_restart(src, m["cause"])

    def _answered(self, src: int) -> bool:
        """Module src answered the world's last request to it: its timer stops. False when
        none was armed (the answer came before, and this is its copy)."""
        took = self.resend.answered(src, time.monotonic())
        if took:
            self.tally.recovered(took)
        return took is not None

    def _on_act(self, m, src):
        w, e, t = self.where, m["e"], m["t"]
        if m["g"] != w.g:
            self.tally.late += 1  # of a generation dropped
        elif w.phase is Phase.STEP and (e, t) == (w.e, w.t):
            if src in self.acts and self.acts[src] != m["a"]:
                raise BadMessage(f"a second action for episode {e} step {t}")
            if src in self.acts:
                self.tally.duplicate("act")
                return
            self.acts[src] = m["a"]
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
        if m["g"] != w.g:
            self.tally.late += 1
        elif m["e"] > w.e:
            raise BadMessage(f"episode {m['e']} ended during episode {w.e}")
        elif not (m["e"] == w.e and w.phase is Phase.ENDING and src not in self.dones
                  and self._answered(src)):
            self.tally.duplicate("ended")

    def _on_done(self, m, src):
        w = self.where
        if m["g"] != w.g:
            self.tally.late += 1
        elif m["e"] < w.e or (m["e"] == w.e and src in self.dones and self.dones[src] == m):
            self.tally.duplicate("done")  # sent again, its end having come twice
        elif m["e"] != w.e or w.phase is not Phase.ENDING:
            raise BadMessage(f"episode {m['e']} done during episode {w.e}")
        elif src in self.dones:
            raise BadMessage("a second done")
        else:
            self.dones[src] = m
            self._answered(src)

    def _on_theta(self, m, src):
        w = self.where
        aborting = w.phase is Phase.ABORTING
        if m["g"] != w.g and not aborting:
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
        self._answered(src)

    def _on_report(self, m, src):
        """Module src dropped a record that module m["forger"] sent as module
        m["origin"]'s, with a signature that is not the origin's."""
        if self.books.forgery(m["forger"], m["origin"], src, m["e"]):
            self.log.warning(f"world: module {src} reports that module {m['forger']} sent a "
                             f"record of module {m['origin']} that module {m['origin']} did "
                             f"not sign (episode {m['e']})")
