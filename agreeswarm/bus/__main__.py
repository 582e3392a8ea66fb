"""``python -m agreeswarm.bus``: the tables of keys and payloads of docs/protocol.md."""
import sys

from .schema import markdown

sys.stdout.write(markdown())
