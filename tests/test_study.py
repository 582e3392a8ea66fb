"""swarm reproduce --profile study: its rules (T, the plateau, the front, the alpha chosen),
its plan, and study-tiny end to end with the report's every section and file."""
import csv
import json

import numpy as np
import pytest

from agreeswarm.cli import main
from agreeswarm.cli.experiments import study
from agreeswarm.cli.experiments.plateau import checkpoints, rule, slope_test
from agreeswarm.cli.experiments.stats import BETTER, EQUIVALENT, INCONCLUSIVE, WORSE
from agreeswarm.cli.experiments.study_report import pareto
from agreeswarm.cli.experiments.study_text import SECTIONS, gap_finding

VERDICTS = {EQUIVALENT, BETTER, WORSE, INCONCLUSIVE}


def test_T_keeps_fig4a_bound_on_the_cells_a_robot_can_travel():
    assert {n: study.steps_for(*s) for n, s in study.SIZES.items()} == \
        {15: 50, 20: 59, 40: 82, 100: 133}
    for n, (w, h) in study.SIZES.items():  # T (W + H) / N: 26.7 cells at every size
        assert abs(study.steps_for(w, h) * (w + h) / n - 80 / 3) < 0.5


def test_plateau_is_an_equivalence_on_the_slope_not_a_missing_rise():
    r = rule(2000, 1000, 2000)
    rng = np.random.default_rng(0)
    flat = 10 + rng.normal(0, 2, 2000)
    assert slope_test(flat, r)["at_plateau"]
    rising = 10 + np.arange(2000) * 2e-3 + rng.normal(0, 2, 2000)  # 2 cells a 1,000
    assert not slope_test(rising, r)["at_plateau"]
    noisy = 10 + rng.normal(0, 60, 2000)  # no significant slope, and no plateau either
    t = slope_test(noisy, r)
    assert t["low"] < 0 < t["high"] and not t["at_plateau"]
    assert checkpoints(7000, r) == [2000, 3000, 4000, 5000, 6000, 7000]
    assert checkpoints(1500, r) == [1500]


def test_pareto_front_keeps_only_the_undominated():
    pts = [("a", 10, 5.0), ("b", 100, 6.0), ("c", 100, 4.0), ("d", 5, 5.0), ("e", 1000, 6.0)]
    assert pareto(pts) == {"b", "d"}


def test_alpha_chosen_is_centralized_best_mean_final():
    rows = [{"modules": 15, "alpha": a, "seed": s, "final": f}
            for a, fs in ((0.1, (5, 7)), (0.2, (8, 6)), (0.4, (1, 2))) for s, f in enumerate(fs)]
    assert study.choose_alpha(rows) == {15: 0.2}


def test_gap_finding_follows_its_rule():
    eq, worse = {"verdict": EQUIVALENT}, {"verdict": WORSE}
    assert "explains" in gap_finding(worse, eq, 0.9)
    assert "does not explain" in gap_finding(worse, worse, 0.9)
    assert gap_finding(eq, worse, 0.0).startswith("no gap")
    assert gap_finding(worse, None, 0.9).startswith("not tested")
    # an inconclusive comparison is no gap to explain, whatever the cap does
    assert gap_finding({"verdict": INCONCLUSIVE}, eq, 0.0).startswith("no gap shown")


