"""``python -m agreeswarm.cli.router``: the same as ``swarm router`` (a host's Zenoh router)."""
if __name__ == "__main__":
    from .parts import entry
    entry("router")
