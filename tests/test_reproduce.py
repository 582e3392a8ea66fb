"""swarm reproduce: the tiny profile end to end, resume, kill and resume; the statistics."""
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from agreeswarm.cli import main
from agreeswarm.cli.experiments import (ARMS, PROFILES, plan, shared_level, time_to)
from agreeswarm.cli.experiments.stats import betainc, mean_se, t_cdf, t_sf, welch

TINY_RUNS = len(ARMS) * PROFILES["tiny"].seeds
FIGURES = ("fig2a.png", "fig2b.png", "fig4a.png", "fig4b.png")
VERDICTS = {"reproduced", "partly reproduced", "not reproduced", "not measurable",
            "supported", "partly supported", "not supported", "inconclusive"}


def _done(out: Path) -> dict[Path, int]:
    """Finished runs and the mtime of their summary.json."""
    return {p.parent: p.stat().st_mtime_ns for p in (out / "runs").glob("*/*/seed*/summary.json")}


def test_tiny_profile_writes_the_report_and_every_figure(tiny):
    assert len(_done(tiny)) == TINY_RUNS
    for name in FIGURES:
        assert (tiny / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    report = (tiny / "report.md").read_text()
    for part in ("## Verdicts", "Fig. 2a", "Fig. 2b", "Fig. 3a", "Fig. 3b", "Fig. 4a",
                 "Fig. 4b", "Table 1", "Beyond the paper", "Welch", "How verdicts are decided",
                 "0.1 ± 0.1", "5 ± 1.7", "1.1 ± 1", "6 ± 1.6", "in 1 invocation: ",
                 "This invocation took"):
        assert part in report, part
    for name in FIGURES:
        assert f"]({name})" in report
    h = json.loads((tiny / "headline.json").read_text())
    assert h["profile"] == "tiny" and h["seeds"] == 2
    assert {v["verdict"] for v in h["verdicts"]} <= VERDICTS
    assert len(h["verdicts"]) >= 14
    assert {r["condition"] for r in h["table1"]} == {"dgaps", "centralized", "agree-all"}
    assert len(h["final_performance"]) == len(ARMS)
    for f in ("final_performance.csv", "comparisons.csv", "table1.csv", "fig3a.csv",
              "fig3b.csv", "verdicts.csv"):
        assert (tiny / f).stat().st_size > 0
    # every run folder is a normal run plus its eval.json
    flood = json.loads((tiny / "runs" / "fig4a" / "agree-all-flood" / "seed0" /
                        "config.json").read_text())
    assert flood["agreement"] == "flood" and flood["modules"] == 15
    assert "Beyond the paper: agree-all with flood agreement" in report
    run = tiny / "runs" / "fig4b" / "agree-all-pairwise" / "seed1"
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["agreement"] == "pairwise" and cfg["modules"] == 20 and cfg["alpha_start"] == 0.2
    assert cfg["alpha_scale"] == 1.0 and cfg["episodes"] == PROFILES["tiny"].fig4_episodes
    ev = json.loads((run / "eval.json").read_text())
    assert ev["tests"] == 10 and ev["length"] == 300


@pytest.mark.swarm  # a whole run in a process of its own: the slow tier
def test_tiny_sensitivity_profile_judges_each_setting(tmp_path):
    from agreeswarm.cli.experiments import sensitivity
    out = tmp_path / "sens"
    assert main(["reproduce", "--profile", "tiny-sensitivity", "--out", str(out), "--jobs",
                 "2", "--quiet"]) == 0
    h = json.loads((out / "headline.json").read_text())
    assert set(h["verdicts"]) == set(sensitivity.SETTINGS)
    assert "2a-agree-eq-common" not in h["verdicts"]["tether"]  # tether: no agreement
    assert "4a-agree-eq-central" in h["verdicts"]["simultaneous-greedy"]
    tether = json.loads((out / "runs" / "sens-tether" / "dgaps" / "seed0" / "config.json")
                        .read_text())
    assert tether["connectivity"] == "tether" and tether["alpha_start"] == 0.01
    report = (out / "report.md").read_text()
    for part in ("## Final performance per setting", "## Verdicts per setting",
                 "## Which claims depend on which choice", "## What our DGAPS learns"):
        assert part in report
    assert (out / "dgaps_configurations.png").read_bytes()[:4] == b"\x89PNG"
    assert len((out / "sensitivity.csv").read_text().splitlines()) == 1 + len(
        sensitivity.SETTINGS)


@pytest.mark.swarm  # swarm runs check the traffic: the slow tier
def test_tiny_scaling_profile_learns_at_each_size_and_checks_the_traffic(tmp_path):
    import csv
    from agreeswarm.cli.experiments import scaling
    out = tmp_path / "scaling"
    assert main(["reproduce", "--profile", "tiny-scaling", "--out", str(out), "--jobs",
                 "2", "--quiet"]) == 0
    learning = list(csv.DictReader(open(out / "learning.csv")))
    assert len(learning) == len(scaling.SIZES) * len(scaling.SCHEMES) * 2
    assert {int(r["modules"]) for r in learning} == {15, 20, 40, 100}
    big = json.loads((out / "runs" / "n100" / "agree-all-na" / "seed1" / "config.json")
                     .read_text())
    assert (big["shape"], big["steps"], big["agreement"]) == ([10, 10], 100,
                                                              "neighbour-average")
    traffic = {(int(r["modules"]), r["scheme"]): r
               for r in csv.DictReader(open(out / "traffic.csv"))}
    assert len(traffic) == len(scaling.SIZES) * len(scaling.SCHEMES)
    for scheme in scaling.SCHEMES:  # the profile checks 15 modules against swarm run
        assert traffic[15, scheme]["swarm_equals_engine"] == "True", scheme
        assert traffic[40, scheme]["swarm_equals_engine"] == ""  # not checked
    assert float(traffic[15, "dgaps"]["agreement_bytes_engine"]) == 0
    flood = traffic[100, "agree-all-flood"]
    assert float(flood["agreement_seconds_115_2"]) > float(flood["agreement_seconds_1"]) > 0
    h = json.loads((out / "headline.json").read_text())
    assert set(h["verdicts"]) == {str(n) for n in scaling.SIZES}
    report = (out / "report.md").read_text()
    for part in ("## Does agree-all keep up with central GAPS?", "## Learning at each size",
                 "## What agreement costs on the wire"):
        assert part in report
    for png in ("finals.png", "traffic.png", "curves-n100.png"):
        assert (out / png).read_bytes()[:4] == b"\x89PNG"


def test_rerun_resumes_without_redoing_finished_runs(tiny, capsys):
    before = _done(tiny)
    assert main(["reproduce", "--profile", "tiny", "--out", str(tiny), "--jobs", "2"]) == 0
    captured = capsys.readouterr()
    assert f"{TINY_RUNS} done already, 0 to run" in captured.err
    assert "0 runs made" in captured.out and "total time" in captured.out
    assert _done(tiny) == before
    # the runs' timing is the invocation that made them, not this one, which made none
    report = (tiny / "report.md").read_text()
    assert "in 1 invocation: " in report and f"(0 runs made, {TINY_RUNS} already done)" in report


@pytest.mark.swarm  # a whole run in a process of its own: the slow tier
def test_killed_midway_then_rerun_completes(tmp_path):
    out = tmp_path / "killed"
    proc = subprocess.Popen(
        [sys.executable, "-m", "agreeswarm.cli", "reproduce", "--profile", "tiny", "--out",
         str(out), "--jobs", "1", "--quiet"],
        start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            if (out / "runs").exists() and len(_done(out)) >= 2:
                break
            time.sleep(0.02)
        assert proc.poll() is None, "reproduce finished before it could be killed"
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=30)
    before = _done(out)
    assert 2 <= len(before) < TINY_RUNS
    assert not (out / "report.md").exists()
    assert main(["reproduce", "--profile", "tiny", "--out", str(out), "--jobs", "2",
                 "--quiet"]) == 0
    after = _done(out)
    assert len(after) == TINY_RUNS
    assert all(after[d] == m for d, m in before.items())  # finished runs were not redone
    assert not list((out / "runs").glob("*/*/.seed*.tmp"))
    # the killed invocation kept no timing; the one that finished the runs keeps its share
    made = json.loads((out / "headline.json").read_text())["timing"]["invocations"]
    assert [m["ran"] for m in made] == [TINY_RUNS - len(before)]
    assert "in 1 invocation: " in (out / "report.md").read_text()


def test_plan_shares_runs_between_figures():
    tasks = plan(Path("/x"), PROFILES["paper"])
    assert len(tasks) == 15 * 10  # 13 arms of the paper, 2 of flood beside Fig. 4
    eq15 = sum(t.cfg.episodes * t.cfg.modules * t.cfg.steps for t in tasks) / 750
    assert 7.3e6 < eq15 < 7.9e6  # about 7 million 15-module episodes, and the flood arms
    by = {t.arm.key: t.cfg for t in tasks if t.seed == 0}
    assert by["fig2/agree-all-x10"].alpha_scale == 10 and by["fig2/agree-all-x1"].alpha_scale == 1
    assert by["fig4a/agree-all"].alpha_scale == 1 and by["fig4a/agree-all"].alpha_start == 0.1
    assert by["fig4b/centralized"].alpha_end == pytest.approx(0.02)
    assert by["fig4b/centralized"].steps == 100 and by["fig4b/centralized"].shape == (5, 4)
    assert by["fig2/dgaps"].episodes == 100_000 and by["fig4a/dgaps"].episodes == 10_000
    assert by["fig4a/dgaps"].beta_episodes == 1500 and by["fig2/dgaps"].beta_episodes == 7000


def test_bad_arguments_exit_2(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        main(["reproduce", "--profile", "huge", "--out", str(tmp_path)])
    assert e.value.code == 2
    with pytest.raises(SystemExit) as e:
        main(["reproduce", "--out", str(tmp_path), "--jobs", "0"])
    assert e.value.code == 2
    assert "--jobs must be at least 1" in capsys.readouterr().err
    f = tmp_path / "file"
    f.write_text("x")
    assert main(["reproduce", "--profile", "tiny", "--out", str(f)]) == 2
    assert "not a folder" in capsys.readouterr().err
    # a folder holding another profile's reproduction
    d = tmp_path / "other"
    d.mkdir()
    (d / "reproduce.json").write_text(json.dumps({"profile": "quick", "seeds": 10,
                                                  "fig2_episodes": 10000,
                                                  "fig4_episodes": 3000}))
    assert main(["reproduce", "--profile", "tiny", "--out", str(d)]) == 2
    assert "profile quick" in capsys.readouterr().err
    # a live reproduction holds the lock
    d2 = tmp_path / "locked"
    d2.mkdir()
    (d2 / ".reproduce.lock").write_text(str(os.getppid()))
    assert main(["reproduce", "--profile", "tiny", "--out", str(d2)]) == 2
    assert "is writing to" in capsys.readouterr().err


# ---------------------------------------------------------------- statistics

def test_t_distribution_closed_forms():
    for t in (0.0, 0.3, 1.0, 2.5, 10.0, -1.7):
        assert t_sf(t, 1) == pytest.approx(0.5 - math.atan(t) / math.pi, abs=1e-12)
        assert t_sf(t, 2) == pytest.approx(0.5 - t / (2 * math.sqrt(2 + t * t)), abs=1e-12)
        assert t_cdf(t, 5) + t_sf(t, 5) == pytest.approx(1.0)


@pytest.mark.parametrize("q, df, tail", [
    (12.706204736174707, 1, 0.025),  # tabulated two-sided 5% critical values
    (4.302652729749464, 2, 0.025),
    (2.570581835636314, 5, 0.025),
    (2.228138851986274, 10, 0.025),
    (2.0859634472658644, 20, 0.025),
    (1.9623390808264078, 1000, 0.025),
    (1.6448536269514729, 1e9, 0.05),  # the normal limit
    (3.169272672616951, 10, 0.005),
    (1.3721836411103356, 10, 0.1),
])
def test_t_quantiles(q, df, tail):
    assert t_sf(q, df) == pytest.approx(tail, rel=1e-6)


def test_betainc_values():
    assert betainc(2, 3, 0.4) == pytest.approx(0.5248, abs=1e-12)  # binomial sum
    assert betainc(1, 1, 0.3) == pytest.approx(0.3)
    assert betainc(2.5, 1, 0.6) == pytest.approx(0.6 ** 2.5)
    assert betainc(3.2, 1.7, 0.25) == pytest.approx(1 - betainc(1.7, 3.2, 0.75), abs=1e-12)
    assert betainc(50, 60, 0.45) == pytest.approx(1 - betainc(60, 50, 0.55), abs=1e-12)


def test_welch():
    w = welch([1, 2, 3, 4], [2, 4, 6, 8, 10])
    assert w.t == pytest.approx(-2.2514363, rel=1e-6)
    assert w.df == pytest.approx(5.5207877, rel=1e-6)
    assert w.p == pytest.approx(2 * t_sf(abs(w.t), w.df))
    assert 0.06 < w.p < 0.08
    same = welch([10, 10, 10], [10, 10])
    assert same.p == 1.0
    assert welch([10, 10], [9, 9]).p == 0.0
    assert math.isnan(welch([1.0], [2.0, 3.0]).p)
    assert welch([1, 2, float("nan"), 3], [1, 2, 3]).n_a == 3
    rng = np.random.default_rng(1)
    assert welch(rng.normal(0, 1, 50), rng.normal(2, 1, 50)).p < 1e-6


def test_learning_time_is_measured_against_one_shared_level():
    s = np.array([0.0, 1.0, 3.0, 7.9, 8.0, 9.0, 10.0])
    assert time_to(s, 8.0) == 4  # first value >= 8
    assert time_to(s, 11.0) == len(s)  # never: the run's length
    assert math.isnan(time_to(s, math.nan))

    class Arm:
        def __init__(self, finals):
            self.finals = np.array(finals)
    # the lower of the two mean finals sets the level for both
    assert shared_level([Arm([10.0, 10.0]), Arm([5.0, 3.0])]) == pytest.approx(0.8 * 4.0)
    assert math.isnan(shared_level([Arm([10.0]), Arm([-1.0, 0.5])]))  # nothing learned
    assert mean_se([1.0, 3.0]) == (2.0, 1.0)
