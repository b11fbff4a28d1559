"""``python -m sim.batch``: Monte Carlo batches of short flights, in-process through ``main(argv)``.

The batches fly ``scenarios/short_hop.yaml`` (~17 s simulated, ~0.6 s of wall time a
flight) three times, on a process pool of two workers.
"""

from __future__ import annotations

import csv
import io
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sim.batch import (
    CSV_COLUMNS,
    GAIN_SCALE_RANGE,
    NOISE_SCALE_RANGE,
    WALL_CLOCK_COLUMNS,
    WIND_SPEED_RANGE_M_S,
    _Progress,
    draw_runs,
    main,
    scenario_wind,
    varied_scenario,
)
import sim.batch as batch_module
from sim.scenario import load_sim_scenario
from sim.plant.wind import horizontal_wind_enu

REPO = Path(__file__).resolve().parents[1]
SHORT_HOP = REPO / "scenarios" / "short_hop.yaml"
# A 40 m/s downburst 6 s after power-on slams the vehicle into the ground (as in test_sim_run).
DOWNBURST = SHORT_HOP.read_text() + "wind: {gusts: [{start_s: 6, duration_s: 3, speed_m_s: 0, up_m_s: -40}]}\n"
RUNS = 3
ALL = "wind,noise,gains"
# short_hop's path from its geometry: a 5 m climb at home (target a), the 20 m leg to b, the 5 m descent.
NOMINAL_PATH_M = 5.0 + 20.0 + 5.0


def read_csv(path: Path) -> list[dict[str, str]]:
    with open(path, newline="", encoding="utf-8") as f:
        reader = csv.DictReader(f)
        assert tuple(reader.fieldnames) == CSV_COLUMNS
        return list(reader)


def without_wall_clock(rows: list[dict[str, str]]) -> list[dict[str, str]]:
    return [{k: v for k, v in row.items() if k not in WALL_CLOCK_COLUMNS} for row in rows]


@pytest.fixture(scope="module")
def batch(tmp_path_factory):
    """(exit code, rows) of a 3-run batch varying everything, on 2 workers."""
    tmp = tmp_path_factory.mktemp("batch")
    out = tmp / "runs.csv"
    code = main([str(SHORT_HOP), "--runs", str(RUNS), "--jobs", "2", "--vary", ALL, "--seed", "7", "--out", str(out)])
    return code, read_csv(out)


def test_batch_flies_every_run_and_writes_one_row_each(batch):
    code, rows = batch
    assert code == 0
    assert [int(r["run"]) for r in rows] == list(range(RUNS))
    for r in rows:
        assert r["status"] == "completed", r["message"]
        assert (r["targets_reached"], r["targets_total"]) == ("2", "2")
        # Flown, measured for these three draws (master seed 7): 30.3-33.4 m. The take-off
        # goes straight up from the estimate at arming (issue 16) and the first leg then over
        # to target a above home: an L whose horizontal arm is the estimate's error at arming
        # (2.9 m in run 1: 33.4 m) where the straight climb from home was 30.3-31.3 m (up to
        # 4 % over the nominal path). Bounds: 3 % under it (the landing point is the
        # estimate's, a GPS metre or so off) to 10 % over it plus that arm at the acceptance
        # radius (5 m, the default receiver's 95 % horizontal error radius).
        takeoff_arm_m = load_sim_scenario(SHORT_HOP).mission.acceptance_radius_m
        assert 0.97 * NOMINAL_PATH_M <= float(r["flown_length_m"]) <= 1.10 * NOMINAL_PATH_M + takeoff_arm_m
        assert 10.0 < float(r["mission_time_s"]) < float(r["sim_time_s"])
        assert 0.0 < float(r["rms_cross_track_m"]) <= float(r["max_cross_track_m"]) < 10.0
        assert float(r["wall_time_s"]) > 0.0 and float(r["cpu_time_s"]) > 0.0


def test_varied_parameters_differ_between_runs_and_stay_in_their_ranges(batch):
    _, rows = batch
    for column in ("seed", "wind_speed_m_s", "wind_from_deg", "noise_imu", "noise_gps", "gain_rate", "gain_position"):
        assert len({r[column] for r in rows}) == RUNS, column
    for r in rows:
        assert WIND_SPEED_RANGE_M_S[0] <= float(r["wind_speed_m_s"]) <= WIND_SPEED_RANGE_M_S[1]
        assert 0.0 <= float(r["wind_from_deg"]) < 360.0
        for s in ("imu", "mag", "gps", "baro"):
            assert NOISE_SCALE_RANGE[0] <= float(r[f"noise_{s}"]) <= NOISE_SCALE_RANGE[1]
        for loop in ("position", "velocity", "attitude", "rate"):
            assert GAIN_SCALE_RANGE[0] <= float(r[f"gain_{loop}"]) <= GAIN_SCALE_RANGE[1]


