"""Control allocation from the airframe's geometry: hover, yaw, inverse, saturation."""

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from controllers.errors import ParameterError
from controllers.mixer import _FEASIBILITY_SLACK_N, Airframe, Mixer, effectiveness_matrix
from sim.plant.vehicle import VehicleParams, load_model

# A 450 mm X quad in PX4's numbering (0 front-right, 1 rear-left, 2 front-left,
# 3 rear-right; 0 and 1 counter-clockwise), the numbers of models/quad.xml: arms of
# 0.225 m at 45 deg (0.1591 m per axis), k = 0.016 m, 0-8.34 N per rotor, 1.5 kg.
ARM_M = 0.225 / math.sqrt(2.0)
K_M = 0.016
T_MAX_N = 8.34
F450 = Airframe(
    mass_kg=1.5,
    inertia_body_kg_m2=np.diag([0.0141, 0.0147, 0.0231]),
    rotor_pos_body_m=np.array([[1, -1, 0], [-1, 1, 0], [1, 1, 0], [-1, -1, 0]]) * ARM_M + [0, 0, 0.037],
    rotor_spin=np.array([1.0, 1.0, -1.0, -1.0]),
    torque_per_thrust_m=K_M,
    thrust_min_n=np.zeros(4),
    thrust_max_n=np.full(4, T_MAX_N),
)
HOVER_N = F450.weight_n / 4.0


@pytest.fixture(scope="module")
def model_airframe():
    """The airframe read from the compiled models/quad.xml (needs MuJoCo and sim/)."""
    params = VehicleParams.from_model(load_model())
    return params, Airframe.from_params(params)


def test_effectiveness_is_the_x_quad_closed_form():
    B = effectiveness_matrix(F450)
    y, x = F450.rotor_pos_body_m[:, 1], F450.rotor_pos_body_m[:, 0]
    # thrust: 1 per rotor; roll: +y F; pitch: -x F (r x F_z); yaw: -s k (reaction torque).
    assert np.allclose(B, np.vstack([np.ones(4), y, -x, -F450.rotor_spin * K_M]), atol=1e-15)


def test_hover_gives_four_equal_thrusts_of_mg_over_4():
    r = Mixer(F450).allocate([F450.weight_n, 0.0, 0.0, 0.0])
    assert np.allclose(r.thrust_n, HOVER_N, rtol=1e-12)
    assert not r.saturated


def test_hover_on_the_model_read_from_mujoco(model_airframe):
    params, airframe = model_airframe
    r = Mixer(airframe).allocate([params.weight_n, 0.0, 0.0, 0.0])
    assert np.allclose(r.thrust_n, params.mass_kg * params.gravity_m_s2 / 4.0, rtol=1e-9)
    assert params.mass_kg == pytest.approx(1.5, rel=1e-9)


def test_a_pure_yaw_torque_gives_alternating_signs_around_the_frame():
    tau_z = 0.05  # N m
    r = Mixer(F450).allocate([F450.weight_n, 0.0, 0.0, tau_z])
    delta = r.thrust_n - HOVER_N
    # Each rotor carries a quarter of it through k: |delta| = tau / (4 k).
    assert np.allclose(np.abs(delta), tau_z / (4.0 * K_M), rtol=1e-12)
    # Positive yaw (counter-clockwise) is the reaction of the clockwise rotors (spin -1).
    assert np.all(np.sign(delta) == -F450.rotor_spin)
    # Walking round the frame by azimuth, the signs alternate.
    azimuth = np.arctan2(F450.rotor_pos_body_m[:, 1], F450.rotor_pos_body_m[:, 0])
    around = np.sign(delta[np.argsort(azimuth)])
    assert np.all(around * np.roll(around, 1) == -1)
    assert np.allclose(r.wrench_achieved, [F450.weight_n, 0, 0, tau_z], atol=1e-12)


def test_pure_roll_and_pitch_torques_act_on_the_expected_sides():
    m = Mixer(F450)
    roll = m.allocate([F450.weight_n, 0.2, 0.0, 0.0]).thrust_n - HOVER_N
    # Left rotors (y > 0) push harder: positive roll about +x, the left side goes up.
    assert np.all((roll > 0) == (F450.rotor_pos_body_m[:, 1] > 0))
    pitch = m.allocate([F450.weight_n, 0.0, 0.2, 0.0]).thrust_n - HOVER_N
    # Rear rotors (x < 0) push harder: positive pitch about +y (left), the nose goes down.
    assert np.all((pitch > 0) == (F450.rotor_pos_body_m[:, 0] < 0))


