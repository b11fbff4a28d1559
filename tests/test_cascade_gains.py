"""Gains of the cascade: the shipped defaults, overrides, and one clear error per bad input."""

import math
from pathlib import Path

import pytest

from controllers.gains import DEFAULT_GAINS_PATH, GainsError, LoopRates, load_gains, read_gains_file
from controllers.pid import PIDGains


def write(tmp_path: Path, text: str, name: str = "g.yaml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_the_defaults_load_and_meet_the_required_loop_rates():
    g = load_gains()
    assert g.rates.rate_hz >= 250.0 and g.rates.attitude_hz >= 100.0 and g.rates.position_hz >= 25.0
    # Integral separation is on in every loop that integrates (the paper's law).
    for block in (g.position.xy, g.position.z, g.velocity.xy, g.velocity.z, g.attitude.roll_pitch,
                  g.attitude.yaw, g.rate.roll_pitch, g.rate.yaw):
        assert isinstance(block, PIDGains)
        assert block.ki > 0.0 and block.epsilon is not None
    assert g.limits.max_tilt_rad == pytest.approx(math.radians(g.limits.max_tilt_deg))


def test_the_default_file_sets_every_key_explicitly():
    doc = read_gains_file(DEFAULT_GAINS_PATH)
    assert set(doc) == {"rates", "position", "velocity", "attitude", "rate", "limits"}
    for loop in ("position", "velocity", "attitude", "rate"):
        for block in doc[loop].values():
            assert {"kp", "ki", "kd", "epsilon", "integrator_limit", "output_limit"} <= set(block)


def test_a_scenario_mapping_overrides_single_keys():
    base = load_gains()
    g = load_gains(overrides={"position": {"xy": {"kp": 0.7}}, "rates": {"position_hz": 25}})
    assert g.position.xy.kp == 0.7 and g.rates.position_hz == 25.0
    assert g.position.xy.ki == base.position.xy.ki  # the rest of the block is kept
    assert g.velocity == base.velocity


def test_a_file_overrides_and_a_mapping_overrides_the_file(tmp_path):
    path = write(tmp_path, "velocity:\n  z: {kp: 2.5, epsilon: null}\n")
    g = load_gains(path)
    assert g.velocity.z.kp == 2.5 and g.velocity.z.epsilon is None
    g = load_gains(path, overrides={"velocity": {"z": {"kp": 3.0}}})
    assert g.velocity.z.kp == 3.0 and g.velocity.z.epsilon is None


def test_the_separation_form_is_a_per_block_key_conditional_by_default():
    g = load_gains(overrides={"velocity": {"z": {"separation": "beta"}}})
    assert g.velocity.z.separation == "beta" and g.velocity.xy.separation == "conditional"
    assert load_gains().rate.roll_pitch.separation == "conditional"


def test_without_integral_separation_clears_every_epsilon_and_nothing_else():
    g = load_gains()
    off = g.without_integral_separation()
    assert off.position.xy.epsilon is None and off.rate.yaw.epsilon is None
    assert off.position.xy.kp == g.position.xy.kp and off.limits == g.limits


@pytest.mark.parametrize(
    "overrides, key, problem",
    [
        ({"velocity": {"xy": {"kpp": 1.0}}}, "velocity.xy.kpp", "unknown key"),
        ({"positon": {}}, "positon", "unknown key"),
        ({"velocity": {"xy": {"kp": "fast"}}}, "velocity.xy.kp", "expected a number"),
        ({"velocity": {"xy": {"kp": True}}}, "velocity.xy.kp", "expected a number"),
        ({"velocity": {"xy": {"kp": None}}}, "velocity.xy.kp", "expected a number"),
        ({"velocity": {"xy": {"kp": float("nan")}}}, "velocity.xy.kp", "NaN"),
        ({"velocity": {"xy": 3}}, "velocity.xy", "expected a mapping"),
        ({"velocity": {"xy": {"kp": -1}}}, "velocity.xy.kp", ">= 0"),
        ({"attitude": {"yaw": {"epsilon": 0}}}, "attitude.yaw.epsilon", "> 0"),
        ({"rates": {"rate_hz": 100}}, "rates.rate_hz", ">= 250"),
        ({"rates": {"position_hz": 300}}, "rates.position_hz", "must not exceed"),
        ({"limits": {"max_tilt_deg": 95}}, "limits.max_tilt_deg", "(0, 80]"),
        ({"limits": {"yaw_weight": 0}}, "limits.yaw_weight", "(0, 1]"),
        ({"limits": {"yaw_rate_auto_max_deg_s": -5}}, "limits.yaw_rate_auto_max_deg_s", "> 0"),
        ({"rate": {"yaw": {"separation": 1}}}, "rate.yaw.separation", "expected a string"),
        ({"rate": {"yaw": {"separation": "paper"}}}, "rate.yaw.separation", "conditional, beta"),
    ],
)
def test_bad_overrides_name_the_source_and_the_key(overrides, key, problem):
    with pytest.raises(GainsError) as err:
        load_gains(overrides=overrides, overrides_source="scenario.yaml")
    message = str(err.value)
    assert message.startswith(f"scenario.yaml: {key}: ")
    assert problem in message
    assert "\n" not in message
    assert err.value.key == key


def test_a_bad_key_in_a_file_names_the_file(tmp_path):
    path = write(tmp_path, "rate:\n  roll_pitch: {kp: 20, kdd: 1}\n")
    with pytest.raises(GainsError, match=rf"^{path}: rate.roll_pitch.kdd: unknown key"):
        load_gains(path)


def test_a_value_made_invalid_by_a_layer_is_blamed_on_that_layer(tmp_path):
    path = write(tmp_path, "rates: {attitude_hz: 120}\n")
    # position_hz 150 is fine on its own; with the file's attitude_hz it is not, and the
    # key that breaks it is reported with the source that set it.
    with pytest.raises(GainsError, match=r"^scenario: rates.position_hz: must not exceed attitude_hz"):
        load_gains(path, overrides={"rates": {"position_hz": 150}}, overrides_source="scenario")


@pytest.mark.parametrize(
    "text, problem",
    [
        ("rate: [1, 2\n", "malformed YAML"),
        ("rate: {kp: 1}\nrate: {kp: 2}\n", "duplicate key"),
        ("- 1\n- 2\n", "expected a mapping"),
        ("rate: !!python/object/apply:os.system ['true']\n", "malformed YAML"),
    ],
)
def test_malformed_files_are_one_line_errors(tmp_path, text, problem):
    path = write(tmp_path, text)
    with pytest.raises(GainsError) as err:
        load_gains(path)
    assert str(err.value).startswith(str(path)) and problem in str(err.value) and "\n" not in str(err.value)


def test_a_missing_file(tmp_path):
    with pytest.raises(GainsError, match="file not found"):
        load_gains(tmp_path / "nope.yaml")


def test_loop_rates_validate_themselves():
    assert LoopRates(500, 250, 50).rate_hz == 500
    with pytest.raises(ValueError, match="attitude_hz"):
        LoopRates(250, 99, 50)


def test_the_default_rate_and_attitude_loops_have_the_documented_margins():
    """The rationale of gains.yaml, checked: the roll rate loop on the linearised plant
    (rate = alpha / s behind the 50 ms motor lag of models/quad.xml and ~6 ms of sampling
    delay at 250 Hz), then the attitude loop around the closed rate loop."""
    ct = pytest.importorskip("control")
    g = load_gains()
    s = ct.tf("s")
    tau_motor_s = 0.05  # models/quad.xml, dynprm of the rotors
    delay = ct.tf(*ct.pade(1.5 / g.rates.rate_hz, 3))
    plant = delay / (s * (tau_motor_s * s + 1))
    r = g.rate.roll_pitch
    pi_part = r.kp + r.ki / s
    d_part = r.kd * s / (s / (2 * math.pi * r.d_cutoff_hz) + 1)  # on the measurement
    # returnall: the PI on an integrating plant makes the loop conditionally stable, and
    # the first margin returned is then the low-frequency one (field notes).
    _, pm, _, _, wc, _ = ct.stability_margins((pi_part + d_part) * plant, returnall=True)
    assert min(pm) > 50.0 and 10.0 < max(wc) < 25.0  # 55 deg at 16 rad/s
    closed_rate = ct.feedback(pi_part * plant, 1 + d_part / pi_part)
    _, pm, _, _, wc, _ = ct.stability_margins(g.attitude.roll_pitch.kp / s * closed_rate, returnall=True)
    assert min(pm) > 50.0 and 5.0 < max(wc) < 12.0  # 59 deg at 7.6 rad/s
