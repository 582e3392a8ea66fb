"""A dishonest module, for tests/test_swarm_signed.py: it holds its own real credentials,
takes part in the run as it should, and in every flood it relays a false record of
another module (the victim).

    python dishonest.py --victim 3 --how forge [--always] [the arguments of swarm module]

How it lies:
- ``forge``: in round 1, before the true record can come, a record "of" the victim with
  a reward of 99, signed with its own key;
- ``foreign``: the same, signed with a key of another run;
- ``weight``: the victim's true record, relayed with its weight changed;
- ``replay``: the victim's true record of the episode before, relayed again;
- ``own``: its own record, signed with a key of another run (the victim is ignored): a
  neighbour that took it unchecked would relay it, and be blamed for it downstream.

``weight`` and ``replay`` lie to each neighbour once a flood, and relay the truth the
round after: the robot moves, and a module whose one link is the liar at the episode's
end could get the victim's record from the liar only. ``--always`` lies at every relay
instead, for the test of a liar that is the only path.

In an open swarm nothing is checked, so the neighbours take the forgery; they believe
the liar holds the victim's record and never send it the true one, so the liar takes
its own forgery too (else its flood could not end).
"""
from __future__ import annotations

import sys

from agreeswarm.rules import exchange
from agreeswarm.bus import signing

args = sys.argv[1:]
victim = int(args[args.index("--victim") + 1])
how = args[args.index("--how") + 1]
for flag in ("--victim", "--how"):
    i = args.index(flag)
    del args[i:i + 2]
always = "--always" in args
if always:
    args.remove("--always")
me = int(args[args.index("--id") + 1])
FOREIGN = signing.Signer(signing.new_key()[0])  # a key of no module of this run
kept: dict = {}  # the victim's true records, by the flood they came in
floods = [0]  # floods so far: one an episode
lied: set = set()  # (flood, neighbour) lied to already
honest_outgoing, honest_init = exchange.Flood.take_outgoing, exchange.Flood.__init__


def init(self, *a, sign=None, **kw):
    honest_init(self, *a, sign=sign, **kw)
    self.sign_mine, self.flood = sign, floods[0]
    floods[0] += 1
    if how == "own" and self.i == me:
        R, w, rows, vals, _ = self.known[me]
        self.known[me] = exchange.Record(R, w, rows, vals, FOREIGN.sign("another run", 0, 0,
                                                                        me, R, w, rows, vals))


def fake_of(self):
    """The false record of the victim to send now, or None."""
    true = self.known.get(victim)
    if true is not None:
        kept.setdefault(self.flood, true)
    first = self.round == 1 or always
    if how == "forge" and first:  # signed by me, or unsigned in an open swarm
        if self.sign_mine is None:
            self.known[victim] = exchange.Record(99.0, 1.0, b"", b"", b"")
            return self.known[victim]
        return 99.0, 1.0, b"", b"", self.sign_mine(99.0, 1.0, b"", b"")
    if how == "foreign" and first:
        return 99.0, 1.0, b"", b"", FOREIGN.sign("another run", 0, 0, victim, 99.0, 1.0,
                                                 b"", b"")
    if how == "weight" and true is not None:
        return true[0], true[1] + 1.0, *true[2:]
    if how == "replay" and self.flood - 1 in kept:
        return kept[self.flood - 1]
    return None


def lie(self):
    out = honest_outgoing(self)
    fake = fake_of(self) if self.i == me else None
    if fake is None:
        return out
    for dst, fields in out:
        if dst == victim or (self.flood, dst) in lied and not always:
            continue
        recs = dict(zip(fields["ids"], zip(fields["Rs"], fields["ws"], fields["cells"],
                                           fields["tallies"], fields["sigs"])))
        if how in ("weight", "replay") and victim not in recs:
            continue  # only where the honest relay sends it
        recs[victim] = fake
        if how in ("weight", "replay") and not always:
            lied.add((self.flood, dst))
            self.has[dst].discard(victim)  # the true record goes next round
        ids = sorted(recs)
        fields.update(ids=ids, Rs=[recs[k][0] for k in ids], ws=[recs[k][1] for k in ids],
                      cells=[recs[k][2] for k in ids], tallies=[recs[k][3] for k in ids],
                      sigs=[recs[k][4] for k in ids])
    return out


exchange.Flood.__init__, exchange.Flood.take_outgoing = init, lie
from agreeswarm.cli.parts import entry  # noqa: E402

entry("module", args)
