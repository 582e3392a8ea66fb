"""A module node: one process per module, with a private learner."""
