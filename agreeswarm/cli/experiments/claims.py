"""The paper's Sect. 4 claims, each one small function judging it on the data.

Every function takes the ``Evidence`` (the runs of every arm, per arm, and the
random-policy baselines) and returns a ``Claim``: its verdict, the evidence in
numbers, and, where we differ, why we may. The thresholds are stated in
``THRESHOLDS``, which the report prints; ``tests/test_claims.py`` shows each verdict
flipping at its threshold on synthetic results. How a verdict is reached is
``verdicts.py``.
"""
from __future__ import annotations

import math

import numpy as np

from .stats import welch
from .analysis import (LEARNED_FRACTION, PAPER_FIG3A, RANDOM_TESTS, floor_summary,
                       max_face_contacts, paper_floor)
from .stats import Spread
from .verdicts import (ALPHA, INCONCLUSIVE, NA, NOT, PARTLY, REPRODUCED,  # noqa: F401
                       SUPPORTED, TABLE1_MARGIN, THRESHOLDS, Claim, Evidence, all_of, better,
                       both, claim, constant, diff_text, judged, ms, p_text, raw_diff_text,
                       same)

# --- Sect. 4.3, Fig. 2a ---------------------------------------------------------------------

def step_beats_dgaps(ev: Evidence) -> Claim:
    a, b = ev.finals("fig2/agree-reward-step"), ev.finals("fig2/dgaps")
    v, c = better(ev, a, b)
    return claim(
        "2a-step-vs-dgaps", "Sect. 4.3, Fig. 2a",
        "Not-quite-agreeing on a common reward (agree-reward-step) is significantly better "
        "than each module's own reward (dgaps).", v,
        f"final {ms(a)} vs {ms(b)}; {diff_text(c)}",
        why_not="Our DGAPS learns more than the paper's (see the DGAPS claim), which narrows "
                "the gap to agree-reward-step.")


def step_reward_lower(ev: Evidence) -> Claim:
    step = ev.finals("fig2/agree-reward-step")
    used = ev.D["fig2/agree-reward-step"].finals_used
    agree = ev.finals("fig2/agree-reward")
    v1, c1 = better(ev, step, used)  # the estimates are below the true mean reward ...
    v2, c2 = better(ev, agree, step)  # ... which results in lower rewards learned
    return claim(
        "2a-step-lower", "Sect. 4.3, Fig. 2a",
        "Averaging during the episode (agree-reward-step) stops before agreement has "
        "converged, which results in lower rewards: the modules' estimates at the end of an "
        "episode are below the true mean reward.", both(v1, v2),
        f"estimates: in the final episodes of agree-reward-step the true mean reward is "
        f"{ms(step)} and the mean estimate used {ms(used)} ({diff_text(c1)}): "
        f"{'below' if v1 == REPRODUCED else 'not shown below'}; consequence: learned "
        f"performance agree-reward {ms(agree)} vs agree-reward-step {ms(step)} "
        f"({diff_text(c2)}): agree-reward-step learns "
        + ("less, as claimed" if v2 == REPRODUCED else "more, against the claim"
           if c2.below else "no less, as far as the runs show"),
        why_not="MODEL.md's agree-reward-step adds each step's own displacement to a running "
                "estimate and makes two full exchange rounds per step (2T rounds an episode); "
                "the paper does not say how its running estimate was kept. Its estimates are "
                "below the truth, but a lower estimate of every module alike does not make "
                "the learned rewards lower.")


def agreement_matches_common(ev: Evidence) -> Claim:
    a, b = ev.finals("fig2/agree-reward"), ev.finals("fig2/common-reward")
    v, c = same(ev, a, b)
    return claim(
        "2a-agree-eq-common", "Sect. 4.3, Fig. 2a",
        "No significant difference between DGAPS with the given common mean reward and "
        "agreement run at the end of each episode.", v,
        f"final agree-reward {ms(a)} vs common-reward {ms(b)}; {diff_text(c)}",
        why_not="MODEL.md's neighbour-average agreement converges to the (n_i + 1)-weighted "
                "mean, not the plain mean (the Fig. 3a effect), so agree-reward learns from a "
                "different reward than common-reward.")


