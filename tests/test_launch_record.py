"""The launch record: what a command was told, read once from its flags (``from_args``) and
written back as a child's command line (``to_argv``), for every command that takes one:
``from_args(parse(to_argv(x))) == x``, on records far from the defaults."""
import dataclasses
import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from agreeswarm.rules import conditions, schemes
from agreeswarm.bus.transport import endpoint_for
from agreeswarm.cli import build_parser
from agreeswarm.cli.options import from_args
from agreeswarm.files.outputs import write_config
from agreeswarm.files.run_files import Files
from agreeswarm.rules.config import ConfigError, RunConfig
from agreeswarm.swarm.launch_record import Launch, Process, View, to_argv, world_launch
from agreeswarm.swarm.swarm_settings import defaults, taken_by

PARSER = build_parser()
HOME = Path(tempfile.mkdtemp(prefix="launch-record-"))
ZENOH = HOME / "zenoh.json5"
ZENOH.write_text("{}\n")

seconds = st.floats(min_value=0.001, max_value=1e4, allow_nan=False)
rates = st.floats(min_value=1e-6, max_value=10.0, allow_nan=False)
ports = st.integers(1024, 65535)


@st.composite
def run_configs(draw) -> RunConfig:
    n, shape, steps = draw(st.sampled_from([(15, None, None), (6, (3, 2), 8), (20, (4, 5), 33)]))
    c = RunConfig(
        modules=n, shape=shape, steps=steps, episodes=draw(st.integers(1, 10**6)),
        condition=draw(st.sampled_from(conditions.names())),
        agreement=draw(st.none() | st.sampled_from(schemes.names())),
        seed=draw(st.integers(0, 2**31)), alpha_start=draw(rates), alpha_end=draw(rates),
        alpha_episodes=draw(st.integers(0, 9999)), beta_start=draw(rates),
        beta_end=draw(rates), beta_episodes=draw(st.integers(0, 9999)),
        alpha_scale=draw(rates), agree_tol=draw(rates), agree_max_rounds=draw(st.integers(1, 99)),
        central_form=draw(st.sampled_from(["mean", "sum"])), shared_init=draw(st.booleans()),
        init_scale=draw(rates), arbitration=draw(st.sampled_from(
            ["sequential", "simultaneous", "simultaneous-greedy"])),
        wall_support=draw(st.booleans()), corners=draw(st.sampled_from(["confirmed", "true"])),
        connectivity=draw(st.sampled_from(["4", "8", "tether"])))
    try:
        return c.resolved()
    except ConfigError:
        assume(False)


@st.composite
def swarms(draw, command: str):
    """``command``'s settings, each drawn; endpoints as their transport takes them."""
    transport = draw(st.sampled_from(["tcp", "quic"]))
    mode = draw(st.sampled_from([None, "client", "peer"] if transport == "tcp" else
                                [None, "client"]))
    at = f"tcp/127.0.0.1:{draw(ports)}"
    drawn = dict(listen=endpoint_for(at, transport), connect=endpoint_for(at, transport),
                 name=draw(st.from_regex(r"[a-z][a-z0-9._-]{0,8}", fullmatch=True)),
                 deadline=draw(seconds), rejoin_timeout=draw(seconds), timeout=draw(seconds),
                 checkpoint_every=draw(st.integers(0, 999)), restarts=draw(st.integers(0, 9)),
                 hosts=0, mode=mode, transport=transport, copies=draw(st.integers(1, 4)))
    if command == "world":  # the router, or a client of one
        drawn[draw(st.sampled_from(["listen", "connect"]))] = None
    if command == "module" and mode is None:
        drawn["mode"] = "client"
    return defaults(command, **{k: drawn[k] for k in taken_by(command)})


@st.composite
def files(draw, prepared: bool = False) -> Files:
    k = st.none() | st.integers(0, 500)
    resume = draw(st.booleans())
    return Files(HOME / draw(st.sampled_from(["a", "b c", "runs/x"])),
                 force=not resume and draw(st.booleans()), trace=draw(st.booleans()),
                 quiet=draw(st.booleans()), tensorboard=draw(k), rerun=draw(k), resume=resume,
                 prepared=prepared and draw(st.booleans()))


def processes(**more):
    return st.builds(Process, log_level=st.sampled_from(["debug", "info", "warning", "error"]),
                     zenoh_config=st.sampled_from([None, ZENOH]),
                     parent=st.none() | st.integers(1, 2**22), **more)


ids = st.integers(0, 9999)
credentials = st.none() | st.just(HOME / "creds" / "module-3.json")
LAUNCHES = {
    "sim": st.builds(Launch, st.just("sim"), run=run_configs(), files=files()),
    "run": st.builds(Launch, st.just("run"), swarms("run"), processes(), run_configs(),
                     files(), st.builds(View, st.booleans(), st.none(), st.booleans())
                     | st.builds(View, st.just(False), st.integers(1, 65535), st.booleans())),
    "world": st.builds(Launch, st.just("world"), swarms("world"),
                       processes(credentials=credentials), run_configs(), files(prepared=True)),
    "module": st.builds(Launch, st.just("module"), swarms("module"), processes(
        credentials=credentials, id=ids, state=st.just(HOME / "state"),
        cause=st.none() | st.just("module 3 (pid 4242) was killed by SIGKILL"))),
    "router": st.builds(Launch, st.just("router"), swarms("router"), processes(
        credentials=credentials, id=ids, modules=st.none() | st.integers(0, 99))),
}


def back(launch: Launch) -> Launch:
    """``launch`` as its command reads it back from ``to_argv``: its resumed run's folder
    holds the run's settings (its config.json)."""
    if launch.files is not None and launch.files.resume:
        launch.files.out.mkdir(parents=True, exist_ok=True)
        write_config(launch.files.out, launch.run.to_dict())
    return from_args(PARSER.parse_args([launch.command, *to_argv(launch)]), launch.command)


@pytest.mark.parametrize("command", sorted(LAUNCHES))
def test_every_command_reads_back_the_launch_its_argv_was_written_from(command):
    @settings(max_examples=30, deadline=None, suppress_health_check=list(HealthCheck))
    @given(LAUNCHES[command])
    def round_trip(x):
        assert back(x) == x
    round_trip()


def test_the_round_trip_holds_far_from_every_default():
    """Not only a record close to the defaults: one where every field is set."""
    x = Launch("module", defaults("module", connect="tcp/10.1.2.3:7000", name="far",
                                  timeout=0.25, mode="peer", copies=3),
               Process("debug", ZENOH, HOME / "m.json", 77, 12, HOME / "st", "it died"))
    assert back(x) == x
    assert "--cause" in to_argv(x) and "--parent" in to_argv(x)


def test_the_world_under_swarm_run_is_launched_from_the_run_s_own_record():
    """swarm run's world is its own launch's: the same run, folder and options, made ready
    by the launcher (--prepared), quiet under --watch, a child of the launcher."""
    run = Launch("run", defaults("run", name="w1"), Process(),
                 RunConfig(modules=6, shape=(3, 2), steps=8, episodes=5).resolved(),
                 Files(HOME / "w", trace=True, rerun=3), View(watch=True))
    world = world_launch(run, "tcp/127.0.0.1:7999", HOME / "w" / "world.json")
    assert back(world) == world
    assert world.run == run.run and world.files == dataclasses.replace(
        run.files, prepared=True, quiet=True)
    assert world.swarm.listen == "tcp/127.0.0.1:7999" and world.swarm.restarts is None
    assert world.process.parent is not None
