"""The swarm's own settings (endpoints, name, timeouts, restarts): one typed record, as
``RunConfig`` is for a run.

Each field says which commands take it and its default in each, its help and its
check. ``add_options`` makes the flags of ``swarm run``, ``swarm world`` and ``swarm
module`` from it; ``settings`` reads them back (a flag, else the --config launch
file's key, else the command's default) and checks each, naming the flag. A launch
file's keys for a command it is not (``restarts`` for ``swarm world``, say) are passed
over, and ``swarm sim`` passes over all of them (``LAUNCH_KEYS``).
"""
from __future__ import annotations

import argparse
import dataclasses
import typing
from dataclasses import dataclass
from typing import Mapping

from ..bus import DEFAULT_ENDPOINT, DEFAULT_NAME, MODES, check_endpoint, check_name
from ..bus.transport import TRANSPORTS, endpoint_for
from ..rules.config import flag, load_toml

DEADLINE = 5.0  # seconds for a module's action, each step
TIMEOUT = 60.0  # seconds to assemble the swarm, or to wait for any other message
REJOIN_TIMEOUT = 60.0  # seconds for a module that died to come back
CHECKPOINT_EVERY = 10  # episodes between the world's checkpoints
RESTARTS = 3  # restarts of each module, at most
RUN, WORLD, MODULE, ROUTER = "run", "world", "module", "router"
MAX_HOSTS = 250  # the network bed's addresses: 10.80.<host>.0/24


class SettingError(ValueError):
    """A swarm setting that cannot be used; the message names its flag."""


def _positive_seconds(flag, v):
    if not (isinstance(v, (int, float)) and not isinstance(v, bool) and v > 0):
        raise SettingError(f"{flag} must be a positive number of seconds, got {v!r}")


def _whole(flag, v):
    if not (isinstance(v, int) and not isinstance(v, bool) and v >= 0):
        raise SettingError(f"{flag} must be a whole number >= 0, got {v!r}")


def _endpoint(flag, v):
    if v is not None:
        try:
            check_endpoint(v, flag)
        except ValueError as e:
            raise SettingError(str(e)) from None


def _name(flag, v):
    try:
        check_name(v)
    except ValueError as e:
        raise SettingError(str(e)) from None


def _transport(flag, v):
    if v not in TRANSPORTS:
        raise SettingError(f"{flag} must be one of {', '.join(TRANSPORTS)}, got {v!r}")


def _copies(flag, v):
    if not (isinstance(v, int) and not isinstance(v, bool) and 1 <= v <= 4):
        raise SettingError(f"{flag} must be a whole number from 1 to 4, got {v!r}")


def _hosts(flag, v):
    if not (isinstance(v, int) and not isinstance(v, bool) and 0 <= v <= MAX_HOSTS):
        raise SettingError(f"{flag} must be a whole number from 0 to {MAX_HOSTS}, got {v!r}")


def _mode(flag, v):
    if v is not None and v not in MODES:
        raise SettingError(f"{flag} must be peer or client, got {v!r}")


def setting(defaults: dict, help: str, check, metavar: str | None = None, choices=None,
            notes: dict | None = None):
    """A field: its default in each command that takes it, its help (``notes`` replace
    it for a command), and its check."""
    return dataclasses.field(default=None, metadata={
        "defaults": defaults, "help": help, "check": check, "metavar": metavar,
        "choices": choices, "notes": notes or {}})


@dataclass
class SwarmSettings:
    listen: str | None = setting(
        {RUN: DEFAULT_ENDPOINT, WORLD: None, ROUTER: DEFAULT_ENDPOINT},
        "where the router listens", _endpoint, "ENDPOINT",
        notes={WORLD: f"be the router, listening here (the default, at "
                      f"{DEFAULT_ENDPOINT}, when --connect is not given)",
               ROUTER: f"where this host's modules join it (default {DEFAULT_ENDPOINT})"})
    connect: str | None = setting(
        {WORLD: None, MODULE: DEFAULT_ENDPOINT, ROUTER: None},
        "a router (or world) to connect to", _endpoint, "ENDPOINT",
        notes={WORLD: "join the router here instead; not with --listen",
               ROUTER: "the world's router (required)"})
    name: str = setting({RUN: DEFAULT_NAME, WORLD: DEFAULT_NAME, MODULE: DEFAULT_NAME,
                         ROUTER: DEFAULT_NAME},
                        "the swarm's name: its keys are swarm/<name>/...", _name)
    deadline: float = setting(
        {RUN: DEADLINE, WORLD: DEADLINE},
        "time for a module's action each step; a late module stays where it is",
        _positive_seconds, "SECONDS")
    rejoin_timeout: float = setting(
        {RUN: REJOIN_TIMEOUT, WORLD: REJOIN_TIMEOUT},
        "time for a module that died to come back; the episode under way then runs again",
        _positive_seconds, "SECONDS")
    checkpoint_every: int = setting(
        {RUN: CHECKPOINT_EVERY, WORLD: CHECKPOINT_EVERY},
        "the world's checkpoint every K episodes, and when it stops (0: only when it stops)",
        _whole, "K")
    timeout: float = setting(
        {RUN: TIMEOUT, WORLD: TIMEOUT, MODULE: TIMEOUT},
        "time to assemble the swarm, or for any other message; an episode that has not "
        "ended this long after its end runs again", _positive_seconds, "SECONDS")
    mode: str | None = setting(
        {RUN: None, MODULE: "client"},
        "how the module(s) join: as Zenoh peers, which also talk directly, or as clients "
        "of the router (a closed swarm's are clients)", _mode, choices=MODES,
        notes={RUN: "how the modules join: as clients of the router, or with --open as "
                    "Zenoh peers, which also talk directly (default client; peer with "
                    "--open)"})
    restarts: int = setting({RUN: RESTARTS}, "times each module is started again after dying",
                            _whole, "N")
    hosts: int = setting(
        {RUN: 0}, "run the swarm on K hosts of a network bed on this machine (root only): "
        "network namespaces joined by veth pairs, the world's router in one, and in each of "
        "K more a Zenoh router of its own with its modules as its clients (module i on host "
        "i*K//N), joined to the world's router (docs/swarm.md; 0: none)", _hosts, "K")
    transport: str = setting(
        {RUN: "tcp", WORLD: "tcp", MODULE: "tcp", ROUTER: "tcp"},
        "tcp, or quic: QUIC, with each step's small messages best effort, in datagrams, "
        "sent again by the swarm's own short timers, and the rest on QUIC's stream (a lost "
        "packet costs about a round trip, not TCP's 200 ms); a tcp/ (tls/) endpoint becomes "
        "QUIC's without (with) TLS (docs/swarm.md)", _transport, "NAME", choices=TRANSPORTS)
    copies: int = setting(
        {RUN: 1, WORLD: 1, MODULE: 1},
        "with --transport quic, send each datagram this many times (the receiver drops the "
        "copies): 2 cut a 3%% link's loss of one to 0.09%%", _copies, "N")


