"""``python -m agreeswarm.cli``: the same as ``swarm``."""
import sys

from . import main

sys.exit(main())
