"""The integral-separation PID element: each behaviour on its own, then in closed loop."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controllers.errors import ParameterError
from controllers.pid import PID, PIDAxes, PIDGains

DT = 0.01  # s


# -- integral separation ------------------------------------------------------------------


def test_the_integrator_holds_while_the_error_exceeds_epsilon_and_moves_within_it():
    pid = PID(PIDGains(ki=2.0, epsilon=0.5))
    for _ in range(100):
        pid.update(1.0, 0.0, DT)  # |e| = 1 > 0.5: frozen
    assert pid.state.integral == 0.0 and not pid.state.integrating
    for _ in range(100):
        pid.update(0.4, 0.0, DT)  # |e| = 0.4 <= 0.5: I += ki e dt
    assert pid.state.integral == pytest.approx(100 * 2.0 * 0.4 * DT, rel=1e-12)
    held = pid.state.integral
    for _ in range(50):
        pid.update(-3.0, 0.0, DT)  # a large error again: frozen at its value, not reset
    assert pid.state.integral == held


@pytest.mark.parametrize("form", ["conditional", "beta"])
def test_the_beta_form_drops_the_integral_term_outside_epsilon(form):
    """u = Kp e + beta Ki int(e) (Zhou et al., section 7): beta = 0 outside epsilon in the
    beta form, 1 always in the conditional form (the frozen integral stays in)."""
    kp, ki, eps = 1.0, 2.0, 0.5
    pid = PID(PIDGains(kp=kp, ki=ki, epsilon=eps, separation=form))
    for _ in range(100):
        pid.update(0.4, 0.0, DT)  # inside: I = 100 ki e dt = 0.8
    integral = 100 * ki * 0.4 * DT
    assert pid.state.integral == pytest.approx(integral, rel=1e-12)
    u_out = pid.update(1.0, 0.0, DT)  # the error leaves the band
    beta = 0.0 if form == "beta" else 1.0
    assert u_out == pytest.approx(kp * 1.0 + beta * integral, rel=1e-12)
    assert pid.state.integral == pytest.approx(integral, rel=1e-12)  # frozen either way, not reset
    u_in = pid.update(0.4, 0.0, DT)  # back inside: the integral term returns, one step more
    assert u_in == pytest.approx(kp * 0.4 + integral + ki * 0.4 * DT, rel=1e-12)


def test_the_threshold_itself_integrates_and_none_integrates_always():
    at_threshold = PID(PIDGains(ki=1.0, epsilon=0.5))
    at_threshold.update(0.5, 0.0, DT)
    assert at_threshold.state.integral == pytest.approx(0.5 * DT)
    always = PID(PIDGains(ki=1.0, epsilon=None))
    always.update(100.0, 0.0, DT)
    assert always.state.integral == pytest.approx(100.0 * DT)


@settings(max_examples=200, deadline=None)
@given(
    errors=st.lists(st.floats(-5.0, 5.0, allow_nan=False), min_size=1, max_size=40),
    epsilon=st.floats(0.05, 3.0),
    ki=st.floats(0.0, 10.0),
)
def test_each_step_integrates_exactly_the_errors_within_epsilon(errors, epsilon, ki):
    pid = PID(PIDGains(kp=1.0, ki=ki, epsilon=epsilon))
    expected = 0.0
    for e in errors:
        pid.update(e, 0.0, DT)
        if abs(e) <= epsilon:
            expected += ki * e * DT
    assert pid.state.integral == pytest.approx(expected, abs=1e-12)


# -- anti-windup -----------------------------------------------------------------------


def test_no_windup_against_the_output_limit():
    pid = PID(PIDGains(kp=1.0, ki=1.0, output_limit=1.0))
    for _ in range(1000):  # 10 s of an error the output cannot follow
        u = pid.update(2.0, 0.0, DT)
    assert u == 1.0 and pid.state.output_saturation == 1
    assert pid.state.integral == 0.0
    # The error reverses: the output follows at once (kp e), it does not first unwind
    # the 20 units a plain integrator would have stored.
    assert pid.update(-0.5, 0.0, DT) == pytest.approx(-0.5 - 0.5 * DT)


def test_a_saturated_actuator_freezes_integration_in_its_direction_only():
    pid = PID(PIDGains(ki=1.0))
    pid.update(1.0, 0.0, DT, saturation=+1)
    assert pid.state.integral == 0.0  # would push further into the upper limit
    pid.update(-1.0, 0.0, DT, saturation=+1)
    assert pid.state.integral == pytest.approx(-DT)  # away from the limit: allowed
    pid.update(-1.0, 0.0, DT, saturation=-1)
    assert pid.state.integral == pytest.approx(-DT)
    pid.update(1.0, 0.0, DT, saturation=-1)
    assert pid.state.integral == pytest.approx(0.0, abs=1e-15)


def test_the_integrator_clamp():
    pid = PID(PIDGains(ki=10.0, integrator_limit=0.3))
    for _ in range(100):
        pid.update(1.0, 0.0, DT)
    assert pid.state.integral == 0.3
    for _ in range(200):
        pid.update(-1.0, 0.0, DT)
    assert pid.state.integral == -0.3


def _first_order_with_saturating_actuator(gains: PIDGains, duration_s: float = 20.0):
    """x' = -x + u_act, u_act = clip(u, -1.2, 1.2), setpoint 1: the actuator saturates."""
    pid = PID(gains)
    x, xs, sat = 0.0, [], 0
    a = math.exp(-DT)
    for _ in range(int(duration_s / DT)):
        u = pid.update(1.0, x, DT, saturation=sat)
        u_act = min(max(u, -1.2), 1.2)
        sat = 1 if u > 1.2 else (-1 if u < -1.2 else 0)
        x = a * x + (1.0 - a) * u_act  # exact zero-order-hold discretisation
        xs.append(x)
    return np.array(xs)


