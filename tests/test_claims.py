"""The verdict of each paper claim flips at its stated threshold, on synthetic results.

Every arm gets runs with chosen final values, learning times, stuck counts and test
configurations; each test moves one quantity across one threshold and checks the
verdict on either side. A claim is judged as in its table (``judged``): Holm over its own
tests here."""
import numpy as np
import pytest

from agreeswarm.cli.experiments import claims as C
from agreeswarm.cli.experiments.analysis import ArmData
from agreeswarm.cli.experiments.arms import ARMS

SPREAD = np.array([1.0, 2.0, 3.0, 4.0, 5.0]) - 3.0  # five runs, s.e. of a mean 0.71
EPISODES = 400
TIGHT = 3.0 + SPREAD * 0.1  # finals near 3: each run reaches 80% of 3 at its learning time


def runs(mean, lt=100, stuck=5.0, used=None, tests=None, curve=None):
    """An arm's runs: finals ``mean + SPREAD``; the smoothed curve at half its final value
    until the learning time, then at it; ``stuck`` of 10 per policy."""
    finals = float(mean) + SPREAD if np.isscalar(mean) else np.asarray(mean, float)
    lts = np.broadcast_to(np.asarray(lt, float), (5,))
    sm = np.empty((5, EPISODES))
    for i in range(5):
        sm[i] = np.where(np.arange(EPISODES) >= lts[i], finals[i], 0.5 * finals[i])
    if curve is not None:
        sm[:] = curve
    stucks = np.broadcast_to(np.asarray(stuck, float), (5,))
    per_test = tests if tests is not None else [
        {"reward_T": 0.0, "agreed_T": 0.0, "stuck": True, "neighbours_last_window": 2.0,
         "width_final": 5}]
    evals = [{"stuck": float(s), "per_test": per_test, "run": "x"} for s in stucks]
    return finals, sm, np.asarray(used if used is not None else finals, float), evals


def evidence(**arms) -> C.Evidence:
    """Every arm neutral (final 3, learning time 100, 5 stuck), but those given."""
    D = {}
    for key, arm in ARMS.items():
        finals, sm, used, evals = arms.get(key.replace("/", "_").replace("-", "_"),
                                           runs(3.0))
        D[key] = ArmData(arm, list(range(5)), sm, finals, used, np.zeros(5), evals)
    return C.Evidence(D, {15: (0.0, 0.0), 20: (0.0, 0.0)})


def verdict(fn, **arms) -> str:
    return C.judged([fn], evidence(**arms))[0].verdict


def tight(m):
    return runs(np.full(5, m) + SPREAD * 0.01)


def test_better_needs_a_significant_difference_in_its_direction():
    # t = d / 1.0 with 8 degrees of freedom: significant beyond about 2.3
    for d, want in ((3.0, C.REPRODUCED), (1.5, C.INCONCLUSIVE), (-1.0, C.INCONCLUSIVE),
                    (-3.0, C.NOT)):
        assert verdict(C.step_beats_dgaps, fig2_agree_reward_step=runs(3.0 + d),
                       fig2_dgaps=runs(3.0)) == want, d
    # equivalent within 10%, no difference: not better
    assert verdict(C.step_beats_dgaps, fig2_agree_reward_step=tight(30.0),
                   fig2_dgaps=tight(30.0)) == C.NOT


def test_same_needs_equivalence_within_ten_percent():
    # no significant difference, but too wide to show equivalence: inconclusive
    assert verdict(C.agreement_matches_common, fig2_common_reward=runs(3.0),
                   fig2_agree_reward=runs(4.0)) == C.INCONCLUSIVE
    near = tight(32.0)  # significant, but 7% apart: inside the margin of 3
    far = tight(40.0)  # significant, 33% apart
    for other, want in ((tight(30.0), C.REPRODUCED), (near, C.REPRODUCED), (far, C.NOT)):
        assert verdict(C.agreement_matches_common, fig2_common_reward=tight(30.0),
                       fig2_agree_reward=other) == want


