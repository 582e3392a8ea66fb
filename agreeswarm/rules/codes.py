"""The codes the compiled code reads that the command line and the tables name too: the
actions, who a module exchanges with, and which family's arithmetic runs. A leaf, free of
Numba, so that the scheme table, and the configuration and the command line that read it,
load without the compiler."""

# the actions by their codes: the neighbourhood cells clockwise from north
# (lattice.OFFSETS), 0 staying put
ACTION_NAMES = ("stay", "N", "NE", "E", "SE", "S", "SW", "W", "NW")

# who a module exchanges with: its lattice neighbours (faces; faces and corners with
# --connectivity 8), or one partner per pairwise phase
LINK_NEIGHBOURS, LINK_PAIRS = 0, 1
# the families of schemes.FAMILIES, as agreement.agree_end reads them
ROUNDS, FLOOD = 0, 1
