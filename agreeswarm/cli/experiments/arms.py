"""The experiments of the paper's Sect. 4: profiles, the learning setups (arms), figures.

Profiles fix the episodes and seeds; every other setting follows the paper or
MODEL.md. An arm is one learning setup, run once per seed. Arms that two figures
share (Fig. 2a and 2b share ``dgaps`` and ``common-reward``; Fig. 4b and the
beyond-the-paper row share ``centralized`` and ``agree-all``) are one arm.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from ...rules.config import RunConfig


@dataclass(frozen=True)
class Profile:
    name: str
    fig2_episodes: int  # Fig. 2a, 2b and 3b (the Sect. 4.2 rates)
    fig4_episodes: int  # Fig. 4a, 4b, Table 1 and the beyond-the-paper rows
    seeds: int
    study: str = "paper"  # the paper's experiments, the sensitivity or the scaling study
    # scaling: (modules, episodes) of the swarm runs that check the engine's traffic count
    swarm_check: tuple[tuple[int, int], ...] = ()


PROFILES = {
    "tiny": Profile("tiny", 30, 20, 2),
    "quick": Profile("quick", 10_000, 3_000, 10),
    "paper": Profile("paper", 100_000, 10_000, 10),
    "sensitivity": Profile("sensitivity", 10_000, 3_000, 10, "sensitivity"),
    "tiny-sensitivity": Profile("tiny-sensitivity", 30, 20, 2, "sensitivity"),
    "scaling": Profile("scaling", 0, 4_000, 5, "scaling", ((15, 10), (40, 4), (100, 2))),
    "tiny-scaling": Profile("tiny-scaling", 0, 20, 2, "scaling", ((15, 2),)),
    # the study's episodes, sizes and checks are its Setup's (study.py)
    "study": Profile("study", 0, 0, 20, "study"),
    "study-tiny": Profile("study-tiny", 0, 0, 2, "study"),
}

# The paper's Sect. 4.2 schedule (Fig. 2, 3b): alpha 0.01 -> 0.001, beta 1 -> 3, 7,000 episodes.
SECT42 = dict(alpha_start=0.01, alpha_end=0.001, alpha_episodes=7000,
              beta_start=1.0, beta_end=3.0, beta_episodes=7000)


def fig4_schedule(alpha: float) -> dict:
    """Fig. 4: alpha from ``alpha`` to a tenth over 1,500 episodes, beta 1 -> 3 over 1,500
    (MODEL.md choice), rates used as they are (alpha_scale = 1, MODEL.md choice)."""
    return dict(alpha_start=alpha, alpha_end=alpha / 10, alpha_episodes=1500,
                beta_start=1.0, beta_end=3.0, beta_episodes=1500, alpha_scale=1.0)


@dataclass(frozen=True)
class Arm:
    """One learning setup, run once per seed."""
    group: str  # folder under runs/: fig2, fig4a, fig4b
    label: str  # folder under the group
    legend: str
    settings: dict = field(hash=False, compare=False)
    length: str = "fig2"  # which profile episode count applies: fig2 or fig4

    @property
    def key(self) -> str:
        return f"{self.group}/{self.label}"

    def config(self, profile: Profile, seed: int) -> RunConfig:
        episodes = profile.fig2_episodes if self.length == "fig2" else profile.fig4_episodes
        # the paper's figures use its Alg. 2 unless an arm names another scheme
        settings = {"agreement": "neighbour-average", **self.settings}
        return RunConfig(**settings, episodes=episodes, seed=seed).resolved()


def _arms() -> dict[str, Arm]:
    arms = []
    for cond in ("dgaps", "common-reward", "agree-reward", "agree-reward-step"):
        arms.append(Arm("fig2", cond, cond, dict(modules=15, condition=cond, alpha_scale=1.0,
                                                 **SECT42)))
    for scale in (1, 10):
        arms.append(Arm("fig2", f"agree-all-x{scale}", f"agree-all, alpha x{scale}",
                        dict(modules=15, condition="agree-all", **SECT42,
                             alpha_scale=float(scale))))
    for group, modules, alpha in (("fig4a", 15, 0.1), ("fig4b", 20, 0.2)):
        for cond in ("centralized", "dgaps", "agree-all"):
            arms.append(Arm(group, cond, cond, dict(modules=modules, condition=cond,
                                                    **fig4_schedule(alpha)), "fig4"))
    arms.append(Arm("fig4b", "agree-all-pairwise", "agree-all, pairwise (beyond the paper)",
                    dict(modules=20, condition="agree-all", agreement="pairwise",
                         **fig4_schedule(0.2)), "fig4"))
    for group, modules, alpha in (("fig4a", 15, 0.1), ("fig4b", 20, 0.2)):
        arms.append(Arm(group, "agree-all-flood", "agree-all, flood (beyond the paper)",
                        dict(modules=modules, condition="agree-all", agreement="flood",
                             **fig4_schedule(alpha)), "fig4"))
    return {a.key: a for a in arms}


ARMS = _arms()

# figure -> (title, arms drawn)
FIGURES = {
    "fig2a": ("Fig. 2a: agreement on reward, 15 modules (T=50)",
              ["fig2/dgaps", "fig2/common-reward", "fig2/agree-reward", "fig2/agree-reward-step"]),
    "fig2b": ("Fig. 2b: agreement on reward and experience, 15 modules (T=50)",
              ["fig2/dgaps", "fig2/common-reward", "fig2/agree-all-x1", "fig2/agree-all-x10"]),
    "fig4a": ("Fig. 4a: 15 modules (T=50), alpha 0.1 -> 0.01 (dashed: beyond the paper)",
              ["fig4a/centralized", "fig4a/dgaps", "fig4a/agree-all", "fig4a/agree-all-flood"]),
    "fig4b": ("Fig. 4b: 20 modules (T=100), alpha 0.2 -> 0.02 (dashed: beyond the paper)",
              ["fig4b/centralized", "fig4b/dgaps", "fig4b/agree-all", "fig4b/agree-all-pairwise",
               "fig4b/agree-all-flood"]),
}

# Table 1 of the paper: mean non-gait runs out of 10, +- s.e., over 10 policies
PAPER_TABLE1 = {
    "dgaps": ((10.0, 0.0), (10.0, 0.0)),
    "centralized": ((0.1, 0.1), (5.0, 1.7)),
    "agree-all": ((1.1, 1.0), (6.0, 1.6)),
}
TABLE1_NAMES = {"dgaps": "Distributed GAPS (DGAPS)", "centralized": "Centralized GAPS",
                "agree-all": "DGAPS with agreement on R^i and C^i"}

# relative cost of an episode by condition (15 modules, T = 50 is 1); for the ETA only
COST = {"dgaps": 1.0, "common-reward": 1.0, "centralized": 1.0, "agree-reward-step": 1.3,
        "agree-reward": 1.6, "agree-all": 2.3}


def episode_cost(cfg: RunConfig) -> float:
    c = 1.2 if cfg.agreement.startswith("flood") else COST.get(cfg.condition, 2.0)
    return c * cfg.modules * cfg.steps / 750.0
