"""Fixtures shared by more than one test file."""
import pytest

from agreeswarm.cli import main


@pytest.fixture(scope="session")
def tiny(tmp_path_factory):
    """The tiny profile reproduced once on the local pool (2 jobs), for every file that
    reads it: the reproduction's own tests, and the Dask cluster's, which compare with it."""
    out = tmp_path_factory.mktemp("repro") / "tiny"
    assert main(["reproduce", "--profile", "tiny", "--out", str(out), "--jobs", "2"]) == 0
    return out
