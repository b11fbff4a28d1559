"""The cascade without a simulator: scheduling, setpoint geometry, limits, interfaces."""

import math
import subprocess
import sys
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from scipy.spatial.transform import Rotation

from controllers.attitude import attitude_error_body, attitude_error_body_tilt_first, attitude_from_thrust
from controllers.cascade import CascadeController, Setpoint, mat3_vec
from controllers.gains import LoopRates, load_gains
from controllers.mixer import Airframe
from core.rotations import quat_multiply, quat_to_rotmat, rotmat_to_quat, yaw_of_quat
from sim.plant.state import VehicleState
from sim.plant.vehicle import VehicleParams, load_model

REPO = Path(__file__).resolve().parents[1]
ARM_M = 0.225 / math.sqrt(2.0)
F450 = Airframe(
    mass_kg=1.5,
    inertia_body_kg_m2=np.diag([0.0141, 0.0147, 0.0231]),
    rotor_pos_body_m=np.array([[1, -1, 0], [-1, 1, 0], [1, 1, 0], [-1, -1, 0]]) * ARM_M,
    rotor_spin=np.array([1.0, 1.0, -1.0, -1.0]),
    torque_per_thrust_m=0.016,
    thrust_min_n=np.zeros(4),
    thrust_max_n=np.full(4, 8.34),
)
LEVEL = np.array([1.0, 0.0, 0.0, 0.0])


def state(pos=(0.0, 0.0, 2.0), vel=(0.0, 0.0, 0.0), quat=LEVEL, omega=(0.0, 0.0, 0.0)):
    """A duck-typed state: any object with the four attributes will do."""
    return SimpleNamespace(
        pos_enu_m=np.array(pos, float), vel_enu_m_s=np.array(vel, float),
        quat_wxyz=np.array(quat, float), omega_body_rad_s=np.array(omega, float),
    )


def quat_about(axis, angle_rad):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return np.array([math.cos(angle_rad / 2), *(math.sin(angle_rad / 2) * axis)])


def test_controllers_import_neither_mujoco_nor_rerun_nor_sim():
    code = (
        "import sys, controllers, controllers.cascade, controllers.mixer, controllers.pid, controllers.gains;"
        "bad = [m for m in sys.modules if m.split('.')[0] in ('mujoco', 'rerun', 'sim')];"
        "sys.exit(repr(bad) if bad else 0)"
    )
    result = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr or result.stdout


def test_each_loop_runs_at_its_configured_rate():
    gains = replace(load_gains(), rates=LoopRates(rate_hz=500.0, attitude_hz=250.0, position_hz=50.0))
    c = CascadeController(F450, gains)
    counts = {"position": 0, "attitude": 0, "rate": 0}
    dt = 0.001  # the caller runs at 1 kHz
    for k in range(1000):
        for loop in c.update(state(), Setpoint([0, 0, 2]), k * dt).loops_run:
            counts[loop] += 1
    assert counts == {"position": 50, "attitude": 250, "rate": 500}


def test_the_default_rates_run_every_loop_on_the_first_call_and_hold_in_between():
    c = CascadeController(F450)
    first = c.update(state(), Setpoint([0, 0, 2]), 0.0)
    assert first.loops_run == ("position", "attitude", "rate")
    held = c.update(state(pos=(1.0, 0.0, 2.0)), Setpoint([0, 0, 2]), 0.0005)
    assert held.loops_run == ()
    assert np.array_equal(held.thrust_n, first.thrust_n)


def test_time_must_not_go_backwards():
    c = CascadeController(F450)
    c.update(state(), Setpoint([0, 0, 2]), 1.0)
    with pytest.raises(ValueError, match="backwards"):
        c.update(state(), Setpoint([0, 0, 2]), 0.5)


def test_at_rest_on_the_setpoint_the_command_is_level_hover():
    cmd = CascadeController(F450).update(state(), Setpoint([0, 0, 2]), 0.0)
    assert np.allclose(cmd.thrust_n, F450.weight_n / 4.0, rtol=1e-12)
    assert np.allclose(cmd.attitude_setpoint_quat_wxyz, LEVEL, atol=1e-12)
    assert np.allclose(cmd.rate_setpoint_body_rad_s, 0.0) and np.allclose(cmd.torque_body_nm, 0.0)
    assert cmd.collective_thrust_n == pytest.approx(F450.weight_n)
    assert cmd.saturation.tolist() == [0, 0, 0, 0] and not cmd.tilt_limited


