# Two local targets 20 m apart at 5 m: ~17 s of simulated flight, about half a second of
# wall time. For quick checks and the Monte Carlo tests (python -m sim.batch).
name: short_hop
description: a short hop between two local targets, low and quick
mission: {cruise_altitude_m: 5, dwell_s: 0.5}
targets:
  - {name: a, x: 20, y: 0}
  - {name: b, x: 20, y: 20}
