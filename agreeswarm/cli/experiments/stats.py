"""Statistics for the reports, without SciPy: what a number with a "±" means, Welch's
t-test and the CI of a difference, the equivalence test, corrections for many tests, and
Kaplan-Meier for times that may never come.

The t distribution's tail is the regularized incomplete beta function,
``P(T > t) = I_x(df/2, 1/2) / 2`` with ``x = df / (df + t^2)``, evaluated with the
Lentz continued fraction (Numerical Recipes, betacf); its quantile inverts that tail by
bisection. tests/test_stats.py checks each function against SciPy on fixed data.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from statistics import NormalDist

import numpy as np

_EPS = 1e-15
_TINY = 1e-300


def _betacf(a: float, b: float, x: float, max_iter: int = 10000) -> float:
    """Continued fraction of the incomplete beta function (modified Lentz)."""
    qab, qap, qam = a + b, a + 1.0, a - 1.0
    c = 1.0
    d = 1.0 - qab * x / qap
    if abs(d) < _TINY:
        d = _TINY
    d = 1.0 / d
    h = d
    for m in range(1, max_iter + 1):
        m2 = 2 * m
        aa = m * (b - m) * x / ((qam + m2) * (a + m2))
        d = 1.0 + aa * d
        d = _TINY if abs(d) < _TINY else d
        c = 1.0 + aa / c
        c = _TINY if abs(c) < _TINY else c
        d = 1.0 / d
        h *= d * c
        aa = -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2))
        d = 1.0 + aa * d
        d = _TINY if abs(d) < _TINY else d
        c = 1.0 + aa / c
        c = _TINY if abs(c) < _TINY else c
        d = 1.0 / d
        delta = d * c
        h *= delta
        if abs(delta - 1.0) < _EPS:
            return h
    raise ArithmeticError(f"incomplete beta: no convergence for a={a}, b={b}, x={x}")


def betainc(a: float, b: float, x: float) -> float:
    """Regularized incomplete beta function I_x(a, b), for a, b > 0 and 0 <= x <= 1."""
    if a <= 0 or b <= 0:
        raise ValueError("betainc needs a, b > 0")
    if not 0.0 <= x <= 1.0:
        raise ValueError("betainc needs 0 <= x <= 1")
    if x == 0.0 or x == 1.0:
        return x
    ln_front = (math.lgamma(a + b) - math.lgamma(a) - math.lgamma(b)
                + a * math.log(x) + b * math.log1p(-x))
    front = math.exp(ln_front)
    # the fraction converges fast for x < (a + 1) / (a + b + 2); use the symmetry otherwise
    if x < (a + 1.0) / (a + b + 2.0):
        return front * _betacf(a, b, x) / a
    return 1.0 - front * _betacf(b, a, 1.0 - x) / b


def t_sf(t: float, df: float) -> float:
    """P(T > t) for Student's t with ``df`` degrees of freedom (df > 0, may be fractional)."""
    if df <= 0:
        raise ValueError("t_sf needs df > 0")
    if math.isinf(t):
        return 0.0 if t > 0 else 1.0
    if df > 1e6:  # the normal limit; lgamma of huge arguments loses digits in betainc
        return 0.5 * math.erfc(t / math.sqrt(2.0))
    tail = 0.5 * betainc(df / 2.0, 0.5, df / (df + t * t))
    return tail if t >= 0 else 1.0 - tail


def t_cdf(t: float, df: float) -> float:
    return 1.0 - t_sf(t, df)


def t_ppf(q: float, df: float) -> float:
    """The t quantile: the t with P(T <= t) = q (0 < q < 1), by bisection on ``t_sf``."""
    if not 0.0 < q < 1.0:
        raise ValueError("t_ppf needs 0 < q < 1")
    if q < 0.5:
        return -t_ppf(1.0 - q, df)
    lo, hi = 0.0, 1.0
    while t_sf(hi, df) > 1.0 - q:  # bracket: the tail at hi is below 1 - q
        lo, hi = hi, 2.0 * hi
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if t_sf(mid, df) > 1.0 - q:
            lo = mid
        else:
            hi = mid
        if hi - lo <= 1e-13 * hi:
            break
    return 0.5 * (lo + hi)


