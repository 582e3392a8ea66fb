"""How a claim is judged: the verdicts, the tests behind them and their thresholds.

``claims.py`` holds the claims themselves, one function each; this is what they share.
The thresholds are stated in ``THRESHOLDS``, which the report prints.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .stats import mean_se, welch
from .analysis import LEARNED_FRACTION, SMOOTH_WINDOW, ArmData, learning_times

ALPHA = 0.05  # significance level of every test
REPRODUCED, PARTLY, NOT, NA = ("reproduced", "partly reproduced", "not reproduced",
                               "not measurable")
SUPPORTED = {REPRODUCED: "supported", PARTLY: "partly supported", NOT: "not supported",
             NA: NA}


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
    D: dict[str, ArmData]
    random: dict[int, tuple[float, float]]  # modules -> (mean, s.e.) of a random policy

    def finals(self, key: str) -> np.ndarray:
        return self.D[key].finals

    def lt(self, *keys: str) -> list[np.ndarray]:
        """The learning times of these arms' runs, against the level they share."""
        t = learning_times(self.D, keys)
        return [t[k] for k in keys]


def claim(cid, where, text, verdict, evidence, why_not="", why_yes="") -> Claim:
    """A verdict with its reason: ``why_not`` where we do not reproduce, ``why_yes`` else."""
    reason = why_yes if verdict == REPRODUCED else (why_not or why_yes)
    return Claim(cid, where, text, verdict, evidence, reason)


def p_text(w) -> str:
    return "n/a" if w.p is None or not math.isfinite(w.p) else (
        f"{w.p:.2g}" if w.p >= 1e-4 else f"{w.p:.1e}")


def ms(values, digits=2) -> str:
    m, s = mean_se(values)
    if not math.isfinite(m):
        return "n/a"
    return f"{m:.{digits}f} ± {s:.{digits}f}"


def better(a, b, higher=True):
    """Verdict for "a is significantly higher (lower) than b"."""
    w = welch(a, b)
    if not math.isfinite(w.p):
        return NA, w
    right = (w.mean_a > w.mean_b) if higher else (w.mean_a < w.mean_b)
    if right and w.p < ALPHA:
        return REPRODUCED, w
    return (PARTLY if right else NOT), w


def same(a, b, rel=0.10):
    """Verdict for "no significant difference between a and b"."""
    w = welch(a, b)
    if not math.isfinite(w.p):
        return NA, w
    if w.p >= ALPHA:
        return REPRODUCED, w
    scale = max(abs(w.mean_a), abs(w.mean_b))
    return (PARTLY if scale > 0 and abs(w.mean_a - w.mean_b) <= rel * scale else NOT), w


def both(v1: str, v2: str) -> str:
    """Two verdicts that must both hold."""
    if v1 == v2 == REPRODUCED:
        return REPRODUCED
    if v1 == v2 == NOT:
        return NOT
    return NA if NA in (v1, v2) else PARTLY


THRESHOLDS = [
    f"Significance: two-sided Welch t-test, p < {ALPHA}. Every test is over the runs "
    f"(seeds) of the two conditions.",
    "'A better than B': reproduced when mean A > mean B with p < 0.05; partly when the "
    "direction is right but p >= 0.05; not reproduced otherwise.",
    "'No difference between A and B': reproduced when p >= 0.05; partly when p < 0.05 but "
    "the means differ by at most 10% of the larger; not reproduced otherwise.",
    f"Final performance: mean CoM displacement of the last 1,000 episodes (the last 10% of "
    f"a shorter run). Learning time: first episode at which a run's {SMOOTH_WINDOW}-episode "
    f"smoothed curve reaches one level shared by the conditions compared, "
    f"{LEARNED_FRACTION:.0%} of the lowest of their mean final values (of a pair in a test; "
    f"of the figure's conditions in its table); a run that never does counts as its full "
    f"length; undefined when that value is not positive.",
    f"Time to a good policy (Fig. 2b): first episode at which the smoothed curve reaches "
    f"{LEARNED_FRACTION:.0%} of the mean final value of common-reward (the paper's "
    f"reference); a run that never does counts as its full length.",
    "'DGAPS learns nothing beyond a random policy': reproduced when DGAPS's final value is "
    "within 25% of the way from the uniform random policy's CoM displacement to "
    "common-reward's final value; partly within 50%; not reproduced beyond that.",
    "'Agreement learns better than common reward for much of the curve': reproduced when "
    "the mean smoothed agree-reward curve is above common-reward's in at least 50% of the "
    "episodes; partly at least 25%.",
    "Fig. 3a effect: over the configurations that the Fig. 2a policies reach after T test "
    "steps with a positive mean reward R, reproduced when the neighbour-average value "
    "R^ < R in at least 75% of them and mean R^/R < 0.9; partly when R^ < R in more than 50%.",
    "Fig. 3b 'similar numbers of stuck policies': reproduced when none of the three pairwise "
    "tests on stuck counts is significant; partly when one is; not reproduced otherwise.",
    "Table 1: four checks - DGAPS mean >= 9 of 10 at both sizes; centralized <= agreement at "
    "both sizes; both centralized and agreement have more non-gait runs at 20 than at 15 "
    "modules; centralized has fewer than 5 of 10 at 15 modules. Reproduced when all four "
    "hold, partly when at least two do.",
    "Compactness: mean number of face neighbours per module over the last T steps of gait "
    "test episodes; 'agreement gaits are more compact' tested as 'agree-all higher than "
    "centralized' at 20 modules.",
]
