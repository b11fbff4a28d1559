"""Navigation: the flight plan, the straight legs, the mission that flies them.

:mod:`sim.navigation.plan` (the planned cruise in the world frame),
:mod:`sim.navigation.trajectory` (trapezoidal legs) and
:mod:`sim.navigation.mission` (the state machine, guidance and metrics).
"""