def _finite(values) -> np.ndarray:
    return np.asarray([v for v in values if v is not None and math.isfinite(v)], dtype=float)


@dataclass(frozen=True)
class Spread:
    """A sample's mean and standard deviation, with its size: printed "m ± sd (SD, n = k)",
    never a bare "±"."""
    mean: float
    sd: float  # ddof = 1; 0 for one value, NaN for none
    n: int

    @classmethod
    def of(cls, values) -> "Spread":
        v = _finite(values)
        if len(v) == 0:
            return cls(math.nan, math.nan, 0)
        return cls(float(v.mean()), float(v.std(ddof=1)) if len(v) > 1 else 0.0, len(v))

    @property
    def se(self) -> float:
        return self.sd / math.sqrt(self.n) if self.n else math.nan

    def __format__(self, spec: str) -> str:
        """``format(s, ".1f")``: both numbers in that format (".2f" by default)."""
        if not math.isfinite(self.mean):
            return "n/a"
        f = spec or ".2f"
        return f"{self.mean:{f}} ± {self.sd:{f}} (SD, n = {self.n})"

    def __str__(self) -> str:
        return format(self, "")


@dataclass
class Welch:
    """Welch's test of mean(a) = mean(b): t, the Welch-Satterthwaite df, the two-sided p,
    and the standard error of the difference (for its CI and the equivalence test)."""
    mean_a: float
    mean_b: float
    n_a: int
    n_b: int
    t: float
    df: float
    p: float  # two-sided
    se: float = math.nan  # of mean_a - mean_b

    @property
    def diff(self) -> float:
        return self.mean_a - self.mean_b

    def ci(self, level: float = 0.95) -> tuple[float, float]:
        """The ``level`` CI of mean_a - mean_b: diff ± t_{(1+level)/2, df} se."""
        if not (math.isfinite(self.se) and math.isfinite(self.df)):
            return math.nan, math.nan
        half = 0.0 if self.se == 0.0 else t_ppf(0.5 + level / 2.0, self.df) * self.se
        return self.diff - half, self.diff + half

    def to_dict(self) -> dict:
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                for k, v in self.__dict__.items()}


def welch_spreads(a: Spread, b: Spread) -> Welch:
    """Welch's test from two samples' means, SDs and sizes (all it depends on).

    With fewer than 2 values in a group, t, df, p and se are NaN. When both groups have
    zero variance, p is 1 for equal means and 0 otherwise.
    """
    na, nb, ma, mb = a.n, b.n, a.mean, b.mean
    if na < 2 or nb < 2:
        return Welch(ma, mb, na, nb, math.nan, math.nan, math.nan)
    va, vb = a.sd * a.sd / na, b.sd * b.sd / nb
    se2 = va + vb
    if se2 == 0.0:
        same = ma == mb
        return Welch(ma, mb, na, nb, 0.0 if same else math.copysign(math.inf, ma - mb),
                     float(na + nb - 2), 1.0 if same else 0.0, 0.0)
    t = (ma - mb) / math.sqrt(se2)
    df = se2 * se2 / (va * va / (na - 1) + vb * vb / (nb - 1))
    return Welch(ma, mb, na, nb, t, df, min(1.0, 2.0 * t_sf(abs(t), df)), math.sqrt(se2))


def welch(a, b) -> Welch:
    """Welch's unequal-variance t-test of mean(a) = mean(b), two-sided, on the finite
    values of each sample (see ``welch_spreads``)."""
    return welch_spreads(Spread.of(a), Spread.of(b))


