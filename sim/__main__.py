"""``python -m sim``: the same as ``python -m sim.run``."""

import sys

from planner.cli_support import survive_closed_stderr
from sim.run import main

survive_closed_stderr()
sys.exit(main())