def step_learns_later(ev: Evidence) -> Claim:
    a, b = ev.lt("fig2/agree-reward-step", "fig2/agree-reward")
    v, c = better(ev, a, b)
    return claim(
        "2a-step-later", "Sect. 4.3, Fig. 2a",
        "Agreement during locomotion (two exchanges per step) gives a significantly later "
        "learning convergence than agreement at the end of episodes.", v,
        f"learning time agree-reward-step {ms(a, 0)} vs agree-reward {ms(b, 0)} episodes; "
        f"{diff_text(c, 0)}",
        why_not="See the claim on lower rewards: with MODEL.md's running estimate and 2 rounds "
                "per step, agree-reward-step's reward is close to the converged one.")


def random_spread(ev: Evidence, modules: int = 15) -> Spread:
    """The uniform random policy's baseline as a sample: its mean, SD and number of tests."""
    mean, se = ev.random[modules]
    return Spread(mean, se * math.sqrt(RANDOM_TESTS), RANDOM_TESTS)


def dgaps_near_random(ev: Evidence) -> Claim:
    f_dg, f_cr = ev.finals("fig2/dgaps"), ev.finals("fig2/common-reward")
    rnd = random_spread(ev)
    span = float(np.mean(f_cr)) - rnd.mean
    if span > 0:  # equivalent to random within a quarter of the way to common-reward
        v, c = same(ev, f_dg, rnd, margin=0.25 * span)
        frac = (float(np.mean(f_dg)) - rnd.mean) / span
        evidence = (f"dgaps final {ms(f_dg)}; uniform random policy {rnd.mean:.2f} ± "
                    f"{rnd.se:.2f} (SE, n = {rnd.n}); common-reward {ms(f_cr)}; dgaps covers "
                    f"{frac:.0%} of the way from random to common-reward; against random: "
                    f"{diff_text(c)}")
    else:
        v, evidence = NA, f"dgaps final {ms(f_dg)}; common-reward does not beat the random policy"
    return claim(
        "2a-dgaps-random", "Sect. 4.3, Fig. 2a",
        "Basic DGAPS with no agreement fails to learn anything beyond essentially a random "
        "policy.", v, evidence,
        why_not="In our model a module's own displacement is a more telling reward than the "
                "paper found. The paper's simulator [16] is not specified at MODEL.md's level "
                "of detail; MODEL.md's choices that bear on it: the moves are applied one "
                "module at a time in a fresh random order, each checked at its own turn; the "
                "start is a 5x3 rectangle; theta starts uniform on [0, 0.01); and the update "
                "has no factor beta.")


def agreement_above_common(ev: Evidence) -> Claim:
    a, c = ev.D["fig2/agree-reward"].smoothed, ev.D["fig2/common-reward"].smoothed
    area_a, area_c = np.nanmean(a, axis=1), np.nanmean(c, axis=1)  # per run, per episode
    v, w = better(ev, area_a, area_c)
    above = float(np.mean(np.nanmean(a, axis=0) > np.nanmean(c, axis=0)))
    return claim(
        "2a-agree-above-common", "Sect. 4.3, Fig. 2a",
        "Agreement at the end of each episode seems to learn better than the given common "
        "average R for much of the learning curve.", v,
        f"each run's smoothed curve averaged over its {ev.D['fig2/dgaps'].episodes} "
        f"episodes: agree-reward {ms(area_a)} vs common-reward {ms(area_c)} ({diff_text(w)}); "
        f"the mean curves in that order in {above:.0%} of the episodes (shown, not tested)",
        why_not="The paper itself gives this as an impression ('seems'), without a test.")


FIG3A_SOURCES = ("fig2/common-reward", "fig2/agree-reward", "fig2/agree-reward-step",
                 "fig2/dgaps")