def test_allocation_followed_by_its_inverse_is_the_identity(model_airframe):
    for airframe in (F450, model_airframe[1]):
        m = Mixer(airframe)
        assert np.allclose(m.effectiveness @ m.allocation, np.eye(4), atol=1e-12)
        assert np.allclose(m.allocation @ m.effectiveness, np.eye(4), atol=1e-12)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(0.0, T_MAX_N), min_size=4, max_size=4))
def test_any_feasible_thrusts_round_trip_through_wrench_and_allocation(thrusts):
    m = Mixer(F450)
    r = m.allocate(m.wrench(thrusts))
    assert np.allclose(r.thrust_n, thrusts, atol=1e-9)
    assert not r.saturated


def _left_to_right(rows: list[list[float]], v: list[float]) -> list[float]:
    """Each component ``((r_0 v_0 + r_1 v_1) + r_2 v_2) + ...``, on Python floats."""
    out = []
    for row in rows:
        acc = row[0] * v[0]
        for r_i, v_i in zip(row[1:], v[1:]):
            acc = acc + r_i * v_i
        out.append(acc)
    return out


def test_the_products_are_left_to_right_sums():
    """A w (the feasible path) and B f (the achieved wrench): each component a left-to-right
    sum of products, exactly (no BLAS, whose order of summation may differ); numpy's to
    rounding."""
    m = Mixer(F450)
    A, B = m.allocation, m.effectiveness
    rng = np.random.default_rng(8)
    saturated = 0
    for _ in range(200):
        w = np.array([rng.uniform(0.0, 30.0), *rng.normal(0.0, 0.3, 3)])
        r = m.allocate(w)
        if not r.saturated:  # the feasible path: np.clip(A w, lo, hi) of the same sums
            assert r.thrust_n.tolist() == np.clip(_left_to_right(A.tolist(), w.tolist()), 0.0, T_MAX_N).tolist()
        else:
            saturated += 1
            assert r.wrench_achieved.tolist() == _left_to_right(B.tolist(), r.thrust_n.tolist())
        np.testing.assert_allclose(r.wrench_achieved, B @ r.thrust_n, rtol=1e-12, atol=1e-12)
    assert 0 < saturated < 200  # both paths


def test_under_saturation_yaw_is_given_up_first():
    m = Mixer(F450)
    cmd = np.array([F450.weight_n, 0.3, -0.2, 0.4])  # 0.4 N m of yaw is out of reach here
    r = m.allocate(cmd)
    assert np.allclose(r.wrench_achieved[:3], cmd[:3], atol=1e-9)  # thrust, roll, pitch kept
    assert 0.0 < r.wrench_achieved[3] < cmd[3]  # part of the yaw, in its direction
    assert r.saturation.tolist() == [0, 0, 0, 1]
    assert 0.0 < r.yaw_fraction < 1.0 and r.attitude_fraction == 1.0
    assert np.all(r.thrust_n >= 0.0) and np.all(r.thrust_n <= T_MAX_N)
    assert np.isclose(r.thrust_n, 0.0).any() or np.isclose(r.thrust_n, T_MAX_N).any()


def test_when_roll_and_pitch_do_not_fit_at_the_thrust_the_thrust_moves_not_the_attitude():
    m = Mixer(F450)
    # Near full collective thrust a roll torque needs headroom the top rotors lack: the
    # collective is lowered just enough, roll is delivered in full, yaw is dropped.
    cmd = np.array([0.95 * 4 * T_MAX_N, 1.0, 0.0, 0.1])
    r = m.allocate(cmd)
    assert r.wrench_achieved[1] == pytest.approx(1.0, abs=1e-9)
    assert r.wrench_achieved[2] == pytest.approx(0.0, abs=1e-9)
    assert r.wrench_achieved[0] < cmd[0]
    assert r.saturation.tolist() == [1, 0, 0, 1]
    assert r.thrust_n.max() == pytest.approx(T_MAX_N)
    # The smallest shift: the most loaded rotor exactly at its limit.
    delta_roll = 1.0 / (4 * ARM_M)
    assert r.wrench_achieved[0] == pytest.approx(4 * (T_MAX_N - delta_roll), rel=1e-9)


