"""``python -m agreeswarm.world_server``: the same as ``swarm world``."""
from agreeswarm.launcher import entry

entry("world")