def modified_reward(ev: Evidence) -> Claim:
    tests = [t for k in FIG3A_SOURCES for t in ev.D[k].tests()]
    pos = [t for t in tests if t["reward_T"] > 1e-9]
    if pos:
        lower = float(np.mean([t["agreed_T"] < t["reward_T"] - 1e-9 for t in pos]))
        ratio = float(np.mean([t["agreed_T"] / t["reward_T"] for t in pos]))
        stuck_pos = [t for t in pos if t["stuck"]]
        v = REPRODUCED if (lower >= 0.75 and ratio < 0.9) else PARTLY if lower > 0.5 else NOT
        evidence = (f"{len(pos)} end configurations (after T test steps) with R > 0: R^ < R "
                    f"in {lower:.0%}, mean R^/R = {ratio:.2f}")
        if stuck_pos:
            evidence += (f"; in the {len(stuck_pos)} from stuck tests mean R^/R = "
                         f"{np.mean([t['agreed_T'] / t['reward_T'] for t in stuck_pos]):.2f}")
    else:
        v, evidence = NA, "no end configuration with a positive mean reward"
    return claim(
        "3a-modified-reward", "Sect. 4.3, Fig. 3a",
        "In configurations that form an arm, the modules with the greatest rewards have the "
        "fewest neighbours, so neighbour-average agreement converges below the true mean "
        "reward (the paper's example: R = 2.4, R^ = 0.63).", v,
        evidence + "; " + floor_text(tests), why_not=FIG3A_WHY, why_yes=FIG3A_WHY)


def floor_text(tests: list[dict]) -> str:
    """The floor of neighbour-average's limit (``analysis.agreement_floor``), for the
    paper's example and checked on these configurations."""
    n = PAPER_FIG3A["modules"]
    e = max_face_contacts(n)
    out = (f"the paper's example is below what Alg. 2 can reach: with every R_i >= 0 on a "
           f"face-connected robot, R^ >= 2 sum R / (N + 2E) (E face contacts, at most "
           f"{e} for {n} modules), so R = {PAPER_FIG3A['R']:g} gives R^ >= "
           f"{2 * n * PAPER_FIG3A['R']:g} / {n + 2 * e} = {paper_floor():.2f}, not "
           f"{PAPER_FIG3A['agreed']:g}")
    f = floor_summary(tests)
    if f["floor_configurations"]:
        out += (f"; in our {f['floor_configurations']} end configurations with R > 0 and no "
                f"R_i < 0 the floor 2R / (1 + mean face neighbours) is "
                f"{'met in every one' if f['floor_holds'] else 'NOT met in every one'}, least "
                f"R^/R = {f['ratio_min']:.2f} (the example's: "
                f"{PAPER_FIG3A['agreed'] / PAPER_FIG3A['R']:.2f})")
    return out


FIG3A_WHY = (
    "Our Alg. 2 differs from the paper's here, though it is Alg. 2 as printed: each module "
    "replaces R by (R + sum of its n neighbours' R) / (n + 1), whose limit (MODEL.md) is "
    "sum (n_i + 1) R_i / sum (n_i + 1). Every module of a face-connected robot has n_i >= 1, "
    "so with no negative reward (the example's modules 1-10 at 0, the rest >= 0) that limit "
    "is at least 2 sum R / (N + 2E) >= 2N R / (N + 2 (2N - ceil(2 sqrt N))), half the mean "
    "reward or more for 15 modules: 1.22 for the example's R = 2.4. The other limit we have, "
    "the plain mean (pairwise and flood-mean; common-reward is agree-reward with flood-mean "
    "bit for bit), gives R^ = R = 2.4. No setting of ours reaches 0.63: that needs the "
    "zero-reward modules to weigh on average at least 3.8 times a one-neighbour module "
    "(sum of weights >= 36 / 0.63 = 57 such weights), where n_i + 1 gives at most 1.97 "
    "(59 / 30). The paper's simulator must have agreed in a way it does not describe.")


STUCK_MARGIN = 1.0  # "similar" stuck counts: within one test of 10


