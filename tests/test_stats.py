"""agreeswarm.cli.experiments.stats against SciPy on fixed data: Welch's test and the CI of a difference,
the t quantile, the equivalence test and its four verdicts, Holm and Benjamini-Hochberg,
and Kaplan-Meier's survival, its log-log CI and its median's CI. SciPy is a test
dependency only."""
import math

import numpy as np
import pytest

scipy_stats = pytest.importorskip("scipy.stats")

from agreeswarm.cli.experiments import stats as S  # noqa: E402

A = [6.988, 4.399, 7.576, 5.216, 5.921]  # five finals, as a scaling cell has
B = [7.35, 8.02, 6.11, 7.93, 6.98, 7.2]
C = [1.97, 2.01, 2.15, 1.88, 1.84, 2.05, 1.99]


@pytest.mark.parametrize("a, b", [(A, B), (B, C), (A, C), ([1, 2, 3, 4], [2, 4, 6, 8, 10])])
def test_welch_matches_scipy(a, b):
    w = S.welch(a, b)
    ref = scipy_stats.ttest_ind(a, b, equal_var=False)
    assert w.t == pytest.approx(ref.statistic, rel=1e-10)
    assert w.df == pytest.approx(ref.df, rel=1e-10)
    assert w.p == pytest.approx(ref.pvalue, rel=1e-8)
    for level in (0.95, 0.90, 0.99):
        lo, hi = ref.confidence_interval(level)
        assert w.ci(level) == pytest.approx((lo, hi), rel=1e-8)


@pytest.mark.parametrize("q", [0.5, 0.6, 0.9, 0.95, 0.975, 0.995, 0.9995, 0.025, 0.001])
@pytest.mark.parametrize("df", [1, 2, 3.7, 5, 8.9, 30, 1000])
def test_t_quantile_matches_scipy(q, df):
    assert S.t_ppf(q, df) == pytest.approx(scipy_stats.t.ppf(q, df), rel=1e-9, abs=1e-12)


def test_spread_says_sd_and_n():
    s = S.Spread.of([1.0, 2.0, 3.0, float("nan")])
    assert (s.mean, s.sd, s.n) == (2.0, 1.0, 3)
    assert str(s) == "2.00 ± 1.00 (SD, n = 3)"
    assert format(s, ".0f") == "2 ± 1 (SD, n = 3)"
    assert s.se == pytest.approx(np.std([1, 2, 3], ddof=1) / math.sqrt(3))
    assert format(S.Spread.of([]), "") == "n/a"
    assert S.mean_se([1.0, 3.0]) == (2.0, 1.0)


def _tost_scipy(a, b, margin):
    """Two one-sided Welch tests with SciPy: shift b by -+margin."""
    lo = scipy_stats.ttest_ind(a, np.asarray(b) - margin, equal_var=False,
                               alternative="greater").pvalue
    hi = scipy_stats.ttest_ind(a, np.asarray(b) + margin, equal_var=False,
                               alternative="less").pvalue
    return max(lo, hi)


@pytest.mark.parametrize("a, b, margin", [(A, B, 0.7), (B, B[::-1], 0.5), (C, C[1:], 0.2),
                                          (A, B, 3.0)])
def test_equivalence_p_matches_two_one_sided_scipy_tests(a, b, margin):
    w = S.welch(a, b)
    assert S.tost_p(w, margin) == pytest.approx(_tost_scipy(a, b, margin), rel=1e-8)
    # p < 0.05 exactly when the 90% CI lies inside the margin
    lo, hi = w.ci(0.90)
    assert (S.tost_p(w, margin) < 0.05) == (-margin < lo and hi < margin)


def test_the_four_verdicts():
    base = np.array([10.0, 10.2, 9.8, 10.1, 9.9, 10.05, 9.95, 10.0])
    assert S.compare(S.welch(base + 0.05, base), 1.0).verdict == S.EQUIVALENT
    assert S.compare(S.welch(base + 3.0, base), 1.0).verdict == S.BETTER
    assert S.compare(S.welch(base - 3.0, base), 1.0).verdict == S.WORSE
    # a small sample: no significant difference, and too wide to be equivalent
    wide_a, wide_b = [4.0, 9.0, 6.0], [5.0, 10.0, 7.5]
    c = S.compare(S.welch(wide_a, wide_b), 1.0)
    assert c.welch.p > 0.05 and c.verdict == S.INCONCLUSIVE
    # significant and inside the margin: equivalent comes first
    c = S.compare(S.welch(base + 0.3, base), 1.0)
    assert c.above and c.verdict == S.EQUIVALENT
    # adjusted p-values decide when given
    c = S.compare(S.welch(base + 3.0, base), 1.0, adjusted=(1.0, 0.2))
    assert c.verdict == S.INCONCLUSIVE