def test_step_estimates_below_the_true_reward_and_lower_rewards_learned():
    below = np.full(5, 3.0) + SPREAD - 6.0  # t = 6: significant after Holm over 4 p-values
    assert verdict(C.step_reward_lower, fig2_agree_reward_step=runs(3.0, used=below),
                   fig2_agree_reward=runs(9.0)) == C.REPRODUCED
    # the estimates are low, but agree-reward-step learns more: its consequence fails
    assert verdict(C.step_reward_lower, fig2_agree_reward_step=runs(9.0, used=below + 6.0),
                   fig2_agree_reward=runs(3.0)) == C.PARTLY
    assert verdict(C.step_reward_lower, fig2_agree_reward_step=runs(
        3.0, used=np.full(5, 3.0) + SPREAD + 6.0)) == C.NOT  # estimates above


def test_later_learning_uses_the_learning_times():
    slow = runs(TIGHT, lt=[300, 310, 320, 330, 340])
    fast = runs(TIGHT, lt=[100, 110, 120, 130, 140])
    assert verdict(C.step_learns_later, fig2_agree_reward_step=slow,
                   fig2_agree_reward=fast) == C.REPRODUCED
    assert verdict(C.step_learns_later, fig2_agree_reward_step=fast,
                   fig2_agree_reward=slow) == C.NOT


@pytest.mark.parametrize("dgaps, want", [(tight(0.5), C.REPRODUCED), (tight(0.95), C.REPRODUCED),
                                         (tight(1.05), C.NOT), (tight(2.0), C.NOT),
                                         (runs(0.5), C.INCONCLUSIVE)])
def test_dgaps_near_random_is_equivalence_within_a_quarter_of_the_way(dgaps, want):
    # random 0 (n = 200, no spread here), common-reward 4: the margin is a quarter, 1.
    # Runs 0.02 apart decide it on either side of 1; runs 1.6 apart (SD) at 0.5 cannot
    assert verdict(C.dgaps_near_random, fig2_dgaps=dgaps,
                   fig2_common_reward=runs(4.0)) == want


def test_dgaps_near_random_reads_the_random_policy_as_a_sample():
    ev = evidence(fig2_dgaps=tight(0.5), fig2_common_reward=runs(4.0))
    ev.random[15] = (0.5, 0.2)  # SE 0.2 over 200 tests: SD 2.8
    c = C.judged([C.dgaps_near_random], ev)[0]
    assert c.verdict == C.REPRODUCED and "0.50 ± 0.20 (SE, n = 200)" in c.evidence
    ev.random[15] = (0.5, 2.0)  # SD 28: the baseline too spread to show equivalence
    assert C.judged([C.dgaps_near_random], ev)[0].verdict == C.INCONCLUSIVE


def _per_run(values):
    """Each run's smoothed curve flat at its value: the runs' areas are ``values``."""
    return np.asarray(values, float)[:, None] * np.ones((5, EPISODES))


@pytest.mark.parametrize("areas, want", [([1.2] * 5, C.REPRODUCED), ([1.0] * 5, C.NOT),
                                         ([0.8] * 5, C.NOT),
                                         ([-0.9, 3.1, 1.1, 2.1, 0.1], C.INCONCLUSIVE)])
def test_agreement_above_common_compares_the_areas_under_the_runs_curves(areas, want):
    # common-reward's runs at 1 every episode; agree-reward's per run as given: above,
    # equal (equivalent within 10%: not better), below, and too spread to tell
    assert verdict(C.agreement_above_common, fig2_agree_reward=runs(3.0, curve=_per_run(areas)),
                   fig2_common_reward=runs(3.0, curve=np.ones(EPISODES))) == want


