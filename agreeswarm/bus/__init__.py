"""The swarm's wire: everything that crosses Zenoh, defined once, and no learning rule.

| file | holds |
|---|---|
| ``kinds.py`` | the one table of message kinds: key pattern, sender, receiver, fields |
| ``keys.py`` | the key expressions of a swarm, built and parsed from that table |
| ``schema.py`` | payloads encoded and checked from it; the zenoh-cli decoder; the docs' tables |
| ``session.py`` | Zenoh's configuration, ``connect`` for every process, and ``Bus`` |

``python -m agreeswarm.bus`` prints the tables of keys and payloads that
docs/protocol.md shows.
"""
from .keys import DEFAULT_NAME, Keys, check_name
from .kinds import PROTOCOL, ROW_WIDTH, BadMessage
from .schema import (decode, encode, floats, frame_arrays, frame_fields, new_run_id,
                     zenoh_cli_decoder)
from .session import (DEFAULT_ENDPOINT, MODES, Bus, ConnectError, Item, Join, check_endpoint,
                      connect, observer, session_config, use_lean_runtime)

__all__ = ["DEFAULT_ENDPOINT", "DEFAULT_NAME", "MODES", "PROTOCOL", "ROW_WIDTH", "BadMessage",
           "Bus", "ConnectError", "Item", "Join", "Keys", "check_endpoint", "check_name",
           "connect", "decode", "encode", "floats", "frame_arrays", "frame_fields", "new_run_id",
           "observer", "session_config", "use_lean_runtime", "zenoh_cli_decoder"]
