"""The engine: a whole learning run in one process, and what reads one back by running
the rules again. Above the rules, the wire's table of kinds (for the traffic it
predicts) and the run's files; below the processes and the CLI.

| file | holds |
|---|---|
| ``engine.py`` | the in-process engine: every module's learner and the world, compiled |
| ``traffic.py`` | what a run's episodes would send on the wire, kind by kind (no I/O) |
| ``sim.py`` | ``simulate``: a run with its outputs and checkpoints; resume; ``load_run`` |
| ``evaluate.py`` | test episodes of learned policies (Fig. 3a); and ``swarm eval`` |
| ``criterion.py`` | a test episode's defaults and the stuck/gait criterion (no Numba) |
| ``render.py`` | an episode drawn: PNG frames, a GIF, text |
| ``env.py`` | the world as a PettingZoo ``ParallelEnv`` |
"""
