"""``swarm watch``: a live view of a running swarm, in the terminal.

| file | holds |
|---|---|
| ``seen.py`` | what a watcher knows of a run, from the messages it hears (no I/O) |
| ``view.py`` | the screen drawn from it with ``rich``: lattice, curve, modules |
| ``command.py`` | ``swarm watch``, and the view ``swarm run --watch`` shows |

A watcher joins as the observer and publishes nothing. The world and the modules send
the ``watch/...`` kinds only while someone subscribes to them (``Bus.watched``), so a
swarm that nobody watches sends none.
"""