def similar_stuck(ev: Evidence) -> Claim:
    s = {k: ev.D[f"fig2/{k}"].stuck for k in ("common-reward", "agree-reward",
                                              "agree-reward-step")}
    pairs = [("common-reward", "agree-reward"), ("common-reward", "agree-reward-step"),
             ("agree-reward", "agree-reward-step")]
    judged_pairs = [same(ev, s[a], s[b], margin=STUCK_MARGIN) for a, b in pairs]
    vs = [v for v, _ in judged_pairs]
    v = NA if NA in vs else REPRODUCED if vs.count(REPRODUCED) == 3 else (
        NOT if vs.count(NOT) >= 2 else PARTLY if REPRODUCED in vs else INCONCLUSIVE)
    ep2 = ev.D["fig2/dgaps"].episodes
    return claim(
        "3b-similar-stuck", "Sect. 4.3, Fig. 3b",
        "Both types of agreement and the baseline with common reward generate similar numbers "
        "of non-gait policies (the hypothesis of fewer stuck runs with agreement is not "
        "supported).", v,
        "; ".join(f"{k} {ms(s[k], 1)}" for k in s) + " stuck of 10; "
        + "; ".join(f"{a} vs {b}: {v} ({diff_text(c, 1)})"
                    for (a, b), (v, c) in zip(pairs, judged_pairs)),
        why_not=f"The stuck counts depend on how long the policies learned ({ep2:,} episodes "
                f"here, 100,000 in the paper) and on the eval criterion, which the paper does "
                f"not state (ours: 3T steps at the final beta with MODEL.md's test streams, "
                f"stuck when the CoM advances < 1 cell over the last T).")


# --- Sect. 4.4, Fig. 2b ---------------------------------------------------------------------

def _good_level(ev: Evidence) -> float:
    return LEARNED_FRACTION * float(np.mean(ev.finals("fig2/common-reward")))


def experience_earlier(ev: Evidence) -> Claim:
    level = _good_level(ev)
    tt = {k: ev.D[k].times_to(level) for k in ("fig2/agree-all-x10", "fig2/common-reward",
                                               "fig2/dgaps")}
    v1, w1 = better(ev, tt["fig2/agree-all-x10"], tt["fig2/common-reward"], higher=False)
    v2, w2 = better(ev, tt["fig2/agree-all-x10"], tt["fig2/dgaps"], higher=False)
    v = both(v1, v2)
    return claim(
        "2b-experience-earlier", "Sect. 4.4, Fig. 2b",
        "Including exchanges of experience counts (agree-all, alpha x10) results in dramatic "
        "improvement in how early good policies are found.", v,
        f"episodes to reach {level:.2f} (80% of common-reward's final): agree-all x10 "
        f"{ms(tt['fig2/agree-all-x10'], 0)}, common-reward {ms(tt['fig2/common-reward'], 0)} "
        f"({diff_text(w1, 0)}), dgaps {ms(tt['fig2/dgaps'], 0)} ({diff_text(w2, 0)}); final "
        f"agree-all x10 {ms(ev.finals('fig2/agree-all-x10'))}",
        why_not="MODEL.md's agree-all averages the counts (the paper's Alg. 2), so with alpha "
                "x10 its steps are about 10/N of a summed-count update; how much faster it "
                "learns than one module's own counts depends on that scale.")


def scale_matters(ev: Evidence) -> Claim:
    level = _good_level(ev)
    x10, x1 = ev.D["fig2/agree-all-x10"].times_to(level), ev.D["fig2/agree-all-x1"].times_to(
        level)
    v, w = better(ev, x10, x1, higher=False)
    return claim(
        "2b-scale-matters", "Sect. 4.4, Fig. 2b",
        "There is a significant difference in learning speed between the original learning "
        "rate and the rate scaled (x10) to account for the averaging of experience.", v,
        f"episodes to reach {level:.2f}: x10 {ms(x10, 0)}, x1 {ms(x1, 0)} ({diff_text(w, 0)}); "
        f"final x10 {ms(ev.finals('fig2/agree-all-x10'))}, x1 "
        f"{ms(ev.finals('fig2/agree-all-x1'))}",
        why_not="With MODEL.md's averaged counts, alpha x1 makes steps N times smaller than a "
                "summed-count update; if both reach the level late or never, the test cannot "
                "separate them within the profile's episodes.")


# --- Sect. 4.4, Fig. 4 and Table 1 ------------------------------------------------------------

FIG4A_CLAIM = ("With 15 modules, DGAPS with agreement on reward and experience learns just "
               "as fast and just as well as centralized GAPS (no significant difference).")
FIG4A_WHY = ("MODEL.md reads Fig. 4's rates as already scaled (alpha_scale = 1) and uses the "
             "mean form of the centralized update, so both take steps of one size; the "
             "remaining differences are neighbour-average's weighted reward and counts.")
EARLY = 3000  # the sensitivity (and quick) profiles' Fig. 4 length


