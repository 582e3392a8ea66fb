"""The swarm's wire: everything that crosses Zenoh, defined once, and no learning rule.

| file | holds |
|---|---|
| ``kinds.py`` | the one table of message kinds: key pattern, sender, receiver, fields |
| ``keys.py`` | the key expressions of a swarm, built and parsed from that table |
| ``schema.py`` | payloads encoded and checked from it; the zenoh-cli decoder; the docs' tables |
| ``session.py`` | Zenoh's configuration, ``connect`` for every process, and ``Bus`` |
| ``transport.py`` | the two transports, and what each means for an endpoint and a timer |
| ``resend.py`` | when to send again: a retransmission timer per peer (no I/O) |
| ``endpoint.py`` | what the world and a module share: sending, the loop of what arrives |
| ``signing.py`` | records signed by their origin (Ed25519), checked by whoever relays them |
| ``security.py`` | the closed swarm: certificates, credentials, the routers' access lists |

Above the rules (the tallies' codec, the exchange's records), below everything that
sends.

``python -m agreeswarm.bus`` prints the tables of keys and payloads that
docs/protocol.md shows.
"""
from .keys import DEFAULT_NAME, Keys, check_name
from .kinds import PROTOCOL, ROW_WIDTH, BadMessage
from .schema import (decode, encode, floats, frame_arrays, frame_fields, new_run_id,
                     zenoh_cli_decoder)
from .session import (DEFAULT_ENDPOINT, MODES, Bus, ConnectError, Item, Join, check_endpoint,
                      connect, credentials, observer, session_config, use_lean_runtime)

__all__ = ["DEFAULT_ENDPOINT", "DEFAULT_NAME", "MODES", "PROTOCOL", "ROW_WIDTH", "BadMessage",
           "Bus", "ConnectError", "Item", "Join", "Keys", "check_endpoint", "check_name",
           "connect", "credentials", "decode", "encode", "floats", "frame_arrays",
           "frame_fields", "new_run_id", "observer", "session_config", "use_lean_runtime",
           "zenoh_cli_decoder"]
