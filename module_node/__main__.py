"""``python -m agreeswarm.module_node``: the same as ``swarm module``."""
from agreeswarm.launcher import entry

entry("module")
