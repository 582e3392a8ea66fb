"""A run's files: what a run writes and reads back, whichever process runs it (the
engine's ``swarm sim``, the world server of a swarm). Below the engine and the
processes; above the rules.

| file | holds |
|---|---|
| ``run_files.py`` | the record of a run's files: its folder, and what goes into it |
| ``outputs.py`` | config.json, summary.json, curve.csv/png, policies.npz, trace.jsonl |
| ``checkpoint.py`` | checkpoints: all a run needs to go on bit for bit, written atomically |
| ``resume.py`` | a run folder to go on with: its saved settings, its checkpoint checked |
| ``tblog.py`` | TensorBoard event files (``--tensorboard``) |
| ``rerunlog.py`` | Rerun recordings (``--rerun``, ``swarm render --rrd``, ``watch --web``) |
| ``progress.py`` | the progress bar on stderr, or plain lines off a terminal |
| ``compare.py`` | are two run folders the same run? (the swarm against the engine) |
"""
