"""Tuning the cascade: linear models, loop analysis, isolated steps in MuJoCo, loop shaping.

:mod:`sim.tuning.linear_models`, :mod:`sim.tuning.loop_analysis`,
:mod:`sim.tuning.loop_steps`, :mod:`sim.tuning.autotune` and the report
:mod:`sim.tuning.report`; ``python -m sim.tune`` is the command line.
"""
