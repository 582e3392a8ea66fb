"""``python -m agreeswarm.cli.module``: the same as ``swarm module``, without importing the
other commands."""
if __name__ == "__main__":
    from .parts import entry
    entry("module")