def test_same_master_seed_gives_the_same_batch_on_any_number_of_workers(batch, tmp_path, capsys):
    _, rows = batch
    out = tmp_path / "again.csv"
    assert main([str(SHORT_HOP), "--runs", str(RUNS), "--jobs", "1", "--vary", ALL, "--seed", "7",
                 "--out", str(out)]) == 0
    assert without_wall_clock(read_csv(out)) == without_wall_clock(rows)
    table = capsys.readouterr().out
    for words in ("success rate", "3/3 (100.0 %)", "p5", "p50", "p95", "mission time", "max cross-track",
                  "RMS cross-track", "flights/min", "simulated s per wall s", "parallel efficiency"):
        assert words in table


def test_draws_come_from_the_master_seed_alone():
    sim = load_sim_scenario(SHORT_HOP)
    a = draw_runs(sim, 4, 11, ("wind",))
    assert draw_runs(sim, 4, 11, ("wind",)) == a
    assert draw_runs(sim, 4, 12, ("wind",)) != a
    # The wind a run flies does not depend on what else is varied; the first runs of a
    # longer batch are those of a shorter one.
    b = draw_runs(sim, 6, 11, ("wind", "noise", "gains"))
    assert [(s.seed, s.wind_speed_m_s, s.wind_from_deg) for s in a] == \
        [(s.seed, s.wind_speed_m_s, s.wind_from_deg) for s in b[:4]]
    # Not varied: the scenario's wind (still air here) and factors of 1.
    for s in draw_runs(sim, 3, 11, ("seed",)):
        assert (s.wind_speed_m_s, s.noise_scale, s.gain_scale) == (0.0, (1.0,) * 4, (1.0,) * 4)
    assert len({s.seed for s in draw_runs(sim, 200, 0, ())}) == 200


def test_a_run_flies_the_scenario_with_its_draws_applied():
    sim = load_sim_scenario(SHORT_HOP)
    spec = draw_runs(sim, 1, 3, ("wind", "noise", "gains"))[0]
    run = varied_scenario(sim, spec)
    assert run.seed == spec.seed
    np.testing.assert_allclose(run.wind.mean_enu_m_s, horizontal_wind_enu(spec.wind_speed_m_s, spec.wind_from_deg))
    assert scenario_wind(run) == pytest.approx((spec.wind_speed_m_s, spec.wind_from_deg))
    k_imu, k_mag, k_gps, k_baro = spec.noise_scale
    assert run.sensors.imu.gyro_noise_density_mdps_rthz == pytest.approx(sim.sensors.imu.gyro_noise_density_mdps_rthz * k_imu)
    assert run.sensors.mag.noise_mgauss == pytest.approx(sim.sensors.mag.noise_mgauss * k_mag)
    assert run.sensors.gps.pos_white_std_h_m == pytest.approx(sim.sensors.gps.pos_white_std_h_m * k_gps)
    assert run.sensors.baro.noise_rms_mbar == pytest.approx(sim.sensors.baro.noise_rms_mbar * k_baro)
    # Rates, latency and correlation time are not noise.
    assert run.sensors.imu.rate_hz == sim.sensors.imu.rate_hz
    assert run.sensors.gps.latency_s == sim.sensors.gps.latency_s
    k_pos, k_vel, k_att, k_rate = spec.gain_scale
    assert run.gains.position.xy.kp == pytest.approx(sim.gains.position.xy.kp * k_pos)
    assert run.gains.velocity.xy.kd == pytest.approx(sim.gains.velocity.xy.kd * k_vel)
    assert run.gains.attitude.yaw.ki == pytest.approx(sim.gains.attitude.yaw.ki * k_att)
    assert run.gains.rate.roll_pitch.kd == pytest.approx(sim.gains.rate.roll_pitch.kd * k_rate)
    assert run.gains.rate.roll_pitch.output_limit == sim.gains.rate.roll_pitch.output_limit
    assert run.gains.rates == sim.gains.rates


def test_a_run_that_varies_nothing_flies_the_scenario_as_written():
    sim = load_sim_scenario(REPO / "scenarios" / "kaifeng_windy.yaml")
    spec = draw_runs(sim, 1, 0, ("seed",))[0]
    run = varied_scenario(sim, spec)
    assert run.wind is sim.wind and run.sensors == sim.sensors and run.gains == sim.gains
    assert run.seed == spec.seed != sim.seed


def test_a_failed_run_gives_exit_code_1_and_its_status(tmp_path, capsys):
    path = tmp_path / "downburst.yaml"
    path.write_text(DOWNBURST)
    out = tmp_path / "runs.csv"
    assert main([str(path), "--runs", "1", "--jobs", "1", "--out", str(out)]) == 1
    (row,) = read_csv(out)
    assert row["status"] == "crashed" and row["message"]
    assert math.isfinite(float(row["mission_time_s"]))
    err = capsys.readouterr().err
    assert "1 of 1 runs failed" in err and "crashed" in err