def test_saturation_flags_remove_the_windup_overshoot_of_a_saturating_loop():
    gains = PIDGains(kp=4.0, ki=8.0)
    with_flags = _first_order_with_saturating_actuator(gains)
    # The same loop, the actuator's saturation not reported: the integrator winds up.
    pid, x, xs = PID(gains), 0.0, []
    a = math.exp(-DT)
    for _ in range(len(with_flags)):
        u = min(max(pid.update(1.0, x, DT), -1.2), 1.2)
        x = a * x + (1.0 - a) * u
        xs.append(x)
    naive = np.array(xs)
    assert naive.max() > 1.15  # windup: 19 % overshoot (the plant cannot exceed 1.2)
    assert with_flags.max() < 1.01
    assert with_flags[-1] == pytest.approx(1.0, abs=1e-6)


# -- derivative --------------------------------------------------------------------------


def test_no_derivative_kick_on_a_setpoint_step():
    pid = PID(PIDGains(kd=1.0, d_cutoff_hz=20.0))
    outputs = [pid.update(0.0 if k < 10 else 10.0, 0.5, DT) for k in range(20)]
    assert outputs == [0.0] * 20  # the derivative acts on the (constant) measurement


def test_the_derivative_acts_on_the_measurement_with_a_first_order_filter():
    fc = 5.0  # Hz
    pid = PID(PIDGains(kd=1.0, d_cutoff_hz=fc))
    pid.update(0.0, 0.0, DT)
    slope = 2.0  # the measurement ramps at 2 units/s from t = 0
    outputs = [pid.update(0.0, slope * (k + 1) * DT, DT) for k in range(100)]
    t = DT * np.arange(1, 101)
    # Exact discretisation: the filter's step response 1 - exp(-2 pi fc t), sign -kd.
    expected = -slope * (1.0 - np.exp(-2.0 * math.pi * fc * t))
    assert np.allclose(outputs, expected, atol=1e-12)


def test_a_measured_rate_replaces_differencing():
    pid = PID(PIDGains(kd=0.5))
    assert pid.update(0.0, 123.0, DT, measurement_rate=2.0) == pytest.approx(-1.0)


def test_the_first_update_has_no_derivative_from_an_unknown_past():
    pid = PID(PIDGains(kd=1.0))
    assert pid.update(0.0, 5.0, DT) == 0.0


# -- output, feed-forward, reset, dt ---------------------------------------------------


def test_output_limit_applies_to_feedforward_too():
    pid = PID(PIDGains(kp=1.0, output_limit=2.0))
    assert pid.update(1.0, 0.0, DT, feedforward=0.5) == 1.5
    assert pid.update(1.0, 0.0, DT, feedforward=5.0) == 2.0
    assert pid.update(-1.0, 0.0, DT, feedforward=-5.0) == -2.0


def test_reset_forgets_and_can_preload_within_the_clamp():
    pid = PID(PIDGains(ki=1.0, kd=1.0, integrator_limit=0.5))
    for k in range(10):
        pid.update(0.3, 0.1 * k, DT)
    pid.reset()
    assert pid.state.integral == 0.0 and pid.state.prev_measurement is None
    pid.reset(integral=2.0)
    assert pid.state.integral == 0.5


