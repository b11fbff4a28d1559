# The Kaifeng cruise (scenarios/kaifeng.yaml) in an 8 m/s westerly with light
# turbulence and one gust: a fresh breeze (Beaufort 5 starts at 8 m/s), about as much
# wind as a 1.5 kg quadrotor is flown in. Turbulence: the MIL-F-8785C low-altitude
# model at the cruise altitude (its defaults for a 20 ft wind of 8 m/s: sigma 1.4 m/s
# horizontally, 0.8 m/s vertically; scale lengths 152 m and 30 m). The cruise speed is
# 8 m/s: against the wind that is 16 m/s of airspeed, 28 deg of tilt (the controller's
# limit is 35 deg).
name: kaifeng_windy
description: Kaifeng cruise in an 8 m/s westerly, turbulence and a gust
planner:
  algorithm: improved_prim
mission:
  cruise_altitude_m: 30
  speed_m_s: 8
  accel_m_s2: 3
  dwell_s: 2
wind:
  speed_m_s: 8
  from_deg: 270
  turbulence: {}
  gusts:
    - {start_s: 60, duration_s: 4, speed_m_s: 5, from_deg: 180}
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