def test_agreement_above_common_ranks_its_runs_by_area_not_by_share_of_episodes():
    # above common-reward in the first 60% of the episodes, far below after: a larger share,
    # a smaller area
    curve = np.where(np.arange(EPISODES) < 0.6 * EPISODES, 1.1, 0.0)
    c = C.judged([C.agreement_above_common], evidence(
        fig2_agree_reward=runs(3.0, curve=curve),
        fig2_common_reward=runs(3.0, curve=np.ones(EPISODES))))[0]
    assert c.verdict == C.NOT and "in 60% of the episodes" in c.evidence


def _configs(n_below, n_above, ratio_below=0.5):
    below = [{"reward_T": 2.0, "agreed_T": 2.0 * ratio_below, "stuck": False,
              "neighbours_last_window": 2.0, "width_final": 5}] * n_below
    above = [{"reward_T": 2.0, "agreed_T": 2.2, "stuck": False,
              "neighbours_last_window": 2.0, "width_final": 5}] * n_above
    return below + above


@pytest.mark.parametrize("n_below, ratio, want", [(3, 0.5, C.REPRODUCED), (3, 0.9, C.PARTLY),
                                                  (2, 0.5, C.NOT)])
def test_modified_reward_flips_at_three_quarters_and_a_ratio_of_0_9(n_below, ratio, want):
    # 3 of 4 below (75%) with mean ratio < 0.9; 3 of 4 with ratio 0.9 (mean 0.95); 2 of 4
    t = _configs(n_below, 4 - n_below, ratio)
    arms = {k: runs(3.0, tests=t) for k in ("fig2_common_reward", "fig2_agree_reward",
                                            "fig2_agree_reward_step", "fig2_dgaps")}
    assert verdict(C.modified_reward, **arms) == want


def test_the_most_face_contacts_of_n_cells():
    from agreeswarm.cli.experiments.analysis import max_face_contacts
    # 1 cell, a domino, an L or line of 3, the 2x2 square, 2x3, 3x3, 5x3 (the Fig. 3a robot)
    assert [max_face_contacts(n) for n in (1, 2, 3, 4, 6, 9, 15)] == [0, 1, 2, 4, 7, 12, 22]


def test_neighbour_average_limit_is_at_least_its_floor_and_the_paper_example_below():
    from agreeswarm.cli.experiments.analysis import agreement_floor, paper_floor
    rng = np.random.default_rng(0)
    pos = np.array([(x, y) for y in range(3) for x in range(5)] + [(5, 0), (6, 0), (7, 0)])
    n = (np.abs(pos[:, None] - pos[None]).sum(-1) == 1).sum(1)  # face neighbours
    for _ in range(200):
        R = rng.exponential(1.0, len(pos)) * (rng.random(len(pos)) < 0.4)
        limit = np.sum((n + 1) * R) / np.sum(n + 1)
        assert limit >= agreement_floor(R.mean(), n.mean()) - 1e-12
    R = np.where(n == n.min(), 1.0, 0.0)  # all reward on the one-neighbour modules: the floor
    assert np.sum((n + 1) * R) / np.sum(n + 1) == pytest.approx(agreement_floor(R.mean(),
                                                                                n.mean()))
    assert paper_floor() == pytest.approx(72 / 59) and paper_floor() > 0.63


def test_modified_reward_checks_each_configuration_against_the_floor():
    def tests(agreed):  # R = 2, mean face neighbours 2: floor 4 / 3
        return [{"reward_T": 2.0, "agreed_T": agreed, "stuck": False, "min_reward_T": 0.0,
                 "neighbours_T": 2.0, "neighbours_last_window": 2.0, "width_final": 5}]
    arms = {k: runs(3.0, tests=tests(1.4)) for k in ("fig2_common_reward", "fig2_agree_reward",
                                                   "fig2_agree_reward_step", "fig2_dgaps")}
    c = C.judged([C.modified_reward], evidence(**arms))[0]
    assert "met in every one" in c.evidence and "NOT" not in c.evidence
    assert "72 / 59 = 1.22, not 0.63" in c.evidence
    arms["fig2_dgaps"] = runs(3.0, tests=tests(1.2))  # below 4 / 3: not a limit of Alg. 2
    assert "NOT met" in C.judged([C.modified_reward], evidence(**arms))[0].evidence


