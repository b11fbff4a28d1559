# Default gains of the cascade for models/quad.xml (F450-class X quad, 1.5 kg, inertia
# diag(0.0141, 0.0147, 0.0231) kg m^2 from the model's geoms, motor lag 50 ms, thrust to
# weight 2.27). Loaded by controllers.gains.load_gains; a file or a scenario mapping
# merged over these may set any subset of the keys.
#
# Units of each PID block follow its loop (error [E] -> output [U]):
#   kp [U]/[E], ki [U]/([E] s), kd [U] s/[E], epsilon [E] (integral separation: the
#   integrator runs only while |e| <= epsilon; null = always), integrator_limit [U]
#   (clamp of the integral's contribution), output_limit [U], d_cutoff_hz Hz (low-pass
#   filter on the measurement's derivative; null = none), separation (the form of the
#   integral separation: conditional = the frozen integral stays in the output, as
#   autopilots integrate conditionally; beta = the paper's u = Kp e + beta Ki int(e) +
#   Kd de/dt, the integral term leaves the output while |e| > epsilon).
# Missing keys of a block default to 0 (gains), null (epsilon, cutoff), .inf (limits),
# conditional (separation): the default keeps the output continuous where the error
# crosses epsilon (see controllers/pid.py).

rates:
  rate_hz: 250       # the IMU rate of sim/plant/sensors.py (ICM-20602 class, 250 Hz); issue 4: >= 250 Hz
  attitude_hz: 250   # issue 4: >= 100 Hz
  position_hz: 50    # PX4's position-control rate; issue 4: >= 25 Hz

# Position loop: error m -> velocity setpoint m/s. kp 1.5 1/s puts this loop's crossover
# a factor ~3 below the velocity loop's. The integrator (0.3 / 0.2 1/s^2) removes what
# the velocity integrator leaves of a disturbance's transient and any offset from a bias
# of the estimated velocity. Two integrators in cascade overshoot in their linear range;
# the paper's integral separation confines this one to within 5 cm of the setpoint, so
# that it is frozen through every step and waypoint change: switched off (epsilon:
# null), the 5 m step and the 2 m climb overshoot by ~4 % instead of ~0 %.
# output_limit: horizontal speed (a limit on the norm) and climb rate.
position:
  xy: {kp: 1.5, ki: 0.3, kd: 0.0, epsilon: 0.05, integrator_limit: 1.0, output_limit: 10.0}
  z:  {kp: 1.5, ki: 0.2, kd: 0.0, epsilon: 0.05, integrator_limit: 0.5, output_limit: 3.0}

# Velocity loop: error m/s -> acceleration m/s^2 (vertical: about hover). kp 5 1/s (xy):
# a crossover of 5.0 rad/s, a factor ~3 below the closed attitude loop's bandwidth (15
# rad/s; `python -m sim.tune`, column sep); 6 1/s (z): 5.8 rad/s. The integrator
# (2.5 1/s^2 horizontally, 3.0 1/s^2 vertically: both zeros at 0.5 rad/s) rejects drag
# and wind (5 m/s of wind is ~0.5 m/s^2 on this airframe); it is frozen beyond 0.5 (0.3)
# m/s of error and while the tilt or thrust limit is met. Vertically 1.0 1/s^2 (a zero
# at 0.17 rad/s) was too slow for the vertical drag, quadratic in the airspeed: climbing
# at 3 m/s through 8 m/s of wind (kaifeng_windy) the vehicle held 2.8 instead of 3 m/s
# for the whole take-off, the position loop had no speed left to take the lag back (the
# climb rate is the 3 m/s limit), and the first leg began up to 0.73 m below the cruise
# altitude (seeds 1-10); with 3.0 at most 0.27 m (sim.tune: vertical_velocity PM 68.6
# -> 65.3 deg, step overshoot 3.3 -> 8.3 %; altitude overshoot 6.8 -> 5.7 %). A small derivative on the
# measured velocity (filtered at 5 Hz) damps the attitude lag. Output limits: horizontal
# acceleration (a limit on the norm; the tilt limit usually cuts first) and 0.5 g
# vertically about hover, inside the motors' range.
velocity:
  xy: {kp: 5.0, ki: 2.5, kd: 0.1, epsilon: 0.5, integrator_limit: 3.0, output_limit: 10.0, d_cutoff_hz: 5.0}
  z:  {kp: 6.0, ki: 3.0, kd: 0.0, epsilon: 0.3, integrator_limit: 4.0, output_limit: 5.0}