def test_dry_run_lists_every_run_and_writes_nothing(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(study, "probe", lambda cfg: (0.1, 1e-3))  # no runs: a fixed speed
    out = tmp_path / "plan"
    assert main(["reproduce", "--profile", "study", "--out", str(out), "--dry-run",
                 "--quiet"]) == 0
    text = capsys.readouterr().out
    S = study.SETUPS["study"]
    for n in S.sizes:
        for s in study.schemes_at(S, n):
            assert f"n{n}/{s} " in text
    assert "total:" in text and "h)" in text and not out.exists()


def _csv(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _hold_default_endpoint():
    """A listener on swarm run's default endpoint, as a user's swarm would be, if the port
    is free (else something holds it already)."""
    import socket
    s = socket.socket()
    try:
        s.bind(("127.0.0.1", 7447))
        s.listen()
    except OSError:
        pass
    return s


@pytest.mark.swarm  # swarm runs check the traffic: the slow tier
def test_study_tiny_writes_every_section_and_file(tmp_path):
    out = tmp_path / "study"
    with _hold_default_endpoint():  # the swarm checks take ports of their own
        assert main(["reproduce", "--profile", "study-tiny", "--out", str(out), "--jobs",
                     "2", "--quiet"]) == 0
    S = study.SETUPS["study-tiny"]
    report = (out / "report.md").read_text()
    for title in SECTIONS:
        assert f"## {title}\n" in report, title
    for name in ("runs", "curves", "rounds_hist", "alpha", "verdicts", "budget", "traffic",
                 "gaits", "swarm_checks"):
        assert (out / f"{name}.csv").exists(), name
    for fig in ["finals", "budget-front", "rounds"] + [f"curves-n{n}" for n in S.sizes]:
        assert (out / f"{fig}.png").exists(), fig
    runs = _csv(out / "runs.csv")
    arms = sum(len(study.schemes_at(S, n)) for n in S.sizes)
    assert len(runs) == arms * 2
    assert all(int(r["episodes"]) <= int(r["cap"]) for r in runs)
    # every run's policies tested as the paper's Table 1 tests them, each test kept once
    assert all(r["tests"] == "10" and 0 <= int(r["stuck"]) <= 10 for r in runs)
    evals = sorted((out / "runs").glob("n*/*/seed*/eval.json"))
    assert len(evals) == arms * 2
    gaits = _csv(out / "gaits.csv")
    assert len(gaits) == arms
    for g in gaits:  # the table is the runs' own counts
        mine = [int(r["stuck"]) for r in runs if (r["modules"], r["scheme"]) ==
                (g["modules"], g["arm"])]
        assert abs(float(g["stuck_mean"]) - np.mean(mine)) < 1e-3
        assert int(g["all_stuck"]) == sum(k == 10 for k in mine)
    # a scheme and a cap of rounds only where the condition agrees
    for r in runs:
        agrees = r["condition"] == "agree-all"
        assert (r["agreement"] != "") == agrees and (r["agree_max_rounds"] != "") == agrees, r
    verdicts = _csv(out / "verdicts.csv")
    head = [v for v in verdicts if v["table"] == "central" and v["a"] == study.HEADLINE]
    assert sorted(int(v["modules"]) for v in head) == list(S.sizes)
    assert {v["verdict"] for v in verdicts} <= VERDICTS
    checks = _csv(out / "swarm_checks.csv")
    assert {c["arm"] for c in checks} == set(S.swarm_arms)
    assert all(c["equal"] == "True" for c in checks)
    curves = _csv(out / "curves.csv")  # each run's final is recomputable from its curve
    r = runs[0]
    mine = [float(c["com_mean"]) for c in curves if (c["modules"], c["scheme"], c["seed"])
            == (r["modules"], r["scheme"], r["seed"])]
    assert abs(np.mean(mine[-S.final_blocks:]) - float(r["final"])) < 1e-3
    h = json.loads((out / "headline.json").read_text())
    assert h["timing"]["loop_before_s"] > 0 and h["timing"]["wall_seconds"] > 0
    assert len(h["timing"]["invocations"]) == 1 and "in 1 invocation: " in report
    # resumed: a run made again by a second invocation, which the report adds
    import shutil
    shutil.rmtree(next((out / "runs").glob("*/*/seed1")))
    assert main(["reproduce", "--profile", "study-tiny", "--out", str(out), "--jobs", "1",
                 "--quiet"]) == 0
    h = json.loads((out / "headline.json").read_text())
    first, second = h["timing"]["invocations"]
    assert first["ran"] >= arms * 2 and second["ran"] == 1
    assert "in 2 invocations: " in (out / "report.md").read_text()
    # and rendered again: the runs' timing kept, the render said to be one
    tested = {e: e.stat().st_mtime_ns for e in (out / "runs").glob("n*/*/seed*/eval.json")}
    assert main(["reproduce", "--profile", "study-tiny", "--out", str(out), "--report-only",
                 "--quiet"]) == 0
    again = (out / "report.md").read_text()
    assert "in 2 invocations: " in again and "rendered again from them" in again
    # the test episodes are made once: a render reads each run's eval.json back
    assert all(e.stat().st_mtime_ns == tested[e] for e in tested)
