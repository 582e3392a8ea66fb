"""The benchmarks' harness (benchmarks/harness.py): turns that rotate which arm goes
first, the median [min, max] printer's numbers, and the loop timer."""
import importlib.util
import math
import sys
from collections import Counter
from pathlib import Path

# loaded from its file: benchmarks/ on sys.path would put floors, swarm, network... there too
_spec = importlib.util.spec_from_file_location(
    "harness", Path(__file__).resolve().parent.parent / "benchmarks" / "harness.py")
harness = importlib.util.module_from_spec(_spec)
sys.modules["harness"] = harness  # its dataclasses look their module up
_spec.loader.exec_module(harness)


def test_each_turn_runs_every_arm_once_and_each_arm_goes_first_equally_often():
    arms = ["a", "b", "c"]
    got = list(harness.turns(arms, 6))
    assert [turn for turn, _ in got] == list(range(6))
    assert all(sorted(order) == arms for _, order in got)
    assert Counter(order[0] for _, order in got) == {"a": 2, "b": 2, "c": 2}
    assert [order for _, order in harness.turns(["x", "y"], 4)] == [
        ["x", "y"], ["y", "x"], ["x", "y"], ["y", "x"]]


def test_spread_gives_the_median_and_range_and_counts_turns_without_a_figure():
    assert harness.spread([3.0, 1.0, 2.0, 10.0]) == "2.50 [1.00, 10.00]"
    assert harness.spread([1.234, 1.236], ".1f") == "1.2"  # all alike: one number
    assert harness.spread([2.0, math.nan, 4.0], "+.0f") == "+3 [+2, +4] (none in 1 of 3 turns)"
    assert harness.spread([math.nan]) == "- (none in 1 of 1 turns)"


def test_the_report_prints_the_loop_before_and_after_and_a_table_of_its_figures(capsys):
    report = harness.Report("two arms", loop=10_000)
    for turn, order in harness.turns(["fast", "slow"], 3):
        for arm in order:
            report.add(arm, "ms", {"fast": 1.0, "slow": 2.0}[arm] + turn)
        report.add("slow", "x fast", (2.0 + turn) / (1.0 + turn), ".3f")
    report.end()
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("two arms; 0.01M-iteration Python loop ")
    assert out[0].endswith(" s")
    assert out[2].startswith("median [min, max] over the turns (0.01M-iteration Python loop ")
    assert out[3].split() == ["ms", "x", "fast"]
    assert out[4].split() == ["fast", "2.00", "[1.00,", "3.00]", "-"]
    assert out[5].split() == ["slow", "3.00", "[2.00,", "4.00]", "1.500", "[1.333,", "2.000]"]


def test_the_loop_timer_gives_a_positive_time():
    t = harness.python_loop_s(100_000)
    assert isinstance(t, float) and t > 0


def test_a_named_build_is_split_at_its_first_equals_and_a_bad_one_is_refused(tmp_path):
    import argparse
    import pytest
    assert harness.named_build(f"base={sys.executable}") == ("base", sys.executable)
    assert harness.named_build(f"old={tmp_path}") == ("old", str(tmp_path.resolve()))
    for bad in (sys.executable, f"={sys.executable}", "x=", "x=/no/such/interpreter"):
        with pytest.raises(argparse.ArgumentTypeError):
            harness.named_build(bad)


def test_threads_reads_each_thread_of_a_process_with_its_run_time_and_switches():
    import os
    import threading
    import time
    stop = threading.Event()
    t = threading.Thread(target=stop.wait)
    t.start()
    try:
        got = harness.threads(os.getpid())
        assert os.getpid() in got and t.native_id in got
        main = got[os.getpid()]
        busy = time.process_time() + 0.05
        while time.process_time() < busy:  # the main thread runs: its run time grows
            pass
        assert harness.threads(os.getpid())[os.getpid()].ran_ns >= main.ran_ns + 40e6
        # it waits (once it has run as far as its wait): it gave its core up
        end = time.monotonic() + 10.0
        while harness.threads(os.getpid())[t.native_id].voluntary < 1:
            assert time.monotonic() < end, "the waiting thread never gave its core up"
            time.sleep(0.01)
    finally:
        stop.set()
        t.join()
    assert harness.threads(2 ** 22 + 12345) == {}  # no such process