def test_a_target_to_the_east_tilts_body_z_east_keeping_the_heading():
    yaw = math.radians(30.0)
    cmd = CascadeController(F450).update(state(quat=quat_about([0, 0, 1], yaw)), Setpoint([0.5, 0, 2], yaw), 0.0)
    R = quat_to_rotmat(cmd.attitude_setpoint_quat_wxyz)
    assert R[0, 2] > 0.0 and R[1, 2] == pytest.approx(0.0, abs=1e-12)  # body z leans east only
    assert yaw_of_quat(cmd.attitude_setpoint_quat_wxyz) == pytest.approx(yaw, abs=1e-12)
    # The thrust vector is m (a_sp + g): its tilt is atan(a_east / (g + a_up)).
    a = cmd.acc_setpoint_enu_m_s2
    assert math.atan2(R[0, 2], R[2, 2]) == pytest.approx(math.atan2(a[0], a[2]), abs=1e-12)


def test_the_tilt_limit_caps_the_attitude_setpoint_and_freezes_horizontal_integrators():
    c = CascadeController(F450)
    cmd = c.update(state(), Setpoint([-100, 60, 2]), 0.0)
    R = quat_to_rotmat(cmd.attitude_setpoint_quat_wxyz)
    tilt = math.acos(R[2, 2])
    assert cmd.tilt_limited and tilt == pytest.approx(c.gains.limits.max_tilt_rad, abs=1e-9)
    # The horizontal thrust keeps the direction of the request.
    assert math.atan2(R[1, 2], R[0, 2]) == pytest.approx(math.atan2(60, -100), abs=1e-9)
    for k in range(1, 200):
        c.update(state(), Setpoint([-100, 60, 2]), k * 0.004)
    assert np.all(c.loops["velocity"].integral[:2] == 0.0)


def test_the_rate_loop_torque_is_inertia_times_angular_acceleration():
    gains = load_gains(overrides={"rate": {"roll_pitch": {"ki": 0, "kd": 0}, "yaw": {"ki": 0}},
                                  "attitude": {"roll_pitch": {"ki": 0}, "yaw": {"ki": 0}}})
    c = CascadeController(F450, gains)
    # Level, at rest, attitude setpoint level: a 0.1 rad/s roll rate gives alpha = -kp 0.1.
    cmd = c.update(state(omega=(0.1, 0.0, 0.0)), Setpoint([0, 0, 2]), 0.0)
    kp_rate = gains.rate.roll_pitch.kp
    # omega x J omega vanishes for a rotation about a principal axis.
    assert cmd.torque_body_nm[0] == pytest.approx(-0.0141 * kp_rate * 0.1, rel=1e-12)


def test_the_inertia_products_are_left_to_right_sums():
    """mat3_vec (the rate loop's products with the inertia): each component (m0 x + m1 y)
    + m2 z, exactly (no BLAS, whose order of summation may differ); numpy's to rounding."""
    rng = np.random.default_rng(3)
    for _ in range(200):
        m = rng.normal(size=(3, 3)) * np.exp(rng.uniform(-5.0, 5.0))
        v = rng.normal(size=3)
        rows, (x, y, z) = m.tolist(), v.tolist()
        got = list(mat3_vec(m, x, y, z))
        assert got == [(r0 * x + r1 * y) + r2 * z for r0, r1, r2 in rows]
        np.testing.assert_allclose(got, m @ v, rtol=1e-12, atol=1e-12 * np.abs(m).max())


def test_the_rate_loop_torque_includes_the_gyroscopic_term_for_a_full_inertia():
    """tau = J alpha + omega x (J omega) with a non-diagonal J, against numpy's products
    (to rounding: the controller sums its products in a fixed order, numpy's BLAS may not)."""
    J = np.array([[0.0141, 0.0004, -0.0002], [0.0004, 0.0147, 0.0003], [-0.0002, 0.0003, 0.0231]])
    frame = replace(F450, inertia_body_kg_m2=J)
    gains = load_gains(overrides={"rate": {"roll_pitch": {"ki": 0, "kd": 0}, "yaw": {"ki": 0, "kd": 0}}})
    c = CascadeController(frame, gains)
    omega = np.array([0.7, -0.4, 1.1])
    cmd = c.update(state(omega=tuple(omega)), Setpoint([0, 0, 2]), 0.0)
    alpha = np.array([gains.rate.roll_pitch.kp, gains.rate.roll_pitch.kp, gains.rate.yaw.kp])
    alpha = alpha * (cmd.rate_setpoint_body_rad_s - omega)
    limits = np.array([gains.rate.roll_pitch.output_limit, gains.rate.roll_pitch.output_limit,
                       gains.rate.yaw.output_limit])
    alpha = np.clip(alpha, -limits, limits)
    expected = J @ alpha + np.cross(omega, J @ omega)
    np.testing.assert_allclose(cmd.torque_body_nm, expected, rtol=1e-12, atol=1e-15)


