"""The world's books: what it counts as a run goes (missed actions, where a step's time
goes, restarts, replays, the dropped messages), kept across a resume in its checkpoint
and reported in ``summary.json``."""
from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class Books:
    missed: int = 0  # actions that missed the deadline
    step_time: float = 0.0  # seconds in the timesteps
    end_time: float = 0.0  # seconds from an episode's end to every module's done
    end_rounds: int = 0  # agreement rounds at the episodes' ends
    # of the timesteps: observing and sending, waiting for the actions, arbitrating
    phases: list = field(default_factory=lambda: [0.0, 0.0, 0.0])
    restarts: list = field(default_factory=list)  # {module, episode, generation, cause}
    replays: list = field(default_factory=list)  # {episode, generation, cause}

    @classmethod
    def resumed(cls, meta: dict, bad) -> "Books":
        """The books as a checkpoint's ``meta`` left them; ``bad``, the world's BadCounter,
        gets its counts back."""
        c = meta["counts"]
        bad.counts, bad.late = dict(c["bad"]), c["late"]
        return cls(c["missed"], c["step_time"], c.get("end_time", 0.0), c.get("end_rounds", 0),
                   restarts=meta["restarts"], replays=meta.get("replays", []))

    def meta(self, bad) -> dict:
        """What a checkpoint keeps of them, and of ``bad``."""
        return {"restarts": self.restarts, "replays": self.replays,
                "counts": {"missed": self.missed, "step_time": self.step_time,
                           "end_time": self.end_time, "end_rounds": self.end_rounds,
                           "bad": dict(bad.counts), "late": bad.late}}

    def restart(self, module: int, episode: int, generation: int, cause: str) -> None:
        self.restarts.append({"module": module, "episode": episode, "generation": generation,
                              "cause": cause})

    def cause_of_restart(self, module: int, cause: str) -> None:
        """The cause a restarted module gives for the process before it (its ``ready``)."""
        for r in reversed(self.restarts):
            if r["module"] == module:
                r["cause"] = cause
                return

    def summary(self, episodes: int, steps: int, bad, module_bad: dict) -> dict:
        """summary.json's swarm fields; ``bad``: the world's BadCounter; ``module_bad``:
        each module's dropped messages, by reason."""
        total = bad.total + sum(sum(v.values()) for v in module_bad.values())
        steps = max(episodes * steps, 1)
        return {
            "bad_messages": {"total": total, "world": dict(bad.counts), "modules": module_bad},
            "late_messages": bad.late,
            "missed_actions": self.missed,
            "mean_step_ms": round(1e3 * self.step_time / steps, 4),
            # where a timestep's time goes, as the world sees it
            "step_phases_ms": {k: round(1e3 * v / steps, 4) for k, v in
                               zip(("observe_and_send", "wait_for_actions", "arbitrate"),
                                   self.phases)},
            # from the episode's end to every module's update: agreement, and the update
            "mean_end_ms": round(1e3 * self.end_time / max(episodes, 1), 4),
            "mean_round_ms": round(1e3 * self.end_time / self.end_rounds, 4)
            if self.end_rounds else None,
            "restarts": self.restarts,
            "replays": self.replays,
        }
