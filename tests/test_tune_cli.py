"""``python -m sim.tune``: in-process and as a module; bad input is one line and exit code 2."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from controllers.gains import load_gains
from sim.tune import main

REPO = Path(__file__).resolve().parents[1]
REQUIRED = ("crossover_rad_s", "phase_margin_deg", "gain_margin_db", "overshoot_pct_linear",
            "overshoot_pct_sim", "settling_s_linear", "settling_s_sim")
TARGETS = "targets:\n  - {name: a, x: 0, y: 0}\n  - {name: b, x: 30, y: 40}\n"


def run_main(capsys, *argv: str) -> tuple[int, str, str]:
    rc = main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


def test_json_has_every_required_field_for_the_loops_asked(capsys):
    rc, out, err = run_main(capsys, "--loop", "rate_yaw", "altitude", "--json")
    assert rc == 0, err
    doc = json.loads(out)
    assert list(doc["loops"]) == ["rate_yaw", "altitude"]
    for row in doc["loops"].values():
        for key in REQUIRED:
            assert isinstance(row[key], float), key
        assert abs(row["overshoot_pct_linear"] - row["overshoot_pct_sim"]) <= 5.0
    assert doc["physics_rate_hz"] == pytest.approx(500.0)


def test_the_table_names_every_loop(capsys):
    rc, out, _ = run_main(capsys, "--loop", "roll", "yaw")
    assert rc == 0
    lines = out.splitlines()
    assert lines[0].startswith("python -m sim.tune: gains controllers/gains.yaml")
    assert [line.split()[0] for line in lines[3:]] == ["roll", "yaw"]


def test_auto_writes_gains_that_load(capsys, tmp_path):
    path = tmp_path / "auto.yaml"
    rc, out, err = run_main(capsys, "--auto", "--loop", "pitch", "--write", str(path), "--json")
    assert rc == 0, err
    doc = json.loads(out)
    assert doc["loops"]["pitch"]["phase_margin_deg"] >= 50.0 - 0.05
    assert set(doc["auto"]["blocks"]) >= {"rate.roll_pitch", "attitude.roll_pitch", "position.z"}
    gains = load_gains(path)
    assert gains.attitude.roll_pitch.kp == doc["auto"]["blocks"]["attitude.roll_pitch"]["kp"]
    # The file is complete: every key, so it does not depend on the defaults it came from.
    text = path.read_text()
    for key in ("rates:", "position:", "velocity:", "attitude:", "rate:", "limits:", "d_cutoff_hz"):
        assert key in text


def test_a_scenario_sets_the_gains_and_the_physics_rate(capsys, tmp_path):
    scenario = tmp_path / "fast.yaml"
    scenario.write_text(TARGETS + "physics: {rate_hz: 1000}\ncontroller:\n  gains: {rate: {yaw: {kp: 6.0}}}\n")
    rc, out, err = run_main(capsys, str(scenario), "--loop", "rate_yaw", "--json")
    assert rc == 0, err
    doc = json.loads(out)
    assert doc["physics_rate_hz"] == pytest.approx(1000.0)
    row = doc["loops"]["rate_yaw"]
    # A lower kp than the defaults' 8: a lower crossover (defaults: 7.5 rad/s).
    assert row["crossover_rad_s"] < 7.0
    assert abs(row["overshoot_pct_linear"] - row["overshoot_pct_sim"]) <= 5.0


def test_gains_file_over_the_scenario(capsys, tmp_path):
    gains = tmp_path / "g.yaml"
    gains.write_text("rate:\n  yaw: {kp: 4.0}\n")
    rc, out, err = run_main(capsys, str(REPO / "scenarios" / "kaifeng.yaml"), "--gains", str(gains),
                            "--loop", "rate_yaw", "--json")
    assert rc == 0, err
    assert json.loads(out)["loops"]["rate_yaw"]["crossover_rad_s"] < 5.0


@pytest.mark.parametrize(
    ("files", "argv", "expected"),
    [
        ({"g.yaml": "rate:\n  yaw: {kpp: 1}\n"}, ["--gains", "{tmp}/g.yaml"], ["g.yaml", "rate.yaw.kpp"]),
        ({"g.yaml": "rate:\n  yaw: {kp: fast}\n"}, ["--gains", "{tmp}/g.yaml"], ["g.yaml", "rate.yaw.kp"]),
        ({}, ["--gains", "{tmp}/missing.yaml"], ["missing.yaml", "not found"]),
        ({"s.yaml": TARGETS + "physics: {rate_hz: fast}\n"}, ["{tmp}/s.yaml"], ["s.yaml", "physics.rate_hz"]),
        ({"s.yaml": TARGETS + "controller: {gains: {rates: {rate_hz: 300}}}\n"}, ["{tmp}/s.yaml"],
         ["s.yaml", "rates.rate_hz"]),
        ({"s.yaml": TARGETS + "controller: {rates: {attitude_hz: 200}}\n"}, ["{tmp}/s.yaml"],
         ["s.yaml", "controller.rates.attitude_hz", "not a multiple"]),
        ({}, ["--write", "{tmp}/no/such/dir/g.yaml"], ["--write", "does not exist"]),
        ({}, ["--write", "/proc/g.yaml"], ["--write /proc/g.yaml: cannot write"]),  # a directory that takes no files
        ({}, ["--out", "/proc/x.rrd"], ["--out /proc/x.rrd: cannot write"]),
        ({}, ["--out", "{tmp}/x.txt"], ["--out", ".rrd"]),
        ({}, ["--loop", "wobble"], ["--loop", "wobble"]),
    ],
)
def test_bad_input_is_one_line_naming_the_file_and_field(capsys, tmp_path, files, argv, expected):
    for name, text in files.items():
        (tmp_path / name).write_text(text)
    argv = [a.format(tmp=tmp_path) for a in argv]
    try:
        rc = main(argv)
    except SystemExit as exit_:  # argparse's usage errors
        rc = exit_.code
    out, err = capsys.readouterr()
    assert rc == 2
    assert out == ""
    assert len(err.strip().splitlines()) == 1, err
    assert "Traceback" not in err
    for word in expected:
        assert word in err, (word, err)


def test_python_dash_m_sim_tune(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.run([sys.executable, "-m", "sim.tune", "--loop", "vertical_velocity", "--json"],
                          cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    row = json.loads(proc.stdout)["loops"]["vertical_velocity"]
    assert row["phase_margin_deg"] >= 45.0
    bad = subprocess.run([sys.executable, "-m", "sim.tune", "--gains", "nope.yaml"],
                         cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "nope.yaml" in bad.stderr


def test_a_closed_stdout_ends_quietly_with_the_sigpipe_status(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    read, write = os.pipe()
    os.close(read)  # the reader has gone before anything is written (as with "| true")
    try:
        proc = subprocess.run([sys.executable, "-m", "sim.tune", "--loop", "vertical_velocity", "--write", "g.yaml"],
                              cwd=tmp_path, env=env, stdout=write, stderr=subprocess.PIPE, text=True, timeout=120)
    finally:
        os.close(write)
    assert proc.returncode == 141  # 128 + SIGPIPE
    assert "Traceback" not in proc.stderr and "Error" not in proc.stderr
    assert load_gains(tmp_path / "g.yaml") == load_gains()  # the file is written all the same


def test_an_unstable_loop_is_reported_and_exits_1(capsys, tmp_path):
    gains = tmp_path / "hot.yaml"
    gains.write_text("rate:\n  roll_pitch: {kp: 400}\n")  # 20x the defaults
    rc, out, _ = run_main(capsys, "--gains", str(gains), "--loop", "roll")
    assert rc == 1
    assert out.splitlines()[-1].startswith("roll") and out.rstrip().endswith("UNSTABLE")
