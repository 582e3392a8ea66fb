"""What a swarm's processes are started with, below the CLI that starts them and above
the processes (the world server, the module nodes).

| file | holds |
|---|---|
| ``swarm_settings.py`` | the swarm's own settings (endpoints, name, timeouts, restarts) |
| ``launch_record.py`` | one command's whole launch, and each child's command line from it |
| ``zygote.py`` | the fork server of ``swarm run``'s modules; every process's title and end |
| ``netbed.py`` | a network bed: hosts in network namespaces on one machine (root only) |
"""
