"""A throw-away condition for tests/test_extending.py: the true mean reward with agreed
counts, a row of kinds that exist. Loaded through AGREESWARM_PLUGINS."""
from agreeswarm.rules.conditions import Condition, register

register(Condition("common-reward-agreed-counts", "mean", "agreed",
                   about="the true mean R with agreed counts (a test's row)"))