def test_fig4a_at_3000_episodes_reads_the_first_3000_of_the_runs():
    def long(final_early, final_late):  # 10,000 episodes: one value up to 3,000, another after
        r = runs(TIGHT)
        com = np.concatenate([np.tile(final_early + SPREAD[:, None] * 0.01, 3000),
                              np.tile(final_late + SPREAD[:, None] * 0.01, 7000)], axis=1)
        return r, com
    D = evidence().D
    for key, (early, late) in (("fig4a/agree-all", (3.0, 9.0)), ("fig4a/centralized",
                                                                 (3.0, 3.0))):
        (finals, _, used, evals), com = long(early, late)
        sm = np.stack([np.convolve(c, np.ones(100) / 100)[:len(c)] for c in com])
        D[key] = ArmData(ARMS[key], list(range(5)), sm, com[:, -1000:].mean(axis=1), used,
                         np.zeros(5), evals, com=com)
    ev = C.Evidence(D, {15: (0.0, 0.0), 20: (0.0, 0.0)})
    late, early = C.judged([C.agreement_matches_central, C.agreement_matches_central_early],
                           ev)
    assert late.verdict == C.PARTLY  # finals 9 vs 3 after 10,000 (learning times alike)
    assert early.verdict == C.REPRODUCED  # 3 vs 3 in the first 3,000
    assert "first 3,000 episodes" in early.evidence
    assert verdict(C.agreement_matches_central_early) == C.NA  # runs of 400 episodes


@pytest.mark.parametrize("case, want", [("all-equivalent", C.REPRODUCED),
                                        ("one-equivalent", C.PARTLY),
                                        ("two-different", C.NOT),
                                        ("all-wide", C.INCONCLUSIVE)])
def test_similar_stuck_needs_each_pair_equivalent_within_one_test(case, want):
    base = [5.0, 5.1, 4.9, 5.0, 5.0]
    wide = [2.0, 9.0, 5.0, 8.0, 3.0]  # SD 3: equivalence within 1 cannot be shown
    high = [9.0, 10.0, 9.0, 10.0, 9.5]
    stucks = {"fig2_common_reward": base, "fig2_agree_reward": base,
              "fig2_agree_reward_step": {"all-equivalent": base, "one-equivalent": wide,
                                         "two-different": high, "all-wide": wide}[case]}
    if case == "all-wide":
        stucks.update(fig2_common_reward=[3.0, 8.0, 6.0, 9.0, 2.0],
                      fig2_agree_reward=[9.0, 2.0, 4.0, 7.0, 6.0])
    ev = evidence(**{k: runs(3.0, stuck=v) for k, v in stucks.items()})
    assert C.judged([C.similar_stuck], ev)[0].verdict == want


def test_experience_earlier_needs_both_comparisons():
    early = runs(TIGHT, lt=[50, 55, 60, 65, 70])
    late = runs(TIGHT, lt=[300, 310, 320, 330, 340])
    # the level is 80% of common-reward's final (2.4): reached at the learning time
    assert verdict(C.experience_earlier, fig2_agree_all_x10=early, fig2_common_reward=late,
                   fig2_dgaps=late) == C.REPRODUCED
    assert verdict(C.experience_earlier, fig2_agree_all_x10=early, fig2_common_reward=late,
                   fig2_dgaps=runs(TIGHT, lt=[52, 57, 62, 67, 72])) == C.PARTLY
    assert verdict(C.experience_earlier, fig2_agree_all_x10=late, fig2_common_reward=early,
                   fig2_dgaps=early) == C.NOT


