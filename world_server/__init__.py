"""The world server: one process that owns the lattice and arbitrates moves."""
