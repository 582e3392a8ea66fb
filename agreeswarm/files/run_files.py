"""The record of a run's files: its folder, and what goes into it (``--trace``,
``--tensorboard``, ...), as the command line gave them (``cli/options.py``'s
``from_args``), for ``swarm sim``, the world server and ``swarm run``'s launch record
(``swarm/launch_record.py``). A pure record: no I/O.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

# the defaults of --tensorboard's and --rerun's K, here so that the command line reads
# them without loading their writers (the compiled event encoder, Numba)
IMAGE_EVERY = 100  # episodes between two images of the end configuration in the events
LATTICE_EVERY = 100  # episodes between two whole episodes of the lattice in run.rrd
RERUN_NAME = "run.rrd"  # the Rerun recording's file in the run folder


@dataclass(frozen=True)
class Files:
    """The run's folder and what goes into it. ``resume``: go on with the run in ``out``;
    ``prepared``: swarm run has made ``out`` ready (its world's)."""
    out: Path
    force: bool = False
    trace: bool = False
    quiet: bool = False
    tensorboard: int | None = None  # event files too, an image every K episodes
    rerun: int | None = None  # a Rerun recording too, the lattice every K episodes
    resume: bool = False
    prepared: bool = False
