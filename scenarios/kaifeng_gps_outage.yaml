# The Kaifeng cruise (scenarios/kaifeng.yaml) with a 15 s GPS outage in the middle of
# the cruise (simulated time from power-on): the estimator dead-reckons on the IMU and
# the barometer. With PX4's defaults (the failsafe section, EKF2_NOAID_TOUT 5 s) the
# position is lost 6 s in: the mission is abandoned and the vehicle lands in place
# (status failsafe_landed); `failsafe: {noaid_timeout_s: 20}` would ride it through.
name: kaifeng_gps_outage
description: Kaifeng cruise with a 15 s GPS outage
planner:
  algorithm: improved_prim
mission:
  cruise_altitude_m: 30
  speed_m_s: 10
  accel_m_s2: 3
  dwell_s: 2
sensors:
  gps:
    outage: {start_s: 60, end_s: 75}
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