def test_scale_matters_compares_x10_with_x1():
    early = runs(TIGHT, lt=[50, 55, 60, 65, 70])
    late = runs(TIGHT, lt=[300, 310, 320, 330, 340])
    assert verdict(C.scale_matters, fig2_agree_all_x10=early,
                   fig2_agree_all_x1=late) == C.REPRODUCED
    assert verdict(C.scale_matters, fig2_agree_all_x10=late, fig2_agree_all_x1=early) == C.NOT


def test_agreement_matches_central_needs_final_and_learning_time():
    assert verdict(C.agreement_matches_central, fig4a_agree_all=runs(TIGHT),
                   fig4a_centralized=runs(TIGHT)) == C.REPRODUCED  # both equivalent
    assert verdict(C.agreement_matches_central) == C.INCONCLUSIVE  # finals too spread
    slow = runs(TIGHT, lt=[300, 310, 320, 330, 340])
    assert verdict(C.agreement_matches_central, fig4a_agree_all=slow,
                   fig4a_centralized=runs(TIGHT)) == C.PARTLY
    assert verdict(C.agreement_matches_central, fig4a_agree_all=runs(
        np.full(5, 90.0) + SPREAD * 0.01, lt=[300, 310, 320, 330, 340]),
        fig4a_centralized=runs(np.full(5, 3.0) + SPREAD * 0.01)) == C.NOT


def test_agreement_below_central_at_20_modules():
    assert verdict(C.agreement_below_central_20, fig4b_centralized=runs(6.5),
                   fig4b_agree_all=runs(3.0)) == C.REPRODUCED
    assert verdict(C.agreement_below_central_20, fig4b_centralized=runs(3.0),
                   fig4b_agree_all=runs(6.5)) == C.NOT


HOLDS = {"fig4a_dgaps": 10, "fig4b_dgaps": 10, "fig4a_centralized": 1, "fig4b_centralized": 3,
         "fig4a_agree_all": 2, "fig4b_agree_all": 4}  # every part of Table 1 holds
WIDE = [2.0, 9.0, 5.0, 8.0, 3.0]  # SD 3: no part decided


@pytest.mark.parametrize("change, want", [
    ({}, C.REPRODUCED),
    ({"fig4a_dgaps": 5}, C.PARTLY),  # DGAPS not always stuck at 15
    ({"fig4a_dgaps": 9.5}, C.REPRODUCED),  # within one test of 10
    ({"fig4a_dgaps": 5, "fig4b_dgaps": 5, "fig4a_agree_all": 1, "fig4b_agree_all": 0.5,
      "fig4a_centralized": 6, "fig4b_centralized": 4}, C.NOT),  # every part fails
    ({k: WIDE for k in HOLDS}, C.INCONCLUSIVE)])
def test_table1_tests_each_part_and_needs_them_all(change, want):
    ev = evidence(**{k: runs(3.0, stuck=v) for k, v in {**HOLDS, **change}.items()})
    assert C.judged([C.table1_nongait], ev)[0].verdict == want


def test_table1_at_15_modules_tests_the_parts_without_20():
    parts = C.table1_parts(evidence(**{k: runs(3.0, stuck=v) for k, v in HOLDS.items()}),
                           sizes=("fig4a",))
    assert [name for name, _, _ in parts] == ["DGAPS stuck in 10 of 10 at 15",
                                              "agreement above centralized at 15",
                                              "centralized below 5 of 10 at 15"]
    assert all(v == C.REPRODUCED for _, v, _ in parts)