def test_an_impossible_roll_is_scaled_keeping_its_direction():
    m = Mixer(F450)
    r = m.allocate([F450.weight_n, 10.0, 5.0, 0.0])  # 10 N m exceeds the ~2.7 N m available
    achieved = r.wrench_achieved
    assert 0.0 < r.attitude_fraction < 1.0
    assert achieved[2] / achieved[1] == pytest.approx(0.5, rel=1e-9)
    # All the authority there is: the extreme rotors at both limits (the collective goes
    # where that puts it, roll and pitch before thrust).
    assert r.thrust_n.min() == pytest.approx(0.0, abs=1e-9)
    assert r.thrust_n.max() == pytest.approx(T_MAX_N, rel=1e-9)
    assert r.saturation[1:].tolist() == [1, 1, 0]


@settings(max_examples=300, deadline=None)
@given(
    thrust=st.floats(0.0, 40.0),
    roll=st.floats(-3.0, 3.0),
    pitch=st.floats(-3.0, 3.0),
    yaw=st.floats(-0.5, 0.5),
)
# A command feasible within the rotor limits' slack: two rotors asked for -6e-10 N are
# clipped to 0, and the wrench reported (the one asked) is 1.1e-9 N off the thrusts'.
@example(thrust=0.0, roll=0.0, pitch=0.0, yaw=3.6625458622278626e-11)
def test_priorities_hold_for_any_command(thrust, roll, pitch, yaw):
    m = Mixer(F450)
    cmd = np.array([thrust, roll, pitch, yaw])
    r = m.allocate(cmd)
    assert np.all(r.thrust_n >= -1e-12) and np.all(r.thrust_n <= T_MAX_N + 1e-12)
    # The wrench reported is the thrusts' to within the clipping inside the feasibility
    # slack: at most the slack on each of the four rotors (thrust column 1 N per N).
    assert np.allclose(m.wrench(r.thrust_n), r.wrench_achieved, atol=4 * _FEASIBILITY_SLACK_N + 1e-12)
    # Yaw never reverses and is never larger than asked.
    assert r.wrench_achieved[3] * yaw >= -1e-12 and abs(r.wrench_achieved[3]) <= abs(yaw) + 1e-9
    # Whenever thrust, roll and pitch are feasible without yaw, they are met exactly.
    without_yaw = m.allocation @ np.array([thrust, roll, pitch, 0.0])
    if np.all(without_yaw >= 0.0) and np.all(without_yaw <= T_MAX_N):
        assert np.allclose(r.wrench_achieved[:3], cmd[:3], atol=1e-8)
    # The flags say in which direction each axis fell short.
    short = cmd - r.wrench_achieved
    for axis in range(4):
        if abs(short[axis]) > 1e-6 * (1 + abs(cmd[axis])):
            assert r.saturation[axis] == np.sign(short[axis])
        elif abs(short[axis]) < 1e-10:
            assert r.saturation[axis] == 0


def test_the_airframe_from_the_model_matches_its_geometry(model_airframe):
    params, airframe = model_airframe
    assert np.array_equal(airframe.rotor_pos_body_m, params.rotor_pos_body_m)
    assert np.array_equal(airframe.rotor_spin, params.rotor_spin)
    assert airframe.torque_per_thrust_m == params.torque_per_thrust_m
    B = effectiveness_matrix(airframe)
    # Torques about the centre of mass: the CoM's small z offset does not enter r x z.
    assert np.allclose(B[1], params.rotor_pos_body_m[:, 1]) and np.allclose(B[2], -params.rotor_pos_body_m[:, 0])


@pytest.mark.parametrize(
    "change, field",
    [
        ({"mass_kg": 0.0}, "mass_kg"),
        ({"rotor_spin": np.array([1.0, 1.0, -1.0, 0.0])}, "rotor_spin"),
        ({"thrust_max_n": np.zeros(4)}, "thrust_max_n"),
        ({"inertia_body_kg_m2": -np.eye(3)}, "inertia_body_kg_m2"),
        ({"rotor_pos_body_m": np.zeros((3, 3))}, "rotor_pos_body_m"),
        ({"thrust_min_n": np.zeros(3)}, "thrust_min_n"),
    ],
)
def test_invalid_airframes_name_the_field(change, field):
    fields = {name: getattr(F450, name) for name in F450.__dataclass_fields__}
    fields.update(change)
    with pytest.raises(ParameterError) as err:
        Airframe(**fields)
    assert err.value.field == field


def test_a_geometry_without_yaw_authority_is_refused():
    fields = {name: getattr(F450, name) for name in F450.__dataclass_fields__}
    fields["rotor_spin"] = np.ones(4)  # all rotors one way: yaw and collective coupled
    with pytest.raises(ValueError, match="independently"):
        Mixer(Airframe(**fields))
