"""The rules: MODEL.md's world, learners and agreement, as pure functions and records (no
I/O but a TOML file read into a RunConfig). Everything else runs them; they import
nothing of the package but each other and its leaves.

| file | holds |
|---|---|
| ``lattice.py`` | the lattice robot: cells, observations, moves, the timestep |
| ``state.py`` | the named bundles of arrays the compiled code passes around |
| ``streams.py`` | the random streams, all seeded from one run seed |
| ``gaps.py`` | GAPS: the Boltzmann policy, the action choice, the update (Alg. 1) |
| ``agreement.py`` | agreement's arithmetic for every scheme (Sect. 3, Alg. 2) |
| ``tallies.py`` | a module's counts as they travel: averaged rows, its own tallies |
| ``exchange.py`` | one module's share of an agreement, as a state machine |
| ``inputs.py`` | what one module's GAPS update takes, for each reward and counts |
| ``conditions.py`` | the learning conditions (Sect. 4), one record each; plugins |
| ``schemes.py`` | the agreement schemes and their families |
| ``config.py`` | ``RunConfig``: every setting of a run, its default, help and checks |
"""