FIELDS = {f.name: f for f in dataclasses.fields(SwarmSettings)}
LAUNCH_KEYS = tuple(FIELDS)  # a launch file's keys for the swarm, not for the run
TYPES = {name: t for name, t in typing.get_type_hints(SwarmSettings).items()}


def taken_by(command: str) -> tuple[str, ...]:
    """The settings ``command`` takes, in their order."""
    return tuple(n for n, f in FIELDS.items() if command in f.metadata["defaults"])


def defaults(command: str, **given) -> SwarmSettings:
    """``command``'s settings, its defaults but for ``given`` (unchecked): a test's, or a
    child's of swarm run."""
    return SwarmSettings(**{**{n: FIELDS[n].metadata["defaults"][command]
                               for n in taken_by(command)}, **given})


def only(s: SwarmSettings, command: str, **given) -> SwarmSettings:
    """``s`` as ``command`` takes it: its settings, and none of the others; ``given``
    replace some."""
    return SwarmSettings(**{**{n: getattr(s, n) for n in taken_by(command)}, **given})


def _base(t) -> type:
    args = [a for a in typing.get_args(t) if a is not type(None)]
    return args[0] if args else t


def add_options(p: argparse.ArgumentParser, command: str) -> None:
    """The swarm's options of ``command``, then the flags every part takes."""
    g = p.add_argument_group("the swarm")
    for name in taken_by(command):
        f = FIELDS[name]
        default, help_ = f.metadata["defaults"][command], f.metadata["notes"].get(command)
        if help_ is None:
            help_ = f.metadata["help"] + (f" (default {default:g})" if isinstance(default, float)
                                          else f" (default {default})" if default is not None
                                          else "")
        base = _base(TYPES[name])
        g.add_argument(flag(name), type=base if base in (int, float) else None,
                       metavar=f.metadata["metavar"], choices=f.metadata["choices"],
                       help=help_)
    g.add_argument("--zenoh-config", metavar="FILE",
                   help="a Zenoh config (JSON5) merged into every session this command opens: "
                        "your transports and limits; the swarm's own keys win where the two "
                        "collide, and each collision is reported")
    from ..args import LOG_LEVELS
    g.add_argument("--log-level", choices=LOG_LEVELS, default="info",
                   help="what the processes log on stderr (default info: dropped messages, "
                        "missed deadlines, restarts, failures)")
    g.add_argument("--parent", type=int, help=argparse.SUPPRESS)


def settings(given: Mapping[str, object], command: str,
             launch_file: str | None = None) -> SwarmSettings:
    """``command``'s settings: each flag ``given`` (None: not given), else the launch
    file's key, else the command's default; every one checked (SettingError names the
    flag). The world listens at the default endpoint unless it joins a router; a host's
    router joins the world's."""
    data = load_toml(launch_file) if launch_file else {}
    values = {}
    for name in taken_by(command):
        f = FIELDS[name]
        v = given.get(name)
        v = v if v is not None else data.get(name, f.metadata["defaults"][command])
        f.metadata["check"](flag(name), v)
        values[name] = v
    s = SwarmSettings(**values)
    if command == WORLD and s.listen and s.connect:
        raise SettingError("give --listen (be the router) or --connect (use one), not both")
    if command == WORLD and not s.connect:
        s.listen = s.listen or DEFAULT_ENDPOINT
    if command == ROUTER and not s.connect:
        raise SettingError("give --connect: the world's router, which this router joins")
    for name in ("listen", "connect"):  # as the transport takes them
        if getattr(s, name):
            try:
                setattr(s, name, endpoint_for(getattr(s, name), s.transport))
            except ValueError as e:
                raise SettingError(f"{flag(name)}: {e}") from None
    if s.transport == "quic" and s.mode == "peer":
        raise SettingError("--mode peer with --transport quic: peers over QUIC did not "
                           "assemble in our tests; the modules join as clients of the "
                           "router (--mode client)")
    return s


def user_config_readable(path: str | None) -> None:
    """Refuse, before anything is written, a --zenoh-config that Zenoh cannot read."""
    if path:
        from ..bus import session_config
        try:
            session_config("peer", user_config=path)
        except ValueError as e:
            raise SettingError(str(e)) from None