# Attitude loop: error rad (body rotation vector) -> rate setpoint rad/s. kp 6.5 1/s
# (PX4's MC_ROLL_P / MC_PITCH_P default): a crossover of 7.1 rad/s with 62 deg of phase
# margin on the closed rate loop (whose bandwidth is ~23 rad/s; python-control,
# linearised), a step overshoot of 7.7 % (`python -m sim.tune`). kp 7 (7.6 rad/s, 59 deg)
# overshot a step by 10.9 %, and a tilt setpoint driven to the 35 deg limit by 2-3 deg:
# fault_gps_jump seed 6 tilted 38.4 deg true (37.8 estimated) when the position filter
# let the 10 m GPS jump in during a dwell; with 6.5 at most 37.3 deg on every shipped
# scenario, seeds 1-10 (tests/test_flight_goals.py). The paper's integral separation
# is here too: a small integrator (trim, CoM offset) active only within ~6 deg (0.1 rad)
# of the setpoint. Rate limits: 220 deg/s roll/pitch (PX4's MC_ROLLRATE_MAX default),
# 90 deg/s yaw (the airframe's yaw authority is weak, ~10 rad/s^2 at hover).
attitude:
  roll_pitch: {kp: 6.5, ki: 0.5, kd: 0.0, epsilon: 0.1, integrator_limit: 0.3, output_limit: 3.84}
  yaw:        {kp: 3.5, ki: 0.3, kd: 0.0, epsilon: 0.1, integrator_limit: 0.3, output_limit: 1.57}

# Rate loop: error rad/s -> angular acceleration rad/s^2 (times the inertia gives the
# torque, so these gains do not depend on the airframe's size). With the 50 ms motor
# lag and ~6 ms of sampling delay at 250 Hz, kp 20 1/s, ki 20 1/s^2 and kd 0.3 (on the
# gyro, filtered at 30 Hz, PX4's IMU_DGYRO_CUTOFF default) give 58 deg of phase margin
# at a crossover of 16 rad/s and a gain margin of 30 dB (`python -m sim.tune --loop
# rate_roll`: the sampled-data model of the compiled vehicle; a continuous Pade model
# gives 55 deg). Separation at 2 rad/s (~115 deg/s; PX4 fades its rate integrator out over
# 400 deg/s). Yaw: reaction torque only, so lower gains; output limits about the
# airframe's authority at hover.
rate:
  roll_pitch: {kp: 20.0, ki: 20.0, kd: 0.3, epsilon: 2.0, integrator_limit: 20.0, output_limit: 200.0, d_cutoff_hz: 30.0}
  yaw:        {kp: 8.0, ki: 5.0, kd: 0.0, epsilon: 1.0, integrator_limit: 5.0, output_limit: 12.0}

# Tilt before yaw: the heading setpoint follows the mission's at most at 45 deg/s (PX4's
# MPC_YAWRAUTO_MAX default), and the attitude loop turns 0.4 of a yaw error together with
# the tilt (PX4's MC_YAW_WEIGHT default), the rest after it: a 180 deg heading reversal
# at a leg start no longer cartwheels the vehicle. yaw_weight 1 and
# yaw_rate_auto_max_deg_s .inf give the full-attitude controller of before.
limits:
  max_tilt_deg: 35   # PX4's MPC_TILTMAX_AIR default is 45 deg; 35 deg leaves thrust for attitude
  yaw_rate_auto_max_deg_s: 45.0
  yaw_weight: 0.4
