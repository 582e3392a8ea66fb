"""A test episode's defaults and the stuck/gait criterion (``evaluate.py`` runs them), free
of Numba: ``swarm eval`` and ``swarm reproduce`` print them in their help."""

TEST_LENGTH_FACTOR = 3  # a test lasts 3 T steps
DEFAULT_TESTS = 10
DEFAULT_MIN_ADVANCE = 1.0

CRITERION = (
    "A test episode starts from the start configuration and lasts 3T steps "
    "(--length); every module samples actions from its learned policy at the run's "
    "final beta (--beta), with MODEL.md's test streams [S, 3, k] (per step "
    "permutation(N), then random(N)). It is STUCK (a non-gait local optimum) when the "
    "centre of mass advances less than 1 cell (--min-advance) over its last T steps "
    "(--window), and a GAIT otherwise.")
