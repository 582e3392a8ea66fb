"""``python -m agreeswarm.module_node``: the same as ``swarm module``."""
from agreeswarm.swarm_cli import entry

entry("module")
