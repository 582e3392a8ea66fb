"""The world's books: what it counts as a run goes (missed actions, where a step's time
goes, restarts, replays, the dropped messages), kept across a resume in its checkpoint
and reported in ``summary.json``."""
from __future__ import annotations

from dataclasses import asdict, dataclass, field


@dataclass
class StepPhases:
    """Seconds of the timesteps: observing and sending, waiting for the actions,
    arbitrating (summary.json's step_phases_ms, in this order)."""
    observe_and_send: float = 0.0
    wait_for_actions: float = 0.0
    arbitrate: float = 0.0


@dataclass
class Books:
    missed: int = 0  # actions that missed the deadline
    step_time: float = 0.0  # seconds in the timesteps
    end_time: float = 0.0  # seconds from an episode's end to every module's done
    end_rounds: int = 0  # agreement rounds at the episodes' ends
    phases: StepPhases = field(default_factory=StepPhases)
    restarts: list = field(default_factory=list)  # {module, episode, generation, cause}
    replays: list = field(default_factory=list)  # {episode, generation, cause}
    forgeries: list = field(default_factory=list)  # {forger, origin, seen_by, episode}

    @classmethod
    def resumed(cls, meta: dict, tally) -> "Books":
        """The books as a checkpoint's ``meta`` left them; ``tally``, the world's, gets its
        counts back."""
        c = meta["counts"]
        tally.restore(c["tally"])
        return cls(c["missed"], c["step_time"], c["end_time"], c["end_rounds"],
                   restarts=meta["restarts"], replays=meta["replays"],
                   forgeries=meta["forgeries"])

    def meta(self, tally) -> dict:
        """What a checkpoint keeps of them, and of the world's ``tally``."""
        return {"restarts": self.restarts, "replays": self.replays,
                "forgeries": self.forgeries,
                "counts": {"missed": self.missed, "step_time": self.step_time,
                           "end_time": self.end_time, "end_rounds": self.end_rounds,
                           "tally": tally.books()}}

    def restart(self, module: int, episode: int, generation: int, cause: str) -> None:
        self.restarts.append({"module": module, "episode": episode, "generation": generation,
                              "cause": cause})

    def forgery(self, forger: int, origin: int, seen_by: int, episode: int) -> bool:
        """A module reported a forged record; whether it is news."""
        entry = {"forger": forger, "origin": origin, "seen_by": seen_by, "episode": episode}
        if entry in self.forgeries:
            return False
        self.forgeries.append(entry)
        return True

    def forgers(self, episode: int) -> str:
        """Who forged records in ``episode``, for a failure's message ("" if nobody)."""
        found = sorted({(f["forger"], f["origin"]) for f in self.forgeries
                        if f["episode"] == episode})
        return "; ".join(f"module {a} sent its own record under a signature not its own"
                         if a == b else f"module {a} sent records of module {b} that module "
                         f"{b} did not sign" for a, b in found)

    def cause_of_restart(self, module: int, cause: str) -> None:
        """The cause a restarted module gives for the process before it (its ``ready``)."""
        for r in reversed(self.restarts):
            if r["module"] == module:
                r["cause"] = cause
                return

    def summary(self, episodes: int, steps: int, tally, modules: dict) -> dict:
        """summary.json's swarm fields; ``tally``: the world's; ``modules``: each module's
        books, as its policy brought them (``Tally.books``), by id."""
        module_bad = {str(j): b["bad"] for j, b in sorted(modules.items()) if b["bad"]}
        total = tally.total + sum(sum(v.values()) for v in module_bad.values())
        steps = max(episodes * steps, 1)
        return {
            "bad_messages": {"total": total, "world": dict(tally.counts),
                             "modules": module_bad},
            "late_messages": tally.late,
            "recovered": _recovered(tally, modules),
            "missed_actions": self.missed,
            "mean_step_ms": round(1e3 * self.step_time / steps, 4),
            # where a timestep's time goes, as the world sees it
            "step_phases_ms": {k: round(1e3 * v / steps, 4) for k, v in
                               asdict(self.phases).items()},
            # from the episode's end to every module's update: agreement, and the update
            "mean_end_ms": round(1e3 * self.end_time / max(episodes, 1), 4),
            "mean_round_ms": round(1e3 * self.end_time / self.end_rounds, 4)
            if self.end_rounds else None,
            "restarts": self.restarts,
            "replays": self.replays,
            "forgeries": self.forgeries,
        }


def _recovered(tally, modules: dict) -> dict:
    """Messages sent again and duplicates dropped, by kind: the world's, and every
    module's summed; and the longest any message took to come through."""
    def total(dicts):
        out: dict[str, int] = {}
        for d in dicts:
            for k, v in d.items():
                out[k] = out.get(k, 0) + v
        return dict(sorted(out.items()))
    books = list(modules.values())
    return {"world": {"resent": dict(sorted(tally.resent.items())),
                      "duplicates": dict(sorted(tally.duplicates.items()))},
            "modules": {"resent": total(b["resent"] for b in books),
                        "duplicates": total(b["duplicates"] for b in books)},
            "slowest_ms": max([round(1e3 * tally.slowest, 3)] +
                              [b["slowest_ms"] for b in books])}


def traffic(sent: list[dict]) -> dict:
    """summary.json's ``traffic``: messages and bytes by kind, summed over what each
    process counted of its first sends (``Bus.traffic``: kind -> [messages, bytes]); the
    messages sent again are in ``recovered``."""
    msgs: dict[str, int] = {}
    size: dict[str, int] = {}
    for d in sent:
        for kind, (n, b) in d.items():
            if n:
                msgs[kind] = msgs.get(kind, 0) + n
                size[kind] = size.get(kind, 0) + b
    return {"messages": dict(sorted(msgs.items())), "bytes": dict(sorted(size.items()))}
