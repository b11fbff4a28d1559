# Fault injection (issue 7): an IMU bias step in the cruise of a short local mission:
# +0.5 m/s^2 on the accelerometer's x axis and +0.02 rad/s (1.1 deg/s) on the gyro's z.
# The estimator's bias states absorb it over some seconds.
name: fault_imu_bias
description: short local mission with an accelerometer and gyro bias step
mission: {cruise_altitude_m: 10, speed_m_s: 5, dwell_s: 1}
seed: 1
faults:
  - {type: imu_bias_step, start_s: 12, accel_m_s2: [0.5, 0, 0], gyro_rad_s: [0, 0, 0.02]}
targets:
  - {name: a, x: 40, y: 0}
  - {name: b, x: 40, y: 40}
  - {name: c, x: 0, y: 40}
