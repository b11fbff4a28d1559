# The Kaifeng cruise (scenarios/kaifeng.yaml), then back to the take-off point and land
# there: planned as a closed tour through home (improved Prim, Endpoints.CLOSED).
name: kaifeng_return_home
description: Kaifeng cruise returning home to land
planner:
  algorithm: improved_prim
mission:
  cruise_altitude_m: 30
  speed_m_s: 10
  accel_m_s2: 3
  dwell_s: 2
  return_home: true
seed: 1
targets:
  - {name: A, lon: 114.3194, lat: 34.8249}
  - {name: B, lon: 114.3191, lat: 34.8253}
  - {name: C, lon: 114.3191, lat: 34.8257}
  - {name: D, lon: 114.3193, lat: 34.8270}
  - {name: E, lon: 114.3198, lat: 34.8277}
  - {name: F, lon: 114.3169, lat: 34.8274}
  - {name: G, lon: 114.3177, lat: 34.8259}
  - {name: H, lon: 114.3163, lat: 34.8246}
  - {name: I, lon: 114.3157, lat: 34.8246}
  - {name: J, lon: 114.3155, lat: 34.8236}
  - {name: K, lon: 114.3168, lat: 34.8230}