P = [0.0495, 0.0505, 0.013, 0.21, 0.96, 0.46, 0.33, 0.52, 0.075, 0.03, 0.13, 0.49, 0.24,
     0.94, 0.14, 0.001]


def test_benjamini_hochberg_matches_scipy():
    assert S.benjamini_hochberg(P) == pytest.approx(
        scipy_stats.false_discovery_control(P, method="bh"), rel=1e-12)
    q = S.benjamini_hochberg([0.01, float("nan"), 0.04])
    assert q[0] == pytest.approx(0.02) and math.isnan(q[1]) and q[2] == pytest.approx(0.04)


def test_holm_by_hand():
    # sorted 0.01, 0.02, 0.03, 0.5: x4, x3, x2, x1, then made non-decreasing
    assert S.holm([0.03, 0.5, 0.01, 0.02]) == pytest.approx([0.06, 0.5, 0.04, 0.06])
    assert S.holm([0.04, 0.04]) == pytest.approx([0.08, 0.08])
    assert S.holm([0.9, 0.8]) == pytest.approx([1.0, 1.0])  # capped at 1
    h = S.holm(P)
    assert min(h) == pytest.approx(16 * 0.001)
    assert all(x >= p for x, p in zip(h, P))


def test_p_values_keep_three_significant_figures():
    assert S.p_text(0.0495) == "0.0495" and S.p_text(0.0505) == "0.0505"
    assert S.p_text(7.4e-08) == "7.4e-08" and S.p_text(float("nan")) == "n/a"


TIMES = [1464, 4000, 2489, 2202, 1905, 3100, 4000, 2750, 1200, 2202, 3600]
REACHED = [True, False, True, True, True, True, False, True, True, True, True]


def _scipy_km(times, reached):
    t, e = np.asarray(times, float), np.asarray(reached)
    data = scipy_stats.CensoredData(uncensored=t[e], right=t[~e])
    return scipy_stats.ecdf(data).sf


def test_kaplan_meier_survival_and_its_log_log_ci_match_scipy():
    km = S.kaplan_meier(TIMES, REACHED)
    sf = _scipy_km(TIMES, REACHED)
    assert km.n == 11 and km.events == 9
    assert km.survival == pytest.approx(sf.evaluate(km.times), rel=1e-12)
    ref = sf.confidence_interval(0.95, method="log-log")
    lo, hi = km.ci(0.95)
    ok = np.isfinite(lo)
    assert ok.sum() >= 7
    assert lo[ok] == pytest.approx(ref.low.evaluate(km.times[ok]), rel=1e-10)
    assert hi[ok] == pytest.approx(ref.high.evaluate(km.times[ok]), rel=1e-10)


def test_kaplan_meier_median_and_its_brookmeyer_crowley_ci():
    km = S.kaplan_meier(TIMES, REACHED)
    sf = _scipy_km(TIMES, REACHED)
    med, lo, hi = km.median()
    ts = km.times
    assert med == ts[np.nonzero(sf.evaluate(ts) <= 0.5)[0][0]]
    ref = sf.confidence_interval(0.95, method="log-log")
    low_s, high_s = ref.low.evaluate(ts), ref.high.evaluate(ts)
    assert lo == ts[np.nonzero(low_s <= 0.5)[0][0]]
    assert hi == ts[np.nonzero(high_s <= 0.5)[0][0]]
    assert lo <= med <= hi
    # the runs that never reach the threshold are not averaged in as their budget
    assert med == 2489.0 and np.mean(TIMES) != med


def test_kaplan_meier_with_most_runs_censored_has_no_median():
    km = S.kaplan_meier([500, 4000, 4000, 4000], [True, False, False, False])
    assert km.survival.tolist() == [0.75]
    med, lo, hi = km.median()
    assert math.isnan(med) and math.isnan(hi)
    everyone = S.kaplan_meier([10, 20, 30], [True] * 3)
    assert everyone.survival[-1] == 0.0 and everyone.median()[0] == 20.0
