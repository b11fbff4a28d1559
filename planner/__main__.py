"""Entry point of ``python -m planner``."""

import sys

from planner.cli import main
from planner.cli_support import survive_closed_stderr

survive_closed_stderr()
sys.exit(main())
