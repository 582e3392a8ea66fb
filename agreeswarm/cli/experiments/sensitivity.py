"""``swarm reproduce --profile sensitivity``: which paper claims depend on MODEL.md's choices.

Each choice is varied alone from the defaults, plus simultaneous arbitration with
wall support. Under each setting, ``dgaps``, ``common-reward`` and ``agree-reward``
learn at the Sect. 4.2 rates (under ``tether`` only the first two, which do not
agree); under the arbitration rules the Fig. 4a conditions learn too, and their
policies are tested as Table 1's are. The claims are judged per setting with the
same functions as the main report (``claims.py``); the report says which verdicts
move away from the defaults' and under which setting.
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from ...files.outputs import provenance, write_json
from .stats import mean_se, welch
from .analysis import ArmData, num, random_policy_baseline, sig
from .arms import SECT42, Arm, Profile, fig4_schedule
from .claims import (REPRODUCED, Claim, Evidence, agreement_above_common,
                     agreement_matches_central, agreement_matches_common, all_of, better,
                     diff_text, dgaps_near_random, judged, ms, p_text, parts_text,
                     table1_parts)
from .report import md_table, plot, timing_text, write_csv

# setting -> the RunConfig fields it changes from the defaults
SETTINGS = {
    "default": {},
    "simultaneous": {"arbitration": "simultaneous"},
    "simultaneous-greedy": {"arbitration": "simultaneous-greedy"},
    "wall-support": {"wall_support": True},
    "true-corners": {"corners": "true"},
    "connectivity-8": {"connectivity": "8"},
    "tether": {"connectivity": "tether"},
    "init-scale-1": {"init_scale": 1.0},
    "simultaneous+wall": {"arbitration": "simultaneous", "wall_support": True},
}
FIG2 = ("dgaps", "common-reward", "agree-reward")
FIG4_SETTINGS = ("default", "simultaneous", "simultaneous-greedy")
FIG4 = ("centralized", "dgaps", "agree-all")


def _conditions(setting: str) -> tuple[str, ...]:
    return FIG2[:2] if SETTINGS[setting].get("connectivity") == "tether" else FIG2


def _arms() -> dict[str, Arm]:
    arms = []
    for s, over in SETTINGS.items():
        for cond in _conditions(s):
            arms.append(Arm(f"sens-{s}", cond, cond, dict(modules=15, condition=cond,
                                                           alpha_scale=1.0, **SECT42, **over)))
    for s in FIG4_SETTINGS:
        for cond in FIG4:
            arms.append(Arm(f"sens4a-{s}", cond, cond, dict(
                modules=15, condition=cond, **fig4_schedule(0.1), **SETTINGS[s]), "fig4"))
    return {a.key: a for a in arms}


ARMS = _arms()


def _evidence(D: dict[str, ArmData], s: str, rnd: tuple[float, float]) -> Evidence:
    """One setting's arms under the keys the claims read (fig2/..., fig4a/...)."""
    view = {f"fig2/{c}": D[f"sens-{s}/{c}"] for c in _conditions(s)}
    if s in FIG4_SETTINGS:
        view.update({f"fig4a/{c}": D[f"sens4a-{s}/{c}"] for c in FIG4})
    return Evidence(view, {15: rnd})


def _ordering(ev: Evidence) -> Claim:
    """Fig. 2a's ordering: common reward significantly above DGAPS."""
    v, c = better(ev, ev.finals("fig2/common-reward"), ev.finals("fig2/dgaps"))
    return Claim("2a-ordering", "", "", v, f"common-reward {ms(ev.finals('fig2/common-reward'))}"
                 f" vs dgaps {ms(ev.finals('fig2/dgaps'))}; {diff_text(c)}")


def _table1_15(ev: Evidence) -> Claim:
    """Table 1's parts that a 15-module study can test (``claims.table1_parts``)."""
    parts = table1_parts(ev, sizes=("fig4a",))
    return Claim("t1-nongait-15", "", "", all_of(*(v for _, v, _ in parts)),
                 "stuck tests of 10 per policy, " + parts_text(parts))


def judge(D: dict[str, ArmData], rnd: dict[str, tuple[float, float]]) -> dict[str, dict]:
    """Per setting: each claim's (verdict, evidence), Holm over the setting's tests."""
    out = {}
    for s in SETTINGS:
        fns = [_ordering, dgaps_near_random]
        if "agree-reward" in _conditions(s):
            fns += [agreement_matches_common, agreement_above_common]
        if s in FIG4_SETTINGS:
            fns += [agreement_matches_central, _table1_15]
        out[s] = {c.id: (c.verdict, c.evidence) for c in judged(fns, _evidence(D, s, rnd[s]))}
    return out


CLAIM_NAMES = {
    "2a-ordering": "Fig. 2a's ordering: common reward significantly above DGAPS",
    "2a-dgaps-random": "DGAPS learns nothing beyond a random policy",
    "2a-agree-eq-common": "agreement at the end of episodes = common reward",
    "2a-agree-above-common": "agreement above common reward for much of the curve",
    "4a-agree-eq-central": "Fig. 4a: agreement on R and C = centralized",
    "t1-nongait-15": "Table 1, 15 modules: DGAPS stuck; agreement above centralized; "
                     "centralized below 5 of 10",
}


