"""``python -m agreeswarm.cli.world``: the same as ``swarm world``, without importing the
other commands."""
if __name__ == "__main__":
    from .parts import entry
    entry("world")