def _matches_central(ev: Evidence):
    """(verdict, evidence, the finals' comparison) of Fig. 4a's claim."""
    fa, fc = ev.finals("fig4a/agree-all"), ev.finals("fig4a/centralized")
    la, lc = ev.lt("fig4a/agree-all", "fig4a/centralized")
    va, wa = same(ev, fa, fc)
    vb, wb = same(ev, la, lc)
    return both(va, vb), (f"final agree-all {ms(fa)} vs centralized {ms(fc)} ({diff_text(wa)}); "
                          f"learning time {ms(la, 0)} vs {ms(lc, 0)} ({diff_text(wb, 0)})"), wa


def _family_note(c) -> str:
    """When the finals differ before the table's correction but not after it: which other
    family may decide them."""
    lo, hi = c.welch.ci()
    if not (c.measurable and (lo > 0 or hi < 0)) or c.above or c.below:
        return ""
    return (" The 95% CI of the finals' difference excludes 0 before the correction, not "
            "after Holm over this table's tests; the sensitivity report's default setting, "
            "the same episodes with Holm over that setting's fewer tests, may decide it.")


def agreement_matches_central(ev: Evidence) -> Claim:
    v, evidence, _ = _matches_central(ev)
    return claim("4a-agree-eq-central", "Sect. 4.4, Fig. 4a", FIG4A_CLAIM, v,
                 f"after {ev.D['fig4a/agree-all'].episodes:,} episodes: {evidence}",
                 why_not=FIG4A_WHY)


def agreement_matches_central_early(ev: Evidence) -> Claim:
    """Fig. 4a's claim on the first 3,000 episodes of the same runs, where the
    sensitivity profile judges it."""
    cut = ev.early(EARLY, ("fig4a/agree-all", "fig4a/centralized"))
    v, evidence, c = (NA, f"the runs are shorter than {EARLY:,} episodes", None) \
        if cut is None else _matches_central(cut)
    return claim("4a-agree-eq-central-3000", f"Sect. 4.4, Fig. 4a, at {EARLY:,} episodes",
                 FIG4A_CLAIM, v, f"the first {EARLY:,} episodes of the same runs (the "
                 f"sensitivity profile's length; finals: their last {EARLY // 10:,}): "
                 + evidence, why_not=FIG4A_WHY + (_family_note(c) if c else ""))


def agreement_below_central_20(ev: Evidence) -> Claim:
    fc, fa = ev.finals("fig4b/centralized"), ev.finals("fig4b/agree-all")
    v, c = better(ev, fc, fa)
    w = c.welch
    wd = welch(ev.finals("fig4b/dgaps"), fc)
    return claim(
        "4b-agree-below-central", "Sect. 4.4, Fig. 4b",
        "With 20 modules (T=100), agreement-based distributed learning gets significantly "
        "less reward than centralized GAPS.", v,
        f"final centralized {ms(fc)} vs agree-all {ms(fa)} ({diff_text(c)}); dgaps "
        f"{ms(ev.finals('fig4b/dgaps'))} (vs centralized: {raw_diff_text(wd)})",
        why_not="With MODEL.md's reading of the Fig. 4 rates (alpha_scale = 1, centralized in "
                "the mean form), neighbour-average agree-all differs from centralized only "
                "by its weighted reward and count averages. "
                + ("In our runs that modification gets agree-all more reward than centralized, "
                   "not less (see the beyond-the-paper row, where exact pairwise averaging "
                   "removes the difference)." if w.mean_b > w.mean_a else
                   "In our runs it costs agree-all less reward than the paper found.")
                + " With the paper's sum form of the central update and alpha scaled by about "
                  "N for agreement (its Sect. 3.2), the step sizes would differ between the "
                  "two, which MODEL.md's reading rules out.")