def baselines() -> dict[str, tuple[float, float]]:
    """A uniform random policy's CoM displacement in an episode, under each setting."""
    return {s: random_policy_baseline(15, physics=over) for s, over in SETTINGS.items()}


def dgaps_pictures(D: dict[str, ArmData], out: Path) -> str:
    """What DGAPS learns: the configuration after T steps of a test episode of each of
    its policies (defaults), drawn as the paper's Fig. 3a; returns the PNG's name."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from ...engine.evaluate import load_policies, run_test_episode
    from ...engine.render import Episode, draw_frame
    evals = D["sens-default/dgaps"].evals[:6]
    fig, axes = plt.subplots(2, 3, figsize=(12, 5.5), squeeze=False)
    for ax, e in zip(axes.ravel(), evals):
        cfg, theta = load_policies(e["run"])
        ep = run_test_episode(theta, cfg, 0)
        T = cfg.steps
        show = Episode(ep.positions[:T + 1], ep.actions[:T], ep.moved[:T], "")
        draw_frame(ax, show, T, title=False)
        ax.set_title(f"dgaps seed {cfg.seed}, test 0 at t = T: CoM {show.com(T):+.1f}, "
                     f"{'stuck' if e['per_test'][0]['stuck'] else 'gait'}", fontsize=8)
    for ax in axes.ravel()[len(evals):]:
        ax.axis("off")
    fig.suptitle("What DGAPS learns (Sect. 4.2 rates, defaults): configurations after T "
                 "steps of a test episode, as the paper's Fig. 3a", fontsize=9)
    fig.tight_layout()
    fig.savefig(out / "dgaps_configurations.png", dpi=90)
    plt.close(fig)
    return "dgaps_configurations.png"


def write(out: Path, profile: Profile, seeds: int, D: dict[str, ArmData], timing: dict) -> dict:
    """report.md, sensitivity.csv, verdicts.csv and headline.json of the study."""
    rnd = baselines()
    verdicts = judge(D, rnd)
    for s in SETTINGS:
        plot(out / f"fig2a-{s}.png", f"Sect. 4.2 rates, 15 modules: {s}",
             [D[f"sens-{s}/{c}"] for c in _conditions(s)])
    picture = dgaps_pictures(D, out)
    rows = []
    for s in SETTINGS:
        f = {c: D[f"sens-{s}/{c}"].finals for c in _conditions(s)}
        w = welch(f["dgaps"], f["common-reward"])
        rows.append([s] + [num(mean_se(f[c])[0]) if c in f else None for c in FIG2]
                    + [num(mean_se(f[c])[1]) if c in f else None for c in FIG2]
                    + [sig(w.p, 4), num(rnd[s][0]), num(w.diff)] + [num(x) for x in w.ci()])
    header = (["setting"] + [f"{c}_final" for c in FIG2] + [f"{c}_se" for c in FIG2]
              + ["p_dgaps_vs_common_reward", "random_policy", "dgaps_minus_common_reward",
                 "ci95_low", "ci95_high"])
    write_csv(out / "sensitivity.csv", header, rows)
    write_csv(out / "verdicts.csv", ["setting", "claim", "verdict", "evidence"],
              [[s, k, v, e] for s, vs in verdicts.items() for k, (v, e) in vs.items()])
    h = {"profile": profile.name, "seeds": seeds, "settings": SETTINGS, "timing": timing,
         "final_performance": [dict(zip(header, r)) for r in rows],
         "verdicts": {s: {k: {"verdict": v, "evidence": e} for k, (v, e) in vs.items()}
                      for s, vs in verdicts.items()},
         "provenance": provenance()}
    write_json(out / "headline.json", h)
    (out / "report.md").write_text(markdown(profile, seeds, D, rows, verdicts, rnd, timing,
                                            picture, h))
    return h


def depends(verdicts: dict[str, dict]) -> list[str]:
    """For each claim, the settings whose verdict differs from the defaults'."""
    lines = []
    base = verdicts["default"]
    for cid, name in CLAIM_NAMES.items():
        moved = [f"{s} ({vs[cid][0]})" for s, vs in verdicts.items()
                 if s != "default" and cid in vs and vs[cid][0] != base.get(cid, (None,))[0]]
        lines.append(f"- **{name}** — defaults: {base[cid][0]}. "
                     + (f"Changes under: {', '.join(moved)}." if moved else
                        "No setting changes it."))
    return lines