def mean_se(values) -> tuple[float, float]:
    """(mean, standard error of the mean) of the finite values; se is 0 for one value."""
    s = Spread.of(values)
    return s.mean, (0.0 if s.n == 1 else s.se)


# --- equivalence: two one-sided tests (TOST) --------------------------------------------

EQUIVALENT, BETTER, WORSE, INCONCLUSIVE = "equivalent", "better", "worse", "inconclusive"
ALPHA = 0.05


def tost_p(w: Welch, margin: float) -> float:
    """The equivalence test's p: the larger of the two one-sided Welch tests' p-values,
    of H0 diff <= -margin and of H0 diff >= +margin. p < alpha exactly when the
    (1 - 2 alpha) CI of the difference lies inside (-margin, +margin)."""
    if not (math.isfinite(w.se) and margin > 0):
        return math.nan
    if w.se == 0.0:
        return 0.0 if abs(w.diff) < margin else 1.0
    lower = t_sf((w.diff + margin) / w.se, w.df)
    upper = t_sf((margin - w.diff) / w.se, w.df)
    return max(lower, upper)


@dataclass(frozen=True)
class Comparison:
    """A against B with an equivalence margin fixed before the runs.

    The rule (``verdict``), with p-values as given (adjusted for the table's number of
    tests, or raw for one test, where it reads as CIs):
    - equivalent: the TOST p < alpha (one test: the 90% CI of A - B inside +-margin);
    - better: not equivalent, and the Welch p < alpha with A > B (one test: the 95% CI of
      A - B entirely above 0);
    - worse: likewise with A < B (the 95% CI entirely below 0);
    - inconclusive: otherwise. Non-significance alone is never equivalence.
    """
    welch: Welch
    margin: float
    p_equivalence: float  # TOST, as judged (adjusted when a table corrects it)
    p_difference: float  # two-sided Welch, as judged

    @property
    def equivalent(self) -> bool:
        return self.p_equivalence < ALPHA

    @property
    def above(self) -> bool:
        return self.p_difference < ALPHA and self.welch.diff > 0

    @property
    def below(self) -> bool:
        return self.p_difference < ALPHA and self.welch.diff < 0

    @property
    def verdict(self) -> str:
        if self.equivalent:
            return EQUIVALENT
        return BETTER if self.above else WORSE if self.below else INCONCLUSIVE

    @property
    def measurable(self) -> bool:
        return math.isfinite(self.welch.p)


def compare(w: Welch, margin: float, adjusted: tuple[float, float] | None = None
            ) -> Comparison:
    """``w`` judged against ``margin``; ``adjusted``: the (TOST, Welch) p-values after the
    table's correction, the raw ones if None."""
    p_eq, p_diff = adjusted if adjusted is not None else (tost_p(w, margin), w.p)
    nan = float("nan")
    return Comparison(w, margin, nan if p_eq is None else p_eq,
                      nan if p_diff is None else p_diff)


# --- many tests: Holm (family-wise error) and Benjamini-Hochberg (false discoveries) -----

def _ranked(p) -> tuple[np.ndarray, np.ndarray]:
    p = np.asarray([math.nan if v is None else v for v in p], dtype=float)
    finite = np.nonzero(np.isfinite(p))[0]
    return p, finite[np.argsort(p[finite], kind="stable")]


def holm(p) -> list[float]:
    """Holm's step-down adjusted p-values (NaN stays NaN; m counts the finite ones):
    the i-th smallest becomes max over j <= i of min(1, (m - j + 1) p_(j))."""
    p, order = _ranked(p)
    out = p.copy()
    m, running = len(order), 0.0
    for j, i in enumerate(order):
        running = max(running, min(1.0, (m - j) * p[i]))
        out[i] = running
    return out.tolist()


