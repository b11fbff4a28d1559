# expect: faults[16]: expected at most 16 imu_bias_step faults
targets:
  - {name: a, x: 20, y: 0}
  - {name: b, x: 20, y: 20}
faults:
  - {type: imu_bias_step, start_s: 1, gyro_rad_s: [0.001, 0, 0]}
  - {type: imu_bias_step, start_s: 2, gyro_rad_s: [0.001, 0, 0]}
  - {type: imu_bias_step, start_s: 3, gyro_rad_s: [0.001, 0, 0]}
  - {type: imu_bias_step, start_s: 4, gyro_rad_s: [0.001, 0, 0]}
  - {type: imu_bias_step, start_s: 5, gyro_rad_s: [0.001, 0, 0]}
  - {type: imu_bias_step, start_s: 6, gyro_rad_s: [0.001, 0, 0]}
  - {type: imu_bias_step, start_s: 7, gyro_rad_s: [0.001, 0, 0]}
  - {type: imu_bias_step, start_s: 8, gyro_rad_s: [0.001, 0, 0]}
  - {type: imu_bias_step, start_s: 9, gyro_rad_s: [0.001, 0, 0]}
  - {type: imu_bias_step, start_s: 10, gyro_rad_s: [0.001, 0, 0]}
  - {type: imu_bias_step, start_s: 11, gyro_rad_s: [0.001, 0, 0]}
  - {type: imu_bias_step, start_s: 12, gyro_rad_s: [0.001, 0, 0]}
  - {type: imu_bias_step, start_s: 13, gyro_rad_s: [0.001, 0, 0]}
  - {type: imu_bias_step, start_s: 14, gyro_rad_s: [0.001, 0, 0]}
  - {type: imu_bias_step, start_s: 15, gyro_rad_s: [0.001, 0, 0]}
  - {type: imu_bias_step, start_s: 16, gyro_rad_s: [0.001, 0, 0]}
  - {type: imu_bias_step, start_s: 17, gyro_rad_s: [0.001, 0, 0]}
