"""How a claim is judged: the verdicts, the tests behind them and their thresholds.

``claims.py`` holds the claims themselves, one function each; this is what they share.
The thresholds are stated in ``THRESHOLDS``, which the report prints.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .stats import ALPHA, Comparison, Spread, compare, holm, tost_p, welch_spreads
from .stats import p_text as _p
from .analysis import LEARNED_FRACTION, SMOOTH_WINDOW, ArmData, learning_times

MARGIN = 0.10  # equivalence margin: 10% of the reference's mean, fixed before the runs
TABLE1_MARGIN = 1.0  # Table 1's "always stuck" (10 of 10): within one test of 10
REPRODUCED, PARTLY, NOT, NA, INCONCLUSIVE = (
    "reproduced", "partly reproduced", "not reproduced", "not measurable", "inconclusive")
SUPPORTED = {REPRODUCED: "supported", PARTLY: "partly supported", NOT: "not supported",
             NA: NA, INCONCLUSIVE: INCONCLUSIVE}


@dataclass
class Claim:
    id: str
    where: str
    claim: str
    verdict: str
    evidence: str
    reason: str = ""  # why we may differ (or, for a beyond-the-paper row, a note)

    def as_dict(self) -> dict:
        return dict(self.__dict__)


@dataclass
class Evidence:
    """The runs of every arm, and the random-policy baselines. A table of claims is judged
    twice (``judged``): first recording every test's p-values in order, then with their
    Holm-adjusted values (``holm_p``), so each verdict carries the table's correction."""
    D: dict[str, ArmData]
    random: dict[int, tuple[float, float]]  # modules -> (mean, s.e.) of a random policy
    holm_p: list[float] | None = None
    tested: list[float] = field(default_factory=list)

    def finals(self, key: str) -> np.ndarray:
        return self.D[key].finals

    def lt(self, *keys: str) -> list[np.ndarray]:
        """The learning times of these arms' runs, against the level they share."""
        t = learning_times(self.D, keys)
        return [t[k] for k in keys]

    def early(self, n: int, keys) -> "Evidence | None":
        """This table's evidence with the arms ``keys`` cut to their first ``n`` episodes
        (``ArmData.prefix``), its tests counted with this table's; None when a run is
        shorter or its curve is not kept."""
        cut = {k: self.D[k].prefix(n) for k in keys}
        if any(a is None for a in cut.values()):
            return None
        return Evidence({**self.D, **cut}, self.random, self.holm_p, self.tested)

    def compare(self, a, b, margin: float | None = None) -> Comparison:
        """A against B (the reference): Welch, and the equivalence test against ``margin``
        (MARGIN times B's mean if None); two p-values of the table. Each of A and B is the
        runs' values or a ``Spread`` (a baseline's summary, or a ``constant``)."""
        w = welch_spreads(*(x if isinstance(x, Spread) else Spread.of(x) for x in (a, b)))
        m = MARGIN * abs(w.mean_b) if margin is None else margin
        i = len(self.tested)
        self.tested += [tost_p(w, m), w.p]
        return compare(w, m, None if self.holm_p is None else tuple(self.holm_p[i:i + 2]))


def judged(fns, ev: Evidence) -> list:
    """Each of ``fns`` on ``ev``, with every test's p-values Holm-adjusted over all of them
    (the table's family)."""
    first = Evidence(ev.D, ev.random)
    for f in fns:
        f(first)
    second = Evidence(ev.D, ev.random, holm(first.tested))
    return [f(second) for f in fns]


def claim(cid, where, text, verdict, evidence, why_not="", why_yes="") -> Claim:
    """A verdict with its reason: ``why_not`` where we do not reproduce, ``why_yes`` else."""
    reason = why_yes if verdict == REPRODUCED else (why_not or why_yes)
    return Claim(cid, where, text, verdict, evidence, reason)


def p_text(w) -> str:
    """A test's p (or a p) to 3 significant figures."""
    return _p(getattr(w, "p", w))


def ms(values, digits=2) -> str:
    """Mean ± SD (SD, n = k) of the finite values."""
    return format(Spread.of(values), f".{digits}f")


def diff_text(c: Comparison, digits=2) -> str:
    """A - B with its 95% Welch CI, the margin, and both p-values as judged (adjusted)."""
    w = c.welch
    if not c.measurable:
        return "too few runs to test"
    lo, hi = w.ci()
    f = f"+.{digits}f"
    return (f"difference {w.diff:{f}} [95% CI {lo:{f}}, {hi:{f}}], margin ±{c.margin:.{digits}f}"
            f"; Welch p = {p_text(w)} (Holm {p_text(c.p_difference)}), equivalence p = "
            f"{p_text(tost_p(w, c.margin))} (Holm {p_text(c.p_equivalence)})")


def raw_diff_text(w, digits=2) -> str:
    """A - B with its 95% Welch CI and the raw p, for a number beside a verdict that is no
    test of it (and so not in the table's correction)."""
    lo, hi = w.ci()
    f = f"+.{digits}f"
    return (f"difference {w.diff:{f}} [95% CI {lo:{f}}, {hi:{f}}], Welch p = {p_text(w)}, "
            f"uncorrected: not part of the verdict")


def better(ev: Evidence, a, b, higher=True, margin: float | None = None):
    """Verdict for "a is significantly higher (lower) than b": reproduced when the
    difference is significant in that direction; not when it is significant the other
    way or the two are equivalent within the margin; inconclusive otherwise."""
    c = ev.compare(a, b, margin)
    if not c.measurable:
        return NA, c
    right, wrong = (c.above, c.below) if higher else (c.below, c.above)
    if right:
        return REPRODUCED, c
    return (NOT if (wrong or c.equivalent) else INCONCLUSIVE), c