@pytest.mark.parametrize("dt", [0.0, -0.01, math.inf, math.nan])
def test_dt_must_be_positive_and_finite(dt):
    with pytest.raises(ValueError, match="dt"):
        PID(PIDGains(kp=1.0)).update(1.0, 0.0, dt)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"kp": -1.0}, "kp"),
        ({"ki": math.inf}, "ki"),
        ({"kd": math.nan}, "kd"),
        ({"epsilon": 0.0}, "epsilon"),
        ({"output_limit": -2.0}, "output_limit"),
        ({"integrator_limit": 0.0}, "integrator_limit"),
        ({"d_cutoff_hz": 0.0}, "d_cutoff_hz"),
        ({"kp": "1.0"}, "kp"),
        ({"kp": True}, "kp"),
        ({"separation": "paper"}, "separation"),
    ],
)
def test_invalid_gains_name_their_field(kwargs, field):
    with pytest.raises(ParameterError) as err:
        PIDGains(**kwargs)
    assert err.value.field == field and f"PIDGains.{field}" in str(err.value)


def test_without_separation_only_drops_epsilon():
    g = PIDGains(kp=1.0, ki=2.0, kd=3.0, epsilon=0.1, integrator_limit=4.0, output_limit=5.0, d_cutoff_hz=6.0)
    assert g.without_separation() == PIDGains(1.0, 2.0, 3.0, None, 4.0, 5.0, 6.0)


# -- closed loop: a constant disturbance ----------------------------------------------------


def _double_integrator_with_disturbance(gains: PIDGains, disturbance: float, duration_s: float):
    """A unit mass x'' = u + d under PID position control, exact ZOH steps of DT."""
    pid = PID(gains)
    x, v, xs = 0.0, 0.0, []
    for _ in range(int(duration_s / DT)):
        u = pid.update(1.0, x, DT, measurement_rate=v)
        a = u + disturbance
        x += v * DT + 0.5 * a * DT * DT
        v += a * DT
        xs.append(x)
    return np.array(xs)


def test_a_constant_disturbance_is_rejected_to_zero_steady_state_error():
    d = -2.0  # m/s^2, a constant force per unit mass (a wind, a wrong hover thrust)
    kp, kd = 4.0, 3.0
    # Without the integrator the error settles at the closed-form value d / kp ...
    pd = _double_integrator_with_disturbance(PIDGains(kp=kp, kd=kd), d, 30.0)
    assert 1.0 - pd[-1] == pytest.approx(-d / kp, rel=1e-6)
    # ... with it, to zero. With integral separation the integrator starts once P and D
    # alone have brought |e| within epsilon (here d / kp = 0.5 <= 0.6), and then removes
    # the rest.
    plain = _double_integrator_with_disturbance(PIDGains(kp=kp, ki=2.0, kd=kd), d, 30.0)
    assert abs(1.0 - plain[-1]) < 1e-5
    separated = _double_integrator_with_disturbance(PIDGains(kp=kp, ki=2.0, kd=kd, epsilon=0.6), d, 30.0)
    assert abs(1.0 - separated[-1]) < 1e-5


def test_a_disturbance_larger_than_the_separation_band_stalls_the_integrator():
    # The documented limitation of the paper's law: if P alone leaves an error above
    # epsilon (here d / kp = 0.5 > 0.3), the integrator never starts.
    stalled = _double_integrator_with_disturbance(PIDGains(kp=4.0, ki=2.0, kd=3.0, epsilon=0.3), -2.0, 30.0)
    assert 1.0 - stalled[-1] == pytest.approx(0.5, rel=1e-6)


# -- several axes --------------------------------------------------------------------------


def test_pid_axes_run_independent_elements():
    axes = PIDAxes((PIDGains(kp=1.0), PIDGains(kp=2.0), PIDGains(kp=3.0, ki=1.0)))
    u = axes.update([1.0, 1.0, 1.0], [0.0, 0.0, 0.0], DT, saturation=[0, 0, 1])
    assert np.allclose(u, [1.0, 2.0, 3.0])
    assert np.all(axes.integral == 0.0)  # the third axis is saturated upwards
    axes.update([1.0, 1.0, 1.0], [0.0, 0.0, 0.0], DT)
    assert axes.integral[2] == pytest.approx(DT)
    axes.reset()
    assert np.all(axes.integral == 0.0)
