"""``python -m agreeswarm.router``: the same as ``swarm router`` (a host's Zenoh router)."""
if __name__ == "__main__":
    from agreeswarm.swarm_cli import entry
    entry("router")