def same(ev: Evidence, a, b, margin: float | None = None):
    """Verdict for "no difference between a and b (the reference)": reproduced only when
    the equivalence test shows them within the margin; not when they differ
    significantly; inconclusive otherwise (non-significance alone proves nothing)."""
    c = ev.compare(a, b, margin)
    if not c.measurable:
        return NA, c
    if c.equivalent:
        return REPRODUCED, c
    return (NOT if (c.above or c.below) else INCONCLUSIVE), c


def constant(value: float) -> Spread:
    """A fixed value (a threshold of a claim) as a sample with no spread: a test of runs
    against it reads only the runs' spread (Welch's df is then theirs, n - 1)."""
    return Spread(float(value), 0.0, 2)


def all_of(*verdicts: str) -> str:
    """Parts that must all hold: reproduced when every one is; partly when one at least
    is (or is partly); not when one is not and none is; inconclusive when none is
    decided."""
    if NA in verdicts:
        return NA
    if all(v == REPRODUCED for v in verdicts):
        return REPRODUCED
    if REPRODUCED in verdicts or PARTLY in verdicts:
        return PARTLY
    return NOT if NOT in verdicts else INCONCLUSIVE


def both(v1: str, v2: str) -> str:
    """Two verdicts that must both hold (``all_of``)."""
    return all_of(v1, v2)


THRESHOLDS = [
    f"Every test compares the runs (seeds) of two conditions with Welch's unequal-variance "
    f"t-test (Welch-Satterthwaite df); every difference is given with its 95% CI. Every "
    f"'±' is mean ± SD with n, unless it says SE.",
    f"Correction: Holm, over every p-value of this verdict table (each comparison gives two, "
    f"its Welch p and its equivalence p); a verdict reads the adjusted values at "
    f"{ALPHA}. (The Welch-test tables below the figures give Benjamini-Hochberg q-values "
    f"over each table instead: a list to read, not verdicts.)",
    f"Equivalence margin, fixed before the runs: ±{MARGIN:.0%} of the reference condition's "
    f"mean (B in 'A against B'), unless a claim names another.",
    "'No difference between A and B': reproduced when the equivalence test (two one-sided "
    "Welch tests) has adjusted p < 0.05 (for one test: the 90% CI of A - B inside "
    "±margin); not reproduced when the Welch test has adjusted p < 0.05 (the 95% CI "
    "excludes 0); inconclusive otherwise: no significant difference is not equivalence.",
    "'A better than B': reproduced when the Welch test has adjusted p < 0.05 with A above B "
    "(the 95% CI of A - B above 0); not reproduced when it is significant the other way, "
    "or the two are equivalent within the margin; inconclusive otherwise.",
    "Two parts that must both hold: reproduced when both are, partly when one is, not "
    "reproduced when one is not and the other is not shown, inconclusive when neither is "
    "decided.",
    f"Final performance: mean CoM displacement of the last 1,000 episodes (the last 10% of "
    f"a shorter run). Learning time: first episode at which a run's {SMOOTH_WINDOW}-episode "
    f"smoothed curve reaches one level shared by the conditions compared, "
    f"{LEARNED_FRACTION:.0%} of the lowest of their mean final values (of a pair in a test; "
    f"of the figure's conditions in its table); a run that never does counts as its full "
    f"length; undefined when that value is not positive.",
    f"Time to a good policy (Fig. 2b): first episode at which the smoothed curve reaches "
    f"{LEARNED_FRACTION:.0%} of the mean final value of common-reward (the paper's "
    f"reference); a run that never does counts as its full length.",
    "'DGAPS learns nothing beyond a random policy': DGAPS's finals against the uniform "
    "random policy's CoM displacement (its mean, SE and n as a sample), as 'no difference', "
    "with the margin a quarter of the way from that policy to common-reward's mean final: "
    "reproduced when shown equivalent within it, not reproduced when significantly "
    "different, inconclusive otherwise.",
    "'Agreement learns better than common reward for much of the curve': each run's "
    "smoothed curve averaged over all its episodes (the area under its learning curve, per "
    "episode), agree-reward against common-reward, as 'A better than B'. (The share of "
    "episodes where the mean curves are in that order is shown, not tested.)",
    "Fig. 3a effect: over the configurations that the Fig. 2a policies reach after T test "
    "steps with a positive mean reward R, reproduced when the neighbour-average value "
    "R^ < R in at least 75% of them and mean R^/R < 0.9; partly when R^ < R in more than 50%.",
    "Fig. 3b 'similar numbers of stuck policies': each of the three pairs of conditions "
    "tested for equivalence within ±1 stuck test of 10; reproduced when all three are "
    "equivalent; not reproduced when two or more differ significantly; partly when at "
    "least one is equivalent; inconclusive otherwise.",
    f"Table 1 (stuck tests of 10 per policy): DGAPS against the constant 10 as 'no "
    f"difference' within ±{TABLE1_MARGIN:g} test, at each size; agreement (agree-all) "
    f"above centralized at each size; each of centralized and agreement above at 20 modules "
    f"than at 15; centralized below the constant 5 at 15 modules (these as 'A better than "
    f"B'). All parts must hold (reproduced when all are, partly when one is, not when one "
    f"is not and none is, inconclusive when none is decided); the 15-module table "
    f"(sensitivity) tests the parts that have no 20-module arm.",
    "Compactness: mean number of face neighbours per module over the last T steps of gait "
    "test episodes; 'agreement gaits are more compact' tested as 'agree-all higher than "
    "centralized' at 20 modules.",
]
