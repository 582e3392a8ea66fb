"""CPU as the swarm's efficiency figure: CPU-seconds of every process per unit of work,
for one or more builds in turns with the plain floor.

    python benchmarks/cpu.py --build before=HEAD~3 --build now=.venv/bin/python \\
        [--condition agree-all] [--episodes 40,120] [--pairs 3] [--records]

The swarm is CPU-bound on 2 cores: its time is the CPU its processes spend. So each
figure here is CPU, summed over every process of a run (the launcher, the world and its
router session, the zygote, every module) from the kernel's rusage of the processes
reaped (``harness.children_cpu_s``), beside the wall time:

- **module-step**: a run of E1 and one of E2 episodes (``--episodes E1,E2``; 15
  modules, T = 50, closed, as ``swarm run`` ships); the difference over (E2 - E1) T N,
  so that start-up and the last policies drop out. It holds everything a step costs,
  and with an agreeing condition the end of an episode's agreement as well.
- **flood record** (``--records``, for a flood condition): the same difference for
  ``dgaps`` in the same turn, subtracted, over the N (N - 1) records that each
  episode's flood must deliver at least: the end of an episode's CPU a record.
- **plain floor pair**: the plain floor (``floors.py``: one process sends to N and
  waits for their N replies) with R1 and R2 fan-outs; the difference over (R2 - R1) N
  message pairs.

Each turn runs every arm once, each turn starting with the next (``harness.turns``);
the table gives every figure's median [min, max] over the turns, and the module-step
as a ratio to the floor pair of the same turn, with a 20-million-iteration Python
loop's time before and after. Results go to --out as CSV and JSON. A report, not a
test: it asserts nothing.
"""
from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import harness  # noqa: E402
from floors import BY_NAME, CPU_ROUNDS, fan_cpu_us  # noqa: E402

N, T = 15, 50  # swarm run's default robot: 15 modules, 50 steps


def pair(text: str) -> tuple[int, int]:
    """'A,B' with 0 < A < B."""
    try:
        a, b = (int(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected A,B (two whole numbers), got {text!r}")
    if not 0 < a < b:
        raise argparse.ArgumentTypeError(f"expected 0 < A < B, got {text!r}")
    return a, b


def swarm_cpu(b: harness.Build, condition: str, episodes: int) -> tuple[float, float]:
    """(CPU-seconds, wall seconds) of a whole `swarm run` of ``episodes`` episodes."""
    with harness.Swarm(b, ["--condition", condition, "--episodes", str(episodes)]) as run:
        s = run.summary()
    return s["cpu_s"], s["command_s"]


def module_step(b: harness.Build, condition: str, e: tuple[int, int]) -> dict:
    """CPU and wall of one module-step of ``condition``, from runs of e[0] and e[1]."""
    (c1, w1), (c2, w2) = (swarm_cpu(b, condition, k) for k in e)
    steps = (e[1] - e[0]) * T * N
    return {"cpu_us": 1e6 * (c2 - c1) / steps, "wall_us": 1e6 * (w2 - w1) / steps,
            "cpu_per_episode_s": (c2 - c1) / (e[1] - e[0])}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--build", type=harness.named_build, action="append",
                    help="NAME=BUILD, once or more (default: now=this interpreter); BUILD: "
                         + harness.BUILD_HELP)
    ap.add_argument("--condition", default="agree-all", help="the runs' condition "
                    "(default agree-all, swarm run's)")
    ap.add_argument("--episodes", type=pair, default=(40, 120), metavar="E1,E2",
                    help="the two runs' episodes (default 40,120)")
    ap.add_argument("--floor-rounds", type=pair, default=CPU_ROUNDS, metavar="R1,R2",
                    help="the plain floor's two numbers of fan-outs (default %d,%d)"
                    % CPU_ROUNDS)
    ap.add_argument("--records", action="store_true",
                    help="also a dgaps run a turn per build: the flood's CPU a record")
    ap.add_argument("--pairs", type=int, default=3, help="turns (default 3)")
    ap.add_argument("--out", type=Path, default=Path("cpu-bench"),
                    help="folder for cpu.csv and cpu.json (default ./cpu-bench)")
    a = ap.parse_args()
    builds = [harness.build(name, spec) for name, spec in (a.build or [("now", sys.executable)])]
    for b in builds:
        b.check("agreeswarm.world_server", "agreeswarm.module_node")
    report = harness.Report(f"{a.condition}, runs of {a.episodes[0]} and {a.episodes[1]} "
                            f"episodes, {N} modules, T = {T}, {a.pairs} turns")
    rows = []
    for turn, order in harness.turns(["plain", *builds], a.pairs):
        got = {}
        for arm in order:
            if arm == "plain":
                got["plain"] = fan_cpu_us(N, BY_NAME["plain"], a.floor_rounds)
            else:
                got[arm.name] = module_step(arm, a.condition, a.episodes)
                if a.records:
                    got[arm.name]["dgaps"] = module_step(arm, "dgaps", a.episodes)
        floor = report.add("plain floor", "CPU us/pair", got["plain"], ".1f")
        print(f"turn {turn + 1}: plain floor {floor:.1f} CPU us a message pair", flush=True)
        for b in builds:
            rows.append(one_build(report, turn, b.name, got[b.name], floor))
    report.end()
    write(a.out, rows)


def one_build(report: harness.Report, turn: int, name: str, m: dict, floor: float) -> dict:
    """A turn's figures of build ``name``: its module-step ``m`` beside the floor pair."""
    report.add(name, "CPU us/module-step", m["cpu_us"], ".0f")
    report.add(name, "x floor pair", m["cpu_us"] / floor)
    report.add(name, "wall us/module-step", m["wall_us"], ".0f")
    row = {"turn": turn + 1, "build": name, "cpu_us_per_module_step": m["cpu_us"],
           "wall_us_per_module_step": m["wall_us"], "floor_cpu_us_per_pair": floor,
           "step_over_floor_pair": m["cpu_us"] / floor}
    line = (f"  {name:10s} {m['cpu_us']:.0f} CPU us a module-step ({m['cpu_us'] / floor:.2f}x "
            f"the floor pair), wall {m['wall_us']:.0f} us")
    if "dgaps" in m:
        record = 1e6 * (m["cpu_per_episode_s"] - m["dgaps"]["cpu_per_episode_s"]) / (N * (N - 1))
        report.add(name, "CPU us/flood record", record, ".0f")
        row["cpu_us_per_flood_record"] = record
        line += f"; {record:.0f} CPU us a flood record"
    print(line, flush=True)
    return row


def write(out: Path, rows: list[dict]) -> None:
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "cpu.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=sorted({k for r in rows for k in r}))
        w.writeheader()
        w.writerows(rows)
    (out / "cpu.json").write_text(json.dumps(rows, indent=1) + "\n")
    print(f"wrote {out / 'cpu.csv'} and {out / 'cpu.json'}")


if __name__ == "__main__":
    main()