def table1_parts(ev: Evidence, sizes=("fig4a", "fig4b")) -> list[tuple[str, str, str]]:
    """Table 1's parts as tests, (part, verdict, evidence), at the sizes given: fig4a is
    15 modules, fig4b 20 (verdicts.THRESHOLDS states the rule)."""
    stuck = {(s, k): ev.D[f"{s}/{k}"].stuck for s in sizes
             for k in ("dgaps", "centralized", "agree-all")}
    n_of = {"fig4a": 15, "fig4b": 20}
    parts = []
    for s in sizes:
        v, c = same(ev, stuck[s, "dgaps"], constant(10), margin=TABLE1_MARGIN)
        parts.append((f"DGAPS stuck in 10 of 10 at {n_of[s]}", v,
                      f"{ms(stuck[s, 'dgaps'], 1)}; against 10: {diff_text(c, 1)}"))
    for s in sizes:
        v, c = better(ev, stuck[s, "agree-all"], stuck[s, "centralized"])
        parts.append((f"agreement above centralized at {n_of[s]}", v,
                      f"{ms(stuck[s, 'agree-all'], 1)} vs {ms(stuck[s, 'centralized'], 1)}; "
                      f"{diff_text(c, 1)}"))
    if len(sizes) == 2:
        for k in ("centralized", "agree-all"):
            v, c = better(ev, stuck["fig4b", k], stuck["fig4a", k])
            parts.append((f"{k} above at 20 than at 15", v,
                          f"{ms(stuck['fig4b', k], 1)} vs {ms(stuck['fig4a', k], 1)}; "
                          f"{diff_text(c, 1)}"))
    v, c = better(ev, stuck["fig4a", "centralized"], constant(5), higher=False)
    parts.append(("centralized below 5 of 10 at 15", v,
                  f"{ms(stuck['fig4a', 'centralized'], 1)}; against 5: {diff_text(c, 1)}"))
    return parts


def parts_text(parts) -> str:
    return "; ".join(f"{name}: {v} ({evidence})" for name, v, evidence in parts)


PAPER_FIG4_EPISODES = 10_000  # the length of the paper's Fig. 4 curves


def table1_nongait(ev: Evidence) -> Claim:
    parts = table1_parts(ev)
    return claim(
        "t1-nongait", "Sect. 4.4, Table 1",
        "DGAPS always ends in non-gait local optima (10/10); agreement on reward and experience "
        "is slightly more likely to find non-gait optima than centralized GAPS; both more so "
        "at 20 modules.", all_of(*(v for _, v, _ in parts)),
        "stuck tests of 10 per policy, " + parts_text(parts),
        why_not=f"Our Fig. 4 policies learned {ev.D['fig4a/dgaps'].episodes:,} episodes"
                + ("" if ev.D['fig4a/dgaps'].episodes == PAPER_FIG4_EPISODES else
                   f" (the paper's Fig. 4 shows {PAPER_FIG4_EPISODES:,})")
                + ", and our eval criterion (3T steps at the final "
                f"beta, stuck when the CoM advances < 1 cell over the last T) may differ from "
                f"the paper's unstated one. MODEL.md's reading of the Fig. 4 rates "
                f"(alpha_scale = 1) sets how far each learner gets in that time.")


def compact_gaits(ev: Evidence) -> Claim:
    ca, cc = ev.D["fig4b/agree-all"].compactness(), ev.D["fig4b/centralized"].compactness()
    v, w = better(ev, ca, cc)
    return claim(
        "5-compact-gaits", "Sect. 4.4, Fig. 5",
        "Gaits found by agreement are more compact than those found by centralized GAPS "
        "(20 modules).", v,
        f"mean face neighbours per module in gait tests: agree-all {ms(ca)} vs centralized "
        f"{ms(cc)} ({diff_text(w)}); final width {ms(ev.D['fig4b/agree-all'].widths(), 1)} vs "
        f"{ms(ev.D['fig4b/centralized'].widths(), 1)} cells",
        why_not="The paper shows one example gait per method (Fig. 5); the difference need "
                "not hold on average.")


# --- beyond the paper ----------------------------------------------------------------------

def _matches(v: str) -> str:
    return {REPRODUCED: "is equivalent to centralized", NOT: "differs significantly from "
            "centralized"}.get(v, "is neither shown equivalent to centralized nor different")


