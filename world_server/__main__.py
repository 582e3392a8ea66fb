"""``python -m agreeswarm.world_server``: the same as ``swarm world``."""
from agreeswarm.swarm_cli import entry

entry("world")
