"""State estimation: the navigation estimator and its two filters.

:mod:`sim.estimation.attitude_filter` (Mahony, GPS tilt aiding),
:mod:`sim.estimation.position_filter` (the Kalman filter with its GPS replay) and
:mod:`sim.estimation.estimator` (the alignment, the published estimate).
"""