def markdown(profile, seeds, D, rows, verdicts, rnd, timing, picture, h) -> str:
    L = ["# Sensitivity: which paper claims depend on MODEL.md's choices\n",
         f"`swarm reproduce --profile {profile.name}`: {seeds} runs per condition, "
         f"{profile.fig2_episodes:,} episodes at the Sect. 4.2 rates (dgaps, common-reward, "
         f"agree-reward; under `tether` only the first two), and {profile.fig4_episodes:,} "
         f"at the Fig. 4a rates (centralized, dgaps, agree-all) under the three arbitration "
         f"rules. Code: agreeswarm {h['provenance']['version']}, commit "
         f"`{h['provenance']['git_commit']}`; {time.strftime('%Y-%m-%d %H:%M')}. "
         f"{timing_text(timing)}\n",
         "Each setting changes one choice from the defaults (MODEL.md, 'The open choices as "
         "settings'):\n",
         md_table(["setting", "changes"], [[s, ", ".join(f"{k} = {v}" for k, v in o.items())
                                            or "(MODEL.md's reading)"]
                                           for s, o in SETTINGS.items()]),
         "\n## Final performance per setting (Sect. 4.2 rates, 15 modules)\n",
         f"Mean CoM displacement of the last 1,000 episodes (10% of a shorter run), mean ± "
         f"SE over the {seeds} runs (SE = SD / sqrt(n)); p of the Welch test dgaps vs "
         f"common-reward (uncorrected; the verdicts below use Holm over each setting's "
         f"tests); and a uniform random policy's displacement under the same setting (200 "
         f"episodes).\n",
         md_table(["setting", "dgaps", "common-reward", "agree-reward",
                   "dgaps - common-reward [95% CI]", "p (dgaps vs common)", "random policy"],
                  [[r[0]] + [f"{r[1 + i]:.2f} ± {r[4 + i]:.2f} (SE)" if r[1 + i] is not None
                             else "-" for i in range(3)]
                   + [f"{r[9]:+.2f} [{r[10]:+.2f}, {r[11]:+.2f}]", p_text(r[7]), r[8]]
                   for r in rows]),
         "\n## Verdicts per setting\n",
         md_table(["claim"] + list(SETTINGS),
                  [[name] + [verdicts[s][cid][0] if cid in verdicts[s] else "-"
                             for s in SETTINGS] for cid, name in CLAIM_NAMES.items()]),
         "\nFig. 4a is judged here after 3,000 episodes; the `paper` profile judges it "
         "after 10,000 and on the first 3,000 of those runs "
         "([`docs/results/paper/`](../paper/report.md), `4a-agree-eq-central` and "
         "`4a-agree-eq-central-3000`). The default's runs and those first 3,000 episodes "
         "are the same episodes (a run's first n episodes are a run of n), but Holm "
         "corrects here over one setting's tests and there over the whole verdict table, "
         "so a difference can be significant here and undecided there.\n",
         "## Which claims depend on which choice\n"]
    L += depends(verdicts)
    L += ["", _dgaps_story(D, verdicts, rnd, picture), "\n## Evidence\n"]
    for s, vs in verdicts.items():
        L.append(f"### {s}\n")
        L += [f"- {CLAIM_NAMES[k]}: **{v}**. {e}." for k, (v, e) in vs.items()]
        L.append(f"\n![{s}](fig2a-{s}.png)\n")
    L += ["## Files\n",
          "- `sensitivity.csv`, `verdicts.csv`, `headline.json`: the numbers above.",
          "- `fig2a-<setting>.png`: the learning curves under each setting; "
          f"`{picture}`: what DGAPS learns.",
          "- `runs/sens-<setting>/<condition>/seed<k>/` and `runs/sens4a-<setting>/...`: "
          "each run, as `swarm sim` writes it, with its `eval.json`."]
    return "\n".join(L) + "\n"


def _dgaps_story(D, verdicts, rnd, picture) -> str:
    ordered = [s for s, vs in verdicts.items() if vs["2a-ordering"][0] == REPRODUCED]
    above = [s for s in SETTINGS if np.mean(D[f"sens-{s}/dgaps"].finals)
             >= np.mean(D[f"sens-{s}/common-reward"].finals)]
    ev = D["sens-default/dgaps"].evals
    tests = [t for e in ev for t in e["per_test"]]
    gaits = sum(not t["stuck"] for t in tests)
    widths = np.mean([t["width_final"] for t in tests])
    heights = np.mean([t["height_final"] for t in tests])
    nbrs = np.mean([t["neighbours_last_window"] for t in tests])
    head = ("No setting reproduces Fig. 2a's ordering: in none is common reward "
            "significantly above DGAPS (Holm-adjusted p < 0.05)." if not ordered else
            f"Fig. 2a's ordering (common reward significantly above DGAPS) holds under: "
            f"{', '.join(ordered)}.")
    head += (f" DGAPS's mean final value is at least common reward's under "
             f"{', '.join(above) if above else 'no setting'}.")
    return (f"## What our DGAPS learns\n\n{head}\n\nUnder the defaults, DGAPS's policies make "
            f"{gaits} gaits in {len(tests)} test episodes (3T steps at the final beta); their "
            f"configurations end {widths:.1f} cells wide and {heights:.1f} high, with "
            f"{nbrs:.2f} face neighbours per module. The picture shows the configurations "
            f"after T steps of a test episode of each policy, as the paper's Fig. 3a shows "
            f"one of common reward's.\n\n"
            f"![what DGAPS learns]({picture})\n")
