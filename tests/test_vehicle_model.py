"""The MuJoCo quadrotor (models/quad.xml, sim/plant/vehicle.py): physical checks of the model."""

import math

import mujoco
import numpy as np
import pytest

from sim.plant.vehicle import Vehicle


@pytest.fixture(scope="module")
def vehicle():
    return Vehicle()


def _hold(vehicle, thrust_n, duration_s):
    for _ in range(int(round(duration_s / vehicle.params.timestep_s))):
        vehicle.step(thrust_n)


def test_the_vehicle_parameters_are_the_models():
    """VehicleParams against MuJoCo's own arrays: the bodies' masses, gravity, the
    actuators' control range and gear (thrust along body z per unit of control), the
    motors' time constant (dynprm of the filterexact dynamics) and the timestep."""
    vehicle = Vehicle()
    m, p = vehicle.model, vehicle.params
    assert p.mass_kg == pytest.approx(float(m.body_mass.sum()), rel=1e-14)
    assert p.gravity_m_s2 == pytest.approx(-float(m.opt.gravity[2]), rel=1e-15)
    max_thrust_n = m.actuator_ctrlrange[:, 1] * m.actuator_gear[:, 2]
    np.testing.assert_allclose(p.thrust_max_n, max_thrust_n, rtol=1e-15)
    thrust_to_weight = max_thrust_n.sum() / (p.mass_kg * p.gravity_m_s2)
    assert np.all(m.actuator_dyntype == mujoco.mjtDyn.mjDYN_FILTEREXACT)
    assert p.motor_tau_s == float(m.actuator_dynprm[0, 0]) and p.timestep_s == m.opt.timestep
    # The airframe class the issue asks for (requirements): about 1.5 kg, thrust-to-weight
    # 2 to 2.5, a motor time constant of 30 to 50 ms.
    assert 1.4 <= p.mass_kg <= 1.6
    assert 2.0 <= thrust_to_weight <= 2.5
    assert 0.03 <= p.motor_tau_s <= 0.05


def test_hover_thrust_per_rotor_is_a_quarter_of_the_weight(vehicle):
    """m g / 4 on each rotor (mass from mj_getTotalmass) holds the vehicle still.

    Measured after 1 s: no displacement and no rotation at all (the centre of mass lies
    on the rotors' thrust centroid, the thrust balances the weight to the last bit). The
    1 um bound detects a thrust error of 2e-7 (1/2 (2e-7 g) t^2 = 1 um in 1 s).
    """
    p = vehicle.params
    hover = p.hover_thrust_per_rotor_n
    assert hover == pytest.approx(p.mass_kg * p.gravity_m_s2 / 4.0, rel=1e-12)

    vehicle.reset((0.0, 0.0, 10.0), airborne=True)
    np.testing.assert_allclose(vehicle.rotor_thrust_n, hover, rtol=1e-12)
    t = 1.0
    _hold(vehicle, np.full(4, hover), t)
    s = vehicle.true_state()
    tolerance_m = 1e-6
    assert abs(s.pos_enu_m[2] - 10.0) < tolerance_m
    assert np.linalg.norm(s.pos_enu_m[:2]) < tolerance_m
    assert np.linalg.norm(s.omega_body_rad_s) < 1e-9
    # The IMU reads the thrust as +g of specific force along body z (measured: exactly).
    np.testing.assert_allclose(vehicle.measurands().specific_force_body_m_s2, [0.0, 0.0, p.gravity_m_s2], atol=1e-9)


def test_free_fall_matches_half_g_t_squared():
    """Motors off, drag off: the drop after t equals g t^2 / 2 to the integrator's order.

    MuJoCo's semi-implicit Euler gives exactly g dt^2 N (N + 1) / 2 after N steps, a
    relative excess of dt / t (0.2 % at 1 s with dt = 2 ms); velocity is exactly g t.
    The accelerometer reads zero specific force in free fall. Measured: the sum's formula
    to 5e-15 and g t to 1e-14 (rounding; bounds 1e-12).
    """
    vehicle = Vehicle(drag_enabled=False)
    p = vehicle.params
    g, dt, t = p.gravity_m_s2, p.timestep_s, 1.0
    vehicle.reset((0.0, 0.0, 50.0))
    _hold(vehicle, np.zeros(4), t)
    s = vehicle.true_state()
    drop = 50.0 - s.pos_enu_m[2]
    assert s.time_s == pytest.approx(t, abs=1e-9)
    assert abs(drop - 0.5 * g * t**2) <= 0.5 * g * t**2 * (dt / t) + 1e-9
    n = int(round(t / dt))
    assert drop == pytest.approx(g * dt * dt * n * (n + 1) / 2.0, rel=1e-12)
    assert s.vel_enu_m_s[2] == pytest.approx(-g * t, rel=1e-12)
    np.testing.assert_allclose(vehicle.measurands().specific_force_body_m_s2, 0.0, atol=1e-9)


