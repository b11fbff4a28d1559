<!--
  X-configuration quadrotor of the DJI Flame Wheel F450 class: the test vehicle of the
  reconnaissance testbed. This file is the single source of the vehicle's numbers:
  sim/vehicle.py reads mass, inertia, rotor geometry, spin directions, thrust limits,
  motor time constant and drag from the compiled model and keeps no second copy.

  Frames and units
  ================
  * World: ENU (x east, y north, z up), metres; origin at the home point on the ground.
  * Body "quad": FLU (x forward, y left, z up), origin at the centre of the arm plane.
  * SI units throughout: kg, m, s, N, N m, rad, tesla. Quaternions w x y z.

  Airframe (sources)
  ==================
  * DJI Flame Wheel F450 frame (DJI F450 product specification): diagonal wheelbase
    450 mm, so each motor sits 0.225 m from the centre; frame weight 282 g; take-off
    weight 800-1600 g. Recommended propulsion: 2212 / 920 KV motors, 10 x 4.5 in
    propellers, 3S-4S LiPo.
  * Mass budget (1.500 kg, the upper middle of DJI's take-off range): frame plates 106 g
    + flight electronics (flight controller, GPS, receiver, wiring) 150 g = hub 256 g;
    4 arms 44 g each + 4 ESCs 25 g each = 69 g per arm; 4 motors 55 g (2212 class);
    4 propellers 12 g (10 x 4.5 in); 3S 5000 mAh LiPo 370 g; camera and gimbal 250 g
    (the reconnaissance payload); 4 landing legs 20 g. Inertia is computed by MuJoCo
    from these geoms (uniform density per geom); the layout is symmetric in x and y, so
    the centre of mass is on the body z axis and hover needs four equal thrusts.
-->
<mujoco model="quad_x_f450">
  <compiler angle="radian" autolimits="true"/>

  <!--
    timestep 2 ms (500 Hz physics): fast enough for the 50 ms motor lag and a 250-500 Hz
    IMU. Euler, because sim/vehicle.py splits the step into mj_step2 / mj_step1 (which
    RK4 does not support) so that controls are applied to the current state.
    Gravity: standard gravity 9.80665 m/s^2 (CGPM 1901).
    magnetic: the Earth's field at the home point in ENU, tesla: rounded values of the
    order the World Magnetic Model gives for Kaifeng, Henan (34.8 N, 114.3 E): total
    intensity about 53 uT, inclination about 54 deg down, declination about 4 deg west
    (not computed from the WMM coefficients; good to a few uT and degrees). The
    estimator reads the same vector from the model as its reference, as a real autopilot
    reads the declination from a WMM table, so the numbers need only be plausible.
    density/viscosity stay 0: drag is an explicit force (see the custom numerics below),
    so MuJoCo's inertia-box fluid model must stay off.
  -->
  <option timestep="0.002" integrator="Euler" gravity="0 0 -9.80665"
          magnetic="-2.2e-6 3.10e-5 -4.30e-5" density="0" viscosity="0"/>

  <custom>
    <!--
      Quadratic body drag F_body_i = -1/2 rho CdA_i |v_air| v_air_body_i, applied in
      sim/vehicle.py to the air-relative velocity (so that wind can be passed in).
      CdA (m^2) per body axis x, y, z. Cd 1.0 for a bluff body (Hoerner, Fluid-Dynamic
      Drag, 1965: 1.0-1.2 for boxes and cylinders in cross-flow) times the projected
      areas of these geoms: front/side about 0.05 m^2 (hub, battery, camera, legs and
      the edge-on rotors), top about 0.10 m^2 (hub and arms; the rotor disks are open).
      At 10 m/s this gives 3.1 N, so level cruise needs 11.8 deg of tilt (measured in
      the closed-loop cruise of tests/test_estimator.py). Rotor (induced) drag and blade
      flapping are not modelled.
    -->
    <numeric name="drag_cda_body_m2" data="0.05 0.05 0.10"/>
    <!-- ISA sea-level air density, kg/m^3 (ICAO Doc 7488). -->
    <numeric name="air_density_kg_m3" data="1.225"/>
  </custom>

  <visual>
    <global offwidth="1280" offheight="720"/>
  </visual>

  <default>
    <!--
      A rotor: thrust along the rotor site's +z, control in newtons, clamped to
      [0, T_max]. gear="0 0 1 0 0 -s k": 1 N of force and -s k N m of reaction yaw torque
      per newton of thrust, where s = +1 for a rotor spinning counter-clockwise seen
      from above (its reaction torque on the body is clockwise, negative about z).
      T_max 8.34 N: about 850 g of static thrust for a 2212 / 920 KV motor with a
      10 x 4.5 in propeller on 3S (manufacturer thrust tables of this class); four give
      33.4 N against a weight of 14.7 N, a thrust-to-weight ratio of 2.27.
      k = 0.016 m: torque/thrust ratio Q/T = C_P D / (2 pi C_T) with static coefficients
      C_T ~ 0.11, C_P ~ 0.045 for a 10 x 4.5 in propeller (UIUC Propeller Data Site) and
      D = 0.254 m; the same order as the Skydio X2 in MuJoCo Menagerie (0.0201 m).
      Motor lag: first-order, time constant 0.05 s, as PX4 SITL's first-order motor
      model (see shared/reference/field-notes.md; RotorPy's Crazyflie uses 0.072 s for a
      far smaller motor), the top of the 30-50 ms range of issue 3. dyntype filterexact integrates it exactly (act approaches
      ctrl by 1 - exp(-dt/tau) per step), so the step response reaches 63.2 % after
      one time constant for any timestep. The lagged thrust is data.act.
    -->
    <general ctrlrange="0 8.34" dyntype="filterexact" dynprm="0.05"
             gaintype="fixed" gainprm="1" biastype="none"/>
    <default class="quad">
      <!-- Vehicle geoms collide with the world (ground) only: conaffinity 0. -->
      <geom contype="1" conaffinity="0" rgba="0.25 0.25 0.28 1"/>
      <default class="rotor">
        <!-- Rotor disks are visual only: a 10 in disk at 0.225 m would graze the ground
             on any landing with a little tilt, and a blade strike is not modelled. -->
        <geom type="cylinder" size="0.127 0.003" mass="0.012" contype="0" conaffinity="0"
              rgba="0.6 0.6 0.65 0.35"/>
      </default>
      <default class="motor">
        <!-- 2212-class outrunner: 28 mm diameter, 28 mm tall, 55 g. -->
        <geom type="cylinder" size="0.014 0.014" mass="0.055" rgba="0.1 0.1 0.1 1"/>
      </default>
      <default class="arm">
        <geom type="capsule" size="0.012" mass="0.069"/>
      </default>
      <default class="leg">
        <geom type="capsule" size="0.006" mass="0.016" contype="0"/>
      </default>
      <default class="foot">
        <!-- The feet are the contact points of the landed vehicle. -->
        <geom type="sphere" size="0.012" mass="0.004" friction="1.0 0.005 0.0001"
              rgba="0.1 0.1 0.1 1"/>
      </default>
    </default>
  </default>

  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.32 0.36 0.30" rgb2="0.28 0.32 0.26"
             width="512" height="512"/>
    <material name="grid" texture="grid" texrepeat="50 50" reflectance="0"/>
  </asset>

  <worldbody>
    <light name="sun" pos="0 0 50" dir="0 0 -1" directional="true"/>
    <!-- The ground at the home point's height; infinite plane, friction 1. -->
    <geom name="ground" type="plane" size="0 0 1" material="grid" contype="1" conaffinity="1"/>

    <!-- pos is overwritten by sim/vehicle.py at reset (landed at the home point). -->
    <body name="quad" pos="0 0 0.2" childclass="quad">
      <freejoint name="root"/>

      <!-- Hub: two 140 mm plates 40 mm apart, with the flight electronics. -->
      <geom name="hub" type="box" size="0.07 0.07 0.02" mass="0.256"/>
      <!-- 3S 5000 mAh LiPo, 140 x 45 x 30 mm, strapped on the top plate. -->
      <geom name="battery" type="box" size="0.07 0.0225 0.015" pos="0 0 0.035" mass="0.370"
            rgba="0.15 0.3 0.6 1"/>
      <!-- Camera and 2-axis gimbal under the hub: the reconnaissance payload. -->
      <geom name="camera" type="box" size="0.04 0.04 0.035" pos="0 0 -0.055" mass="0.250"
            rgba="0.05 0.05 0.05 1"/>

      <!--
        The reconnaissance camera, on an IDEAL two-axis stabilised gimbal under the payload box
        (sim/plant/camera.py poses it kinematically at each photo: roll held at 0, pitch held at
        the scenario's camera.gimbal_pitch_deg, default -90 deg, straight down; yaw following the
        body's heading; the optical centre at this mount point, carried by the body). A camera
        has no mass and no contact: the physics is that of the model without it.
        The pose written here is the gimbal's at pitch -90 deg on a level body: looking down
        (a MuJoCo camera looks along its -z), the image's right towards the body's right (-y)
        and its top towards the body's front (+x).
        Intrinsics of a DJI Phantom 3 Professional class camera (DJI's specification): a Sony
        EXMOR 1/2.3 in CMOS, 6.17 x 4.55 mm (sensorsize, in metres), 4000 x 3000 px stills
        (resolution), lens "FOV 94 deg, 20 mm (35 mm format equivalent)". The focal length is
        the equivalent scaled by the diagonals of the sensor and of 35 mm film:
        f = 20 mm x 7.67 mm / 43.27 mm = 3.543 mm (focal, in metres), which gives a horizontal
        field of view of 2 atan(6.17 / (2 x 3.543)) = 82.1 deg and a diagonal one of 94.5 deg
        (the datasheet's 94). The photos are rendered at camera.width x camera.height (default
        640 x 480) with square pixels over this horizontal field of view.
      -->
      <camera name="gimbal" pos="0 0 -0.095" xyaxes="0 -1 0  1 0 0"
              sensorsize="0.00617 0.00455" focal="0.003543 0.003543" resolution="4000 3000"/>

      <!-- Arms at +-45 deg, from the hub edge to the motors at 0.225 m (0.1591 m per axis).
           PX4 quad-X numbering: 0 front-right, 1 rear-left, 2 front-left, 3 rear-right. -->
      <geom name="arm0" class="arm" fromto="0.035 -0.035 0  0.1591 -0.1591 0" rgba="0.8 0.1 0.1 1"/>
      <geom name="arm1" class="arm" fromto="-0.035 0.035 0  -0.1591 0.1591 0"/>
      <geom name="arm2" class="arm" fromto="0.035 0.035 0  0.1591 0.1591 0" rgba="0.8 0.1 0.1 1"/>
      <geom name="arm3" class="arm" fromto="-0.035 -0.035 0  -0.1591 -0.1591 0"/>

      <geom name="motor0" class="motor" pos="0.1591 -0.1591 0.02"/>
      <geom name="motor1" class="motor" pos="-0.1591 0.1591 0.02"/>
      <geom name="motor2" class="motor" pos="0.1591 0.1591 0.02"/>
      <geom name="motor3" class="motor" pos="-0.1591 -0.1591 0.02"/>

      <geom name="prop0" class="rotor" pos="0.1591 -0.1591 0.037"/>
      <geom name="prop1" class="rotor" pos="-0.1591 0.1591 0.037"/>
      <geom name="prop2" class="rotor" pos="0.1591 0.1591 0.037"/>
      <geom name="prop3" class="rotor" pos="-0.1591 -0.1591 0.037"/>

      <!-- Landing gear: four splayed legs from under the hub, feet 0.19 m below the
           arm plane (the camera hangs 0.09 m below it). -->
      <geom name="leg0" class="leg" fromto="0.06 -0.06 -0.02  0.11 -0.11 -0.178"/>
      <geom name="leg1" class="leg" fromto="-0.06 0.06 -0.02  -0.11 0.11 -0.178"/>
      <geom name="leg2" class="leg" fromto="0.06 0.06 -0.02  0.11 0.11 -0.178"/>
      <geom name="leg3" class="leg" fromto="-0.06 -0.06 -0.02  -0.11 -0.11 -0.178"/>
      <geom name="foot0" class="foot" pos="0.11 -0.11 -0.178"/>
      <geom name="foot1" class="foot" pos="-0.11 0.11 -0.178"/>
      <geom name="foot2" class="foot" pos="0.11 0.11 -0.178"/>
      <geom name="foot3" class="foot" pos="-0.11 -0.11 -0.178"/>

      <!-- Rotor hubs: thrust acts here along +z (the rotor axis). -->
      <site name="rotor0" pos="0.1591 -0.1591 0.037" size="0.01"/>
      <site name="rotor1" pos="-0.1591 0.1591 0.037" size="0.01"/>
      <site name="rotor2" pos="0.1591 0.1591 0.037" size="0.01"/>
      <site name="rotor3" pos="-0.1591 -0.1591 0.037" size="0.01"/>

      <!-- The IMU (and magnetometer) at the body origin, axes aligned with FLU. -->
      <site name="imu" pos="0 0 0" size="0.008" rgba="0 1 0 1"/>
      <!-- GPS antenna on a 0.1 m mast above the battery (the estimator corrects for the
           lever arm). -->
      <site name="gps" pos="0 0 0.10" size="0.01" rgba="1 1 0 1"/>
    </body>
  </worldbody>

  <actuator>
    <!-- Rotor spin s: 0 and 1 counter-clockwise (s = +1), 2 and 3 clockwise (s = -1),
         as PX4's quad-X. -->
    <general name="thrust0" site="rotor0" gear="0 0 1 0 0 -0.016"/>
    <general name="thrust1" site="rotor1" gear="0 0 1 0 0 -0.016"/>
    <general name="thrust2" site="rotor2" gear="0 0 1 0 0 0.016"/>
    <general name="thrust3" site="rotor3" gear="0 0 1 0 0 0.016"/>
  </actuator>

  <sensor>
    <!-- Ideal IMU: specific force (m/s^2) and angular rate (rad/s) in the IMU site frame,
         magnetic field (tesla). Noise, bias and sampling are added in sim/sensors.py
         (the MJCF noise attribute does nothing since MuJoCo 3.1.4). -->
    <accelerometer name="imu_accel" site="imu"/>
    <gyro name="imu_gyro" site="imu"/>
    <magnetometer name="imu_mag" site="imu"/>

    <!-- Ground truth: the body frame (objtype xbody: the frame, not the centre of mass)
         in the world, and the GPS antenna. -->
    <framepos name="truth_pos" objtype="xbody" objname="quad"/>
    <framequat name="truth_quat" objtype="xbody" objname="quad"/>
    <framelinvel name="truth_linvel" objtype="xbody" objname="quad"/>
    <frameangvel name="truth_angvel" objtype="xbody" objname="quad"/>
    <framepos name="gps_pos" objtype="site" objname="gps"/>
    <framelinvel name="gps_linvel" objtype="site" objname="gps"/>

    <!-- Ground truth of contact: how many contacts any geom of the vehicle has with the
         world (MuJoCo's contact sensor, its "found" count; a position-stage sensor, so
         current after mj_step1's collision detection). The mission scores touchdown,
         crash and a disarm in the air on it; the vehicle's control never reads it. -->
    <contact name="truth_contact" subtree1="quad" data="found" num="1"/>
  </sensor>
</mujoco>