def test_the_command_accepts_the_sim_state_type():
    s = VehicleState(0.0, [0, 0, 2], [0, 0, 0], LEVEL, [0, 0, 0])
    cmd = CascadeController(F450).update(s, Setpoint([0, 0, 2]), 0.0)
    assert np.allclose(cmd.thrust_n, F450.weight_n / 4.0)


def test_setpoints_validate_themselves():
    with pytest.raises(ValueError, match="pos_enu_m"):
        Setpoint([0, 0])
    with pytest.raises(ValueError, match="yaw_rad"):
        Setpoint([0, 0, 0], math.nan)
    assert np.array_equal(Setpoint([1, 2, 3]).vel_ff_enu_m_s, np.zeros(3))


# -- attitude geometry -------------------------------------------------------------------------

unit_quats = st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(lambda q: np.linalg.norm(q) > 0.1)


@settings(max_examples=200, deadline=None)
@given(unit_quats)
def test_rotmat_and_quaternion_round_trip(q):
    q = np.asarray(q) / np.linalg.norm(q)
    back = rotmat_to_quat(quat_to_rotmat(q))
    assert np.allclose(back, q, atol=1e-9) or np.allclose(back, -q, atol=1e-9)  # q and -q: one rotation
    assert back[0] >= 0.0
    R = quat_to_rotmat(q)
    assert np.allclose(R @ R.T, np.eye(3), atol=1e-12) and np.linalg.det(R) == pytest.approx(1.0)


@settings(max_examples=200, deadline=None)
@given(unit_quats, st.lists(st.floats(-3, 3), min_size=3, max_size=3))
def test_the_attitude_error_rotates_the_body_onto_the_setpoint(q, rotvec):
    q = np.asarray(q) / np.linalg.norm(q)
    v = np.asarray(rotvec)
    angle = np.linalg.norm(v)
    if angle > math.pi - 1e-3 or angle < 1e-9:
        return
    q_sp = quat_multiply(q, quat_about(v, angle))  # rotate by v in body axes
    assert np.allclose(attitude_error_body(q, q_sp), v, atol=1e-9)


def test_a_30_degree_roll_error_is_minus_30_degrees_about_body_x():
    e = attitude_error_body(quat_about([1, 0, 0], math.radians(30)), LEVEL)
    assert np.allclose(e, [-math.radians(30), 0, 0], atol=1e-12)


def _scipy(q_wxyz) -> Rotation:
    return Rotation.from_quat(np.roll(q_wxyz, -1))  # SciPy stores x y z w


@settings(max_examples=200, deadline=None)
@given(unit_quats, unit_quats, st.floats(0.05, 1.0))
def test_the_tilt_first_error_turns_the_thrust_fully_and_the_yaw_by_its_weight(q, q_sp, weight):
    """Checked with SciPy's rotations: the body rotation ``e`` (its yaw component scaled
    back by the weight) brings body z exactly onto the setpoint's, and leaves a rotation
    about that axis of (1 - weight) times the yaw that the tilt alone leaves."""
    q = np.asarray(q) / np.linalg.norm(q)
    q_sp = np.asarray(q_sp) / np.linalg.norm(q_sp)
    R, R_sp = _scipy(q), _scipy(q_sp)
    z, z_sp = R.apply([0, 0, 1]), R_sp.apply([0, 0, 1])
    if z @ z_sp < -0.999:
        return  # near antiparallel: the full error is used (tested below)
    e = attitude_error_body_tilt_first(q, q_sp, weight) * [1.0, 1.0, weight]
    reached = R * Rotation.from_rotvec(e)
    np.testing.assert_allclose(reached.apply([0, 0, 1]), z_sp, atol=1e-9)
    # The reduced attitude: the shortest world rotation of body z onto the setpoint's.
    axis = np.cross(z, z_sp)
    angle = math.atan2(np.linalg.norm(axis), z @ z_sp)
    shortest = Rotation.from_rotvec(axis / np.linalg.norm(axis) * angle) if angle > 1e-12 else Rotation.identity()
    left = (shortest * R).inv() * R_sp  # about body z
    left_after = reached.inv() * R_sp
    yaw_left = left.as_rotvec()[2]
    np.testing.assert_allclose(left_after.as_rotvec(), [0, 0, (1.0 - weight) * yaw_left], atol=1e-8)