@pytest.mark.parametrize("rotor", range(4))
def test_each_rotor_yaw_torque_sign(vehicle, rotor):
    """A counter-clockwise rotor (seen from above) yaws the body clockwise, and vice versa.

    PX4 quad-X layout: the front-right and rear-left rotors spin counter-clockwise
    (spin +1), the other diagonal clockwise. One rotor alone at 5 N gives a yaw torque
    of -spin * k * 5 N about body z (exact), and the body's yaw acceleration has that sign.
    """
    p = vehicle.params
    x, y = p.rotor_pos_body_m[rotor, :2]
    expected_spin = 1.0 if x * y < 0.0 else -1.0  # front-right / rear-left: CCW
    assert p.rotor_spin[rotor] == expected_spin
    assert p.rotor_spin.sum() == 0.0  # the reaction torques cancel at equal thrusts

    thrust = np.zeros(4)
    thrust[rotor] = 5.0
    vehicle.reset((0.0, 0.0, 10.0))
    vehicle.data.act[:] = thrust  # the lagged thrust itself, no ramp
    vehicle.step(thrust)
    # Free-joint rotational dofs are body axes; the level body's z is the world's.
    yaw_torque = vehicle.data.qfrc_actuator[5]
    assert yaw_torque == pytest.approx(-expected_spin * p.torque_per_thrust_m * 5.0, rel=1e-9)
    assert math.copysign(1.0, vehicle.true_state().omega_body_rad_s[2]) == -expected_spin


def test_motor_lag_reaches_63_percent_after_one_time_constant(vehicle):
    """First-order motor: a thrust step reaches 1 - 1/e = 63.2 % after tau. MuJoCo's
    filterexact dynamics is the exact discretisation: measured 3e-16 off (bound 1e-12)."""
    p = vehicle.params
    vehicle.reset((0.0, 0.0, 10.0))
    step_n = p.hover_thrust_per_rotor_n
    n = int(round(p.motor_tau_s / p.timestep_s))
    _hold(vehicle, np.full(4, step_n), n * p.timestep_s)
    np.testing.assert_allclose(vehicle.rotor_thrust_n / step_n, 1.0 - math.exp(-1.0), atol=1e-12)


def test_accelerometer_reads_plus_g_along_body_z_at_rest_on_the_ground(vehicle):
    """Landed at the home point, motors off: the accelerometer reads (0, 0, +g), from the
    first sample (reset settles the contact) and after 1 s. Measured: 1.8e-5 m/s^2 off,
    then 4e-10; bound 1e-4 m/s^2 (1e-5 g)."""
    p = vehicle.params
    up_g = [0.0, 0.0, p.gravity_m_s2]
    vehicle.reset()
    assert vehicle.time_s == 0.0
    assert vehicle.in_contact()
    # On its feet at the home point; the soft contact sinks by 0.11 mm (bound 0.3 mm).
    np.testing.assert_allclose(vehicle.true_state().pos_enu_m, [0.0, 0.0, p.landed_height_m], atol=3e-4)
    np.testing.assert_allclose(vehicle.measurands().specific_force_body_m_s2, up_g, atol=1e-4)
    _hold(vehicle, np.zeros(4), 1.0)
    assert vehicle.in_contact()
    assert np.linalg.norm(vehicle.true_state().vel_enu_m_s) < 1e-9  # measured: 8e-13 m/s
    np.testing.assert_allclose(vehicle.measurands().specific_force_body_m_s2, up_g, atol=1e-4)


def _contacts_of(vehicle) -> int:
    """How many of MuJoCo's contacts involve a geom of the vehicle's body (its contact list)."""
    d, m, body = vehicle.data, vehicle.model, vehicle.addresses.body
    return sum(body in (m.geom_bodyid[d.contact[i].geom1], m.geom_bodyid[d.contact[i].geom2]) for i in range(d.ncon))


def test_the_contact_sensor_counts_the_vehicles_contacts():
    """The model's truth_contact sensor (what the mission scores touchdown, crash and a
    disarm in the air on, in the compiled loop) against MuJoCo's contact list, at every
    step of a drop from 0.5 m, a hop and the landing after it, stepped as the flight loop
    does (mj_step2, then mj_step1: collision and the position-stage sensors), and at the
    worst attitudes just above and on the ground (upside down, on its side, on a diagonal)."""
    vehicle = Vehicle()
    m, d = vehicle.model, vehicle.data
    adr = vehicle.addresses.sensors["truth_contact"].start
    vehicle.reset(pos_enu_m=(0.0, 0.0, 0.5), airborne=True)
    d.act[:] = 0.0
    changes, touching = 0, False
    for k in range(3000):
        if k:
            mujoco.mj_step2(m, d)
        d.ctrl[:] = 3.0 if 1000 < k < 1400 else (8.0 if 1400 <= k < 1500 else 0.0)  # lift off, climb, fall back
        mujoco.mj_step1(m, d)
        assert d.sensordata[adr] == _contacts_of(vehicle), k
        assert vehicle.in_contact() == (_contacts_of(vehicle) > 0)
        changes += vehicle.in_contact() != touching
        touching = vehicle.in_contact()
    assert changes == 3  # touchdown, lift-off, touchdown again
    half = math.sqrt(0.5)
    counts = []
    for quat in ([1, 0, 0, 0], [0, 1, 0, 0], [half, half, 0, 0], [half, 0, half, 0], [0.88, 0.33, 0.33, 0.0]):
        for z in (0.1, 0.35, 1.0):  # low enough to touch in some attitudes and not in others, and clear
            vehicle.reset(pos_enu_m=(0.0, 0.0, z))
            d.qpos[3:7] = np.asarray(quat, dtype=float) / np.linalg.norm(quat)
            mujoco.mj_forward(m, d)
            assert d.sensordata[adr] == _contacts_of(vehicle), (quat, z)
            counts.append(_contacts_of(vehicle))
    assert min(counts) == 0 and max(counts) > 0  # both cases met