def benjamini_hochberg(p) -> list[float]:
    """Benjamini-Hochberg q-values (NaN stays NaN; m counts the finite ones): the i-th
    smallest becomes min over j >= i of min(1, m p_(j) / j)."""
    p, order = _ranked(p)
    out = p.copy()
    m, running = len(order), 1.0
    for j in range(m - 1, -1, -1):
        i = order[j]
        running = min(running, m * p[i] / (j + 1))
        out[i] = running
    return out.tolist()


def judged(tests: dict) -> dict:
    """A table of comparisons, ``{key: (Welch, margin)}``, each judged (``compare``) with
    its TOST and Welch p-values Holm-corrected together, two per row."""
    raw = [p for w, m in tests.values() for p in (tost_p(w, m), w.p)]
    adj = holm(raw)
    return {k: compare(w, m, (adj[2 * i], adj[2 * i + 1]))
            for i, (k, (w, m)) in enumerate(tests.items())}


def p_text(p) -> str:
    """A p-value to 3 significant figures (0.0495 and 0.0505 stay apart)."""
    return "n/a" if p is None or not math.isfinite(p) else f"{p:.3g}"


# --- Kaplan-Meier: times to an event that some runs never reach ---------------------------

@dataclass(frozen=True)
class KaplanMeier:
    """The Kaplan-Meier estimate of S(t) = P(time > t), at each distinct event time, with
    Greenwood's variance and its pointwise CI on the log-log scale (the "exponential
    Greenwood" interval: S^exp(+-z se), se = sqrt(sum d / (n (n - d))) / |log S|)."""
    times: np.ndarray  # distinct event times, ascending
    survival: np.ndarray  # S just after each
    greenwood: np.ndarray  # sum over events so far of d / (n (n - d)): Var(log S)
    n: int
    events: int

    def ci(self, level: float = 0.95) -> tuple[np.ndarray, np.ndarray]:
        """Pointwise log-log CI of S at each event time (NaN where S is 0 or 1)."""
        z = NormalDist().inv_cdf(0.5 + level / 2.0)
        s = self.survival
        with np.errstate(divide="ignore", invalid="ignore"):
            log_s = np.log(s)
            se = np.sqrt(self.greenwood) / np.abs(log_s)
            lo, hi = s ** np.exp(z * se), s ** np.exp(-z * se)
        bad = (s <= 0) | (s >= 1) | ~np.isfinite(se)
        return np.where(bad, np.nan, lo), np.where(bad, np.nan, hi)

    def median(self, level: float = 0.95) -> tuple[float, float, float]:
        """(median, low, high): the first event time with S <= 1/2, and the Brookmeyer-
        Crowley CI, the times whose pointwise CI of S contains 1/2: from the first time
        its lower bound is <= 1/2 to the first its upper bound is. NaN when never
        (beyond the last event: a median or bound not reached within the budget)."""
        lo, hi = self.ci(level)
        lo = np.where(self.survival <= 0, 0.0, lo)
        hi = np.where(self.survival <= 0, 0.0, hi)

        def first(mask) -> float:
            k = np.nonzero(mask)[0]
            return float(self.times[k[0]]) if len(k) else math.nan
        return first(self.survival <= 0.5), first(lo <= 0.5), first(hi <= 0.5)


def kaplan_meier(times, reached) -> KaplanMeier:
    """Kaplan-Meier from each run's time and whether it reached the event (False: right
    censored at that time, e.g. a run that never reached the threshold, at its budget)."""
    t = np.asarray(times, dtype=float)
    e = np.asarray(reached, dtype=bool)
    at = np.unique(t[e])
    surv, gw = [], []
    s, g = 1.0, 0.0
    for u in at:
        n = int(np.sum(t >= u))
        d = int(np.sum((t == u) & e))
        s *= 1.0 - d / n
        g = g + d / (n * (n - d)) if n > d else math.inf
        surv.append(s)
        gw.append(g)
    return KaplanMeier(at, np.asarray(surv), np.asarray(gw), len(t), int(e.sum()))