def test_the_family_note_names_a_difference_that_holm_takes_away():
    from agreeswarm.cli.experiments.stats import compare, welch
    a, b = np.array([3.0, 3.1, 3.2, 3.3, 3.4]), np.array([2.0, 2.1, 2.2, 2.3, 2.4])
    w = welch(a, b)
    assert w.p < 0.05  # the 95% CI excludes 0 before any correction
    lost = compare(w, 0.1 * w.mean_b, adjusted=(1.0, 0.2))  # not significant after Holm
    kept = compare(w, 0.1 * w.mean_b, adjusted=(1.0, 0.01))
    assert "excludes 0 before the correction" in C._family_note(lost)
    assert C._family_note(kept) == ""
    same = compare(welch(a, a + 0.01), 0.3, adjusted=(0.01, 1.0))  # CI spans 0: no note
    assert C._family_note(same) == ""


def test_compact_gaits_compares_the_neighbours_of_gait_tests():
    def with_neighbours(n):
        return runs(3.0, tests=[{"reward_T": 1.0, "agreed_T": 1.0, "stuck": False,
                                 "neighbours_last_window": n + d, "width_final": 5}
                                for d in (-0.1, 0.0, 0.1)], stuck=0.0)
    ev = evidence(fig4b_agree_all=with_neighbours(3.0), fig4b_centralized=with_neighbours(2.0))
    # each policy has the same tests, so the per-policy means do not vary: p is 0
    assert C.compact_gaits(ev).verdict == C.REPRODUCED
    ev = evidence(fig4b_agree_all=with_neighbours(2.0), fig4b_centralized=with_neighbours(3.0))
    assert C.compact_gaits(ev).verdict == C.NOT


def test_pairwise_closes_the_gap_cases():
    tight = lambda m: runs(np.full(5, m) + SPREAD * 0.1)  # noqa: E731
    # the paper's gap, and pairwise matches centralized and beats neighbour-average
    assert verdict(C.pairwise_closes_the_gap, fig4b_centralized=tight(6.0),
                   fig4b_agree_all=tight(3.0), fig4b_agree_all_pairwise=tight(6.0)) \
        == C.SUPPORTED[C.REPRODUCED]
    # no gap here, but pairwise matches centralized and differs from neighbour-average
    assert verdict(C.pairwise_closes_the_gap, fig4b_centralized=tight(6.0),
                   fig4b_agree_all=tight(9.0), fig4b_agree_all_pairwise=tight(6.0)) \
        == C.SUPPORTED[C.PARTLY]
    # pairwise far from centralized
    assert verdict(C.pairwise_closes_the_gap, fig4b_centralized=tight(6.0),
                   fig4b_agree_all=tight(9.0), fig4b_agree_all_pairwise=tight(1.0)) \
        == C.SUPPORTED[C.NOT]


def test_flood_matches_neighbour_average_with_a_few_percent_of_its_rounds():
    ev = evidence(**{f"{g}_{a}": runs(TIGHT.copy()) for g in ("fig4a", "fig4b")
                     for a in ("agree_all", "agree_all_flood")})
    for g in ("fig4a", "fig4b"):
        ev.D[f"{g}/agree-all"].rounds_final[:] = 400.0
        ev.D[f"{g}/agree-all-flood"].rounds_final[:] = 12.0
    assert C.flood_matches_neighbour_average(ev).verdict == C.SUPPORTED[C.REPRODUCED]
    ev.D["fig4b/agree-all-flood"].rounds_final[:] = 40.0  # 10% of the rounds
    assert C.flood_matches_neighbour_average(ev).verdict == C.SUPPORTED[C.PARTLY]
    ev.D["fig4b/agree-all-flood"].rounds_final[:] = 12.0
    ev.D["fig4a/agree-all-flood"].finals[:] = 30.0 + SPREAD * 0.01  # far off
    assert C.flood_matches_neighbour_average(ev).verdict == C.SUPPORTED[C.PARTLY]


def test_every_claim_is_judged_and_named_once():
    out = C.judge(evidence())
    assert len(out) == len(C.CLAIMS) == len({c.id for c in out})
    assert all(c.verdict in set(C.SUPPORTED) | set(C.SUPPORTED.values()) for c in out)