@settings(max_examples=100, deadline=None)
@given(unit_quats, unit_quats)
def test_a_yaw_weight_of_one_is_the_full_error(q, q_sp):
    q = np.asarray(q) / np.linalg.norm(q)
    q_sp = np.asarray(q_sp) / np.linalg.norm(q_sp)
    assert attitude_error_body_tilt_first(q, q_sp, 1.0).tolist() == attitude_error_body(q, q_sp).tolist()


def test_near_setpoint_the_tilt_first_error_is_the_small_angle_error():
    """Small errors: roll, pitch and yaw errors as the full error gives them (the yaw
    component scaled back by the weight), up to terms of second order, |v|^2 (1.25e-4 rad
    for the combined error, where 1.4e-5 is measured; single axes agree to 1e-12)."""
    q_sp = quat_about([0.3, -0.2, 1.0], 0.7)
    for v in ([0.01, 0, 0], [0, -0.01, 0], [0, 0, 0.01], [0.006, -0.005, 0.008]):
        v = np.array(v)
        q = quat_multiply(q_sp, quat_about(v, -np.linalg.norm(v)))
        np.testing.assert_allclose(attitude_error_body_tilt_first(q, q_sp, 0.4), v, atol=v @ v)


def test_upside_down_the_tilt_first_error_is_the_full_error_with_its_yaw_scaled():
    q = quat_about([1, 0, 0], math.pi - 1e-4)  # body z points down
    e_full = attitude_error_body(q, LEVEL)
    np.testing.assert_allclose(attitude_error_body_tilt_first(q, LEVEL, 0.5), e_full * [1, 1, 2], atol=0)


@pytest.mark.parametrize("yaw_deg", [0.0, 90.0, -135.0, 180.0])
def test_attitude_from_a_vertical_thrust_is_a_pure_yaw(yaw_deg):
    q = attitude_from_thrust([0, 0, 9.8], math.radians(yaw_deg))
    assert np.allclose(quat_to_rotmat(q), quat_to_rotmat(quat_about([0, 0, 1], math.radians(yaw_deg))), atol=1e-12)


def test_rate_mode_flies_the_rate_loop_on_a_held_body_rate() -> None:
    """set_rate_mode: the attitude loop stops and the rate loop tracks the given body rates
    (an autopilot's acro mode); None returns to attitude control."""
    controller = CascadeController(Airframe.from_params(VehicleParams.from_model(load_model())))
    level = VehicleState(time_s=0.0, pos_enu_m=np.zeros(3), vel_enu_m_s=np.zeros(3),
                         quat_wxyz=np.array([1.0, 0.0, 0.0, 0.0]), omega_body_rad_s=np.zeros(3))
    hold = Setpoint(np.zeros(3))
    controller.set_rate_mode([0.5, 0.0, 0.0])
    assert controller.rate_mode.tolist() == [0.5, 0.0, 0.0]
    cmd = controller.update(level, hold, 0.0)
    assert cmd.loops_run == ("position", "attitude", "rate")
    assert cmd.rate_setpoint_body_rad_s.tolist() == [0.5, 0.0, 0.0]
    assert not controller.loops["attitude"].record.state.has_prev.any()  # its PIDs did not step
    assert cmd.torque_body_nm[0] > 0.0  # rolling right-wing-down about +x needs a positive roll torque
    controller.set_rate_mode(None)
    cmd = controller.update(level, hold, 0.004)
    assert np.allclose(cmd.rate_setpoint_body_rad_s, 0.0, atol=1e-12)  # level at the setpoint: no rate asked
    with pytest.raises(Exception, match="rate_sp_body_rad_s"):
        controller.set_rate_mode([0.0, float("nan"), 0.0])
