"""Settings for the whole test suite.

Hypothesis draws the same examples on every run (``derandomize``): CI is reproducible,
and a failure it finds is kept as an ``@example``. ``HYPOTHESIS_PROFILE=explore`` draws
fresh examples instead, to look for new failures.
"""

import os

from hypothesis import settings

settings.register_profile("reproducible", derandomize=True)
settings.register_profile("explore", derandomize=False)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "reproducible"))