def pairwise_closes_the_gap(ev: Evidence) -> Claim:
    fp, fa, fc = (ev.finals(k) for k in ("fig4b/agree-all-pairwise", "fig4b/agree-all",
                                         "fig4b/centralized"))
    gap, _ = better(ev, fc, fa)  # the paper's Fig. 4b gap
    vs, cs = same(ev, fp, fc)
    cna = ev.compare(fa, fp)  # neighbour-average vs pairwise
    differs = cna.above or cna.below
    if NA in (gap, vs) or not cna.measurable:
        vv, note = NA, "too few runs to test"
    elif gap == REPRODUCED:
        above = cna.below  # pairwise above neighbour-average
        vv = REPRODUCED if (vs == REPRODUCED and above) else (
            PARTLY if (vs == REPRODUCED or above) else vs)
        note = ("neighbour-average agree-all is significantly below centralized, as in the "
                "paper; pairwise " + _matches(vs) +
                (" and is significantly above neighbour-average" if above else ""))
    elif vs == REPRODUCED:
        direction = "above" if fa.mean() > fc.mean() else "below"
        vv = PARTLY
        note = (f"pairwise is equivalent to centralized, as Eq. 6 predicts, and "
                f"neighbour-average differs significantly from pairwise: its modified reward "
                f"changes what is learned. But neighbour-average agree-all is {direction} "
                f"centralized here, so there is no Fig. 4b gap for pairwise agreement to "
                f"close" if differs else
                "pairwise is equivalent to centralized, as Eq. 6 predicts, but "
                "neighbour-average agree-all does not differ significantly from either, so "
                "the modified reward shows no effect here")
    else:
        vv, note = vs, "pairwise agree-all " + _matches(vs)
    return Claim(
        "beyond-pairwise", "beyond the paper (Sect. 4.4, Sect. 5)",
        "The Fig. 4b gap comes from neighbour averaging modifying the reward; exact pairwise "
        "averaging (Eq. 5) would not modify it, so agree-all with pairwise agreement should "
        "match centralized GAPS.", SUPPORTED[vv],
        f"final pairwise {ms(fp)} vs centralized {ms(fc)} ({diff_text(cs)}); "
        f"neighbour-average agree-all {ms(fa)} vs pairwise ({diff_text(cna)}); {note}",
        "With pairwise agreement to convergence and alpha_scale = 1, agree-all makes the "
        "centralized mean-form update exactly (MODEL.md, Eq. 6), up to the modules' separate "
        "initial thetas and the agreement tolerance.")


FEW_ROUNDS = 0.05  # "a few percent of neighbour-average's rounds"


def flood_matches_neighbour_average(ev: Evidence) -> Claim:
    parts, verdicts, ratios = [], [], []
    for g, size in (("fig4a", 15), ("fig4b", 20)):
        f, na = ev.D[f"{g}/agree-all-flood"], ev.D[f"{g}/agree-all"]
        v, w = same(ev, f.finals, na.finals)
        ratio = float(np.mean(f.rounds_final)) / max(float(np.mean(na.rounds_final)), 1e-12)
        verdicts.append(v)
        ratios.append(ratio)
        parts.append(f"{size} modules: final flood {ms(f.finals)} vs neighbour-average "
                     f"{ms(na.finals)} ({diff_text(w)}), rounds {np.mean(f.rounds_final):.1f} "
                     f"vs {np.mean(na.rounds_final):.1f} ({ratio:.1%})")
    v = both(*verdicts)
    if v == REPRODUCED and max(ratios) > FEW_ROUNDS:
        v = PARTLY
    return Claim(
        "beyond-flood", "beyond the paper (exact agreement in a few rounds)",
        f"agree-all with flood agreement, which ends exactly at neighbour-average's limit, "
        f"learns as neighbour-average agree-all does (equivalent within ±10% of its final), "
        f"with at most {FEW_ROUNDS:.0%} of its rounds.", SUPPORTED[v], "; ".join(parts),
        "flood relays every module's record and takes the (n_i + 1)-weighted mean: the "
        "value neighbour-average converges to, without its tolerance. The two differ only "
        "where neighbour-average stops short of its limit.")


CLAIMS = [step_beats_dgaps, step_reward_lower, agreement_matches_common, step_learns_later,
          dgaps_near_random, agreement_above_common, modified_reward, similar_stuck,
          experience_earlier, scale_matters, agreement_matches_central,
          agreement_matches_central_early, agreement_below_central_20, table1_nongait, compact_gaits, pairwise_closes_the_gap,
          flood_matches_neighbour_average]


def judge(ev: Evidence) -> list[Claim]:
    """Every claim, in the report's order, with Holm over the table's tests."""
    return judged(CLAIMS, ev)