@pytest.mark.parametrize(
    "argv, expected",
    [
        (["--runs", "0"], "--runs: expected an integer in [1, 1000000]"),
        (["--runs", "two"], "--runs: expected an integer"),
        (["--runs", "2", "--jobs", "0"], "--jobs: expected an integer in [1, 1024]"),
        (["--runs", "2", "--vary", "wind,mass"], "--vary: unknown 'mass'"),
        (["--runs", "2", "--seed", "-1"], "--seed: expected an integer"),
        ([], "the following arguments are required: --runs"),
    ],
)
def test_usage_errors_exit_2_in_one_line(capsys, argv, expected):
    with pytest.raises(SystemExit) as info:
        main([str(SHORT_HOP), *argv])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and expected in err and err.startswith("python -m sim.batch: error: ")


def test_bad_scenario_or_output_exits_2_before_flying(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text(SHORT_HOP.read_text().replace("dwell_s: 0.5", "dwell_s: -1"))
    cases = [
        ([str(bad), "--runs", "2"], f"{bad}: mission.dwell_s: expected a number >= 0, got -1"),
        ([str(tmp_path / "missing.yaml"), "--runs", "2"], "missing.yaml: file not found"),
        ([str(SHORT_HOP), "--runs", "2", "--out", str(tmp_path / "no" / "x.csv")], "does not exist"),
        ([str(SHORT_HOP), "--runs", "2", "--out", str(tmp_path)], "is a directory"),
        ([str(SHORT_HOP), "--runs", "2", "--out", "/proc/runs.csv"], "--out /proc/runs.csv: cannot write ("),
    ]
    for argv, expected in cases:
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and expected in err, err
    assert list(tmp_path.iterdir()) == [bad]  # nothing written


def test_python_m_sim_batch_bad_input_is_one_line_without_traceback(tmp_path):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]))
    p = subprocess.run([sys.executable, "-m", "sim.batch", str(tmp_path / "missing.yaml"), "--runs", "2"],
                       cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and p.stdout == ""
    assert p.stderr == f"python -m sim.batch: error: {tmp_path / 'missing.yaml'}: file not found\n"


def test_a_closed_stdout_ends_quietly_with_the_sigpipe_status_and_the_csv_written(tmp_path):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]))
    read, write = os.pipe()
    os.close(read)  # the reader has gone before anything is written (as with "| true")
    try:
        p = subprocess.run([sys.executable, "-m", "sim.batch", str(SHORT_HOP), "--runs", "1", "--jobs", "1",
                            "--out", "runs.csv"], cwd=tmp_path, env=env, stdout=write, stderr=subprocess.PIPE,
                           text=True, timeout=300)
    finally:
        os.close(write)
    assert p.returncode == 141  # 128 + SIGPIPE
    assert "Traceback" not in p.stderr and "Error" not in p.stderr  # (a first run's compile line may be there)
    assert [r["status"] for r in read_csv(tmp_path / "runs.csv")] == ["completed"]


def test_progress_bar_counts_finished_flights():
    stream = io.StringIO()
    bar = _Progress(stream)
    bar(1, 4)
    bar(4, 4)  # the last one is always drawn
    text = stream.getvalue()
    assert "1/4 flights" in text and "4/4 flights" in text and "#" * 30 in text and "\n" not in text
    bar.clear()
    assert stream.getvalue().endswith("\r")


# -- the optional Dask engine (the dask extra) -----------------------------------------------------


@pytest.fixture(scope="module")
def local_cluster():
    """A Dask LocalCluster of two single-threaded worker processes on the loopback interface."""
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        yield cluster


def test_dask_engine_flies_the_same_batch_as_the_pool(batch, local_cluster, tmp_path, capsys):
    _, rows = batch
    out = tmp_path / "dask.csv"
    assert main([str(SHORT_HOP), "--runs", str(RUNS), "--vary", ALL, "--seed", "7", "--out", str(out),
                 "--engine", "dask", "--scheduler", local_cluster.scheduler_address]) == 0
    assert without_wall_clock(read_csv(out)) == without_wall_clock(rows)
    assert f"{RUNS} runs on 2 workers" in capsys.readouterr().out


def test_dask_engine_bad_scheduler_exits_2_in_one_line(tmp_path, capsys, monkeypatch):
    pytest.importorskip("distributed")
    monkeypatch.setattr(batch_module, "DASK_CONNECT_TIMEOUT_S", 0.5)
    for argv, expected in (
        (["--engine", "dask", "--scheduler", "tcp://127.0.0.1:9"], "--scheduler tcp://127.0.0.1:9: cannot connect"),
        (["--scheduler", "tcp://127.0.0.1:9"], "--scheduler needs --engine dask"),
    ):
        assert main([str(SHORT_HOP), "--runs", "2", "--out", str(tmp_path / "x.csv"), *argv]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and expected in err, err
    assert not (tmp_path / "x.csv").exists()

