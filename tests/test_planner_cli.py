"""``python -m planner``: in-process through ``main(argv)`` and as a subprocess."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from planner.cli import main
from planner.geodesy import geodetic_to_ecef

REPO = Path(__file__).resolve().parents[1]
KAIFENG = str(REPO / "scenarios" / "kaifeng.yaml")
PAPER = str(REPO / "scenarios" / "paper_example.yaml")
# Subprocesses import this checkout's planner, not an installed one.
ENV = dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]))


def run_json(capsys, *argv) -> dict:
    assert main([*argv, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_table_lists_every_algorithm_with_excess_over_the_optimum(capsys):
    assert main([PAPER]) == 0
    out = capsys.readouterr().out
    rows = {line.split()[0]: line.split() for line in out.splitlines()[3:]}
    assert set(rows) == {"improved_prim", "prim", "exact", "best"}
    assert float(rows["improved_prim"][1]) == pytest.approx(234.67, abs=0.005)
    assert float(rows["improved_prim"][2]) == pytest.approx(0.0, abs=1e-9)
    assert float(rows["prim"][2]) > 0
    assert rows["improved_prim"][4] in ("V7-V10-V4-V6-V5-V1-V9-V2-V3-V8", "V8-V3-V2-V9-V1-V5-V6-V4-V10-V7")


def test_json_schema_for_a_geodetic_scenario(capsys):
    out = run_json(capsys, KAIFENG)
    assert out["targets"] == list("ABCDEFGHIJK")
    assert set(out["routes"]) == {"improved_prim", "prim", "exact", "best"}
    assert np.allclose(out["points_ecef_m"]["A"], geodetic_to_ecef(114.3194, 34.8249, 0.0), atol=1e-3)
    for route in out["routes"].values():
        assert sorted(route["order"]) == out["targets"]
        assert route["length_m"] > 0 and route["time_s"] >= 0
    # Lengths are ECEF distances along the order.
    ecef = {k: np.array(v) for k, v in out["points_ecef_m"].items()}
    order = out["routes"]["improved_prim"]["order"]
    length = sum(np.linalg.norm(ecef[a] - ecef[b]) for a, b in zip(order, order[1:]))
    assert out["routes"]["improved_prim"]["length_m"] == pytest.approx(length, abs=1e-6)
    assert out["routes"]["exact"]["length_m"] <= out["routes"]["improved_prim"]["length_m"]


def test_local_scenarios_have_no_ecef_points(capsys):
    assert "points_ecef_m" not in run_json(capsys, PAPER)


def test_paper_equation_1_lengthens_routes_by_about_1_25_percent(capsys):
    true = run_json(capsys, KAIFENG, "-a", "exact")["routes"]["exact"]
    printed = run_json(capsys, KAIFENG, "-a", "exact", "--geodesy", "paper-eq1")["routes"]["exact"]
    assert printed["length_m"] / true["length_m"] == pytest.approx(1.0125, abs=0.0015)


def test_endpoint_options(capsys):
    out = run_json(capsys, PAPER, "--endpoints", "fixed_start", "--start", "V5")
    assert all(r["order"][0] == "V5" for r in out["routes"].values())
    closed = run_json(capsys, PAPER, "--endpoints", "closed", "-a", "exact", "-a", "improved_prim")
    assert set(closed["routes"]) == {"exact", "improved_prim"}
    free = run_json(capsys, PAPER, "-a", "exact")["routes"]["exact"]
    assert closed["routes"]["exact"]["length_m"] > free["length_m"]


@pytest.mark.parametrize(
    "argv, message",
    [
        (["missing.yaml"], "missing.yaml: file not found"),
        ([PAPER, "--start", "V1"], "--start needs"),
        ([PAPER, "--endpoints", "closed", "--start", "V99"], "no target named"),
        ([PAPER, "--algorithm", "dijkstra"], "invalid choice"),
        ([], "required"),
    ],
)
def test_bad_usage_is_one_line_and_exit_2(capsys, argv, message):
    try:
        code = main(argv)
    except SystemExit as stop:  # argparse's usage errors exit from inside parse_args
        code = stop.code
    assert code == 2
    err = capsys.readouterr().err
    assert message in err
    assert err.count("\n") == 1


def test_python_dash_m_planner_runs(tmp_path):
    done = subprocess.run([sys.executable, "-m", "planner", KAIFENG], capture_output=True, text=True, cwd=tmp_path,
                          env=ENV)
    assert done.returncode == 0, done.stderr
    assert "improved_prim" in done.stdout and "exact" in done.stdout


def test_python_dash_m_planner_bad_input_has_no_traceback(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("targets:\n  - {name: a, lon: 200, lat: 0}\n  - {name: b, lon: 1, lat: 1}\n")
    done = subprocess.run([sys.executable, "-m", "planner", str(bad)], capture_output=True, text=True, env=ENV)
    assert done.returncode == 2
    assert done.stderr.strip() == f"python -m planner: error: {bad}: targets[0].lon: expected a number in [-180, 180], got 200"
    assert "Traceback" not in done.stderr


# A file with every flight section, all valid.
EVERY_SECTION = """
seed: 3
mission: {cruise_altitude_m: 10, speed_m_s: 4}
controller: {gains: {position: {xy: {kp: 1.1}}}, rates: {position_hz: 50}}
physics: {rate_hz: 500}
sensors: {imu: {rate_hz: 250}, gps: {outage: {start_s: 10, end_s: 12}}}
wind: {speed_m_s: 3, turbulence: {}, gusts: [{start_s: 5, duration_s: 2, speed_m_s: 2}]}
recording: {rate_hz: 25}
faults: [{type: motor_loss, start_s: 20, rotor: 1}]
targets:
  - {name: a, x: 0, y: 0}
  - {name: b, x: 30, y: 40}
"""
# Modules of the flight itself, which validating a scenario must not load.
FLIGHT_MODULES = ("mujoco", "rerun", "sim.flight", "sim.compiled", "sim.navigation", "sim.estimation", "sim.recorder",
                  "sim.plant.vehicle")


def test_the_planner_validates_every_section_without_mujoco_rerun_or_the_flight(tmp_path):
    path = tmp_path / "every.yaml"
    path.write_text(EVERY_SECTION)
    code = ("import sys; from planner.cli import main; code = main([sys.argv[1]]); "
            f"print([m for m in sys.modules if m.split('.')[0] in {FLIGHT_MODULES!r} or m.startswith({FLIGHT_MODULES!r})])")
    done = subprocess.run([sys.executable, "-c", code, str(path)], capture_output=True, text=True, cwd=REPO)
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines()[-1] == "[]"
    path.write_text(EVERY_SECTION.replace("rotor: 1", "rotor: one"))
    assert subprocess.run([sys.executable, "-c", code, str(path)], capture_output=True, text=True, cwd=REPO).stderr == (
        f"python -m planner: error: {path}: faults[0].rotor: expected an integer, got a string\n")


def test_a_closed_stdout_ends_quietly_with_the_sigpipe_status(tmp_path):
    read, write = os.pipe()
    os.close(read)  # the reader has gone before anything is written (as with "| true")
    try:
        done = subprocess.run([sys.executable, "-m", "planner", KAIFENG], stdout=write, stderr=subprocess.PIPE,
                              text=True, cwd=tmp_path, env=ENV, timeout=120)
    finally:
        os.close(write)
    assert (done.returncode, done.stderr) == (141, "")  # 128 + SIGPIPE, no traceback
    shell = subprocess.run(["bash", "-c", f"{sys.executable} -m planner {KAIFENG} | true; echo ${{PIPESTATUS[0]}}"],
                           capture_output=True, text=True, cwd=tmp_path, env=ENV, timeout=120)
    assert (shell.stdout, shell.stderr) == ("141\n", "")


# -- a closed standard error (planner.cli_support.survive_closed_stderr), every command line --

MISSION_42 = "mission: 42\ntargets:\n  - {name: a, x: 0, y: 0}\n  - {name: b, x: 30, y: 40}\n"
COMMAND_LINES = [["planner"], ["sim.run"], ["sim.tune"], ["sim.batch", "--runs", "2"], ["sim"]]
STDERR_GONE = ["reader gone", "closed (2>&-)"]
# Two waypoints 20 m apart and a DO_CHANGE_SPEED, which sim.run notes on stderr as skipped.
TWO_WAYPOINTS = ("QGC WPL 110\n"
                 "0\t1\t0\t16\t0\t0\t0\t0\t34.8249\t114.3194\t0\t1\n"
                 "1\t0\t3\t16\t0\t0\t0\t0\t34.8249\t114.3196\t5\t1\n"
                 "2\t0\t3\t178\t1\t5\t-1\t0\t0\t0\t0\t1\n"
                 "3\t0\t3\t16\t0\t0\t0\t0\t34.8251\t114.3196\t5\t1\n")
# A first flight in a fresh checkout compiles the flight loop (about 35 s alone, 100 s under load).
FLIGHT_TIMEOUT_S = 400


def _stderr_gone(how: str, argv: list[str], cwd: Path, stdout=subprocess.PIPE) -> subprocess.CompletedProcess:
    """``python -m ARGV`` whose stderr is a pipe with no reader left, or closed by the shell."""
    if how == "reader gone":
        read, write = os.pipe()
        os.close(read)
        try:
            return subprocess.run([sys.executable, "-m", *argv], stdout=stdout, stderr=write, text=True, cwd=cwd,
                                  env=ENV, timeout=FLIGHT_TIMEOUT_S)
        finally:
            os.close(write)
    return subprocess.run(["bash", "-c", '"$@" 2>&-', "bash", sys.executable, "-m", *argv], stdout=stdout, text=True,
                          cwd=cwd, env=ENV, timeout=FLIGHT_TIMEOUT_S)


@pytest.mark.parametrize("how", STDERR_GONE)
@pytest.mark.parametrize("argv", COMMAND_LINES, ids=lambda argv: argv[0])
def test_bad_input_with_stderr_gone_still_exits_2_and_prints_nothing(tmp_path, argv, how):
    bad = tmp_path / "bad.yaml"
    bad.write_text(MISSION_42)
    done = _stderr_gone(how, [argv[0], str(bad), *argv[1:]], tmp_path)
    # Before: exit 1 (the error's BrokenPipeError, then its traceback's), or, with the
    # descriptor closed, the error line on standard output (print(file=None)).
    assert (done.returncode, done.stdout) == (2, "")


@pytest.mark.parametrize("how", STDERR_GONE)
def test_the_planner_with_stderr_gone_prints_its_table_and_writes_its_export(tmp_path, how):
    mission = str(REPO / "tests" / "data" / "missions" / "ardupilot_DO_CHANGE_SPEED_mission.txt")  # notes on stderr
    argv = ["planner", mission, "-a", "improved_prim", "--export", "out.plan", "--json"]
    normal = subprocess.run([sys.executable, "-m", *argv], capture_output=True, text=True, cwd=tmp_path, env=ENV)
    assert normal.returncode == 0 and "note: " in normal.stderr and "out.plan" in normal.stderr
    expected = (tmp_path / "out.plan").read_text()
    (tmp_path / "out.plan").unlink()
    done = _stderr_gone(how, argv, tmp_path)
    assert done.returncode == 0
    assert _timeless(json.loads(done.stdout)) == _timeless(json.loads(normal.stdout))
    assert (tmp_path / "out.plan").read_text() == expected


def _timeless(out: dict) -> dict:
    for route in out["routes"].values():
        route.pop("time_s")
    return out


def test_the_planner_with_stdout_and_stderr_gone_ends_with_the_sigpipe_status(tmp_path):
    read, write = os.pipe()
    os.close(read)
    try:
        done = _stderr_gone("reader gone", ["planner", KAIFENG], tmp_path, stdout=write)
    finally:
        os.close(write)
    assert done.returncode == 141  # 128 + SIGPIPE: stdout's reader went first


@pytest.mark.parametrize("how", STDERR_GONE)
def test_a_flight_with_stderr_gone_completes_and_writes_its_files(tmp_path, how):
    (tmp_path / "two.waypoints").write_text(TWO_WAYPOINTS)
    done = _stderr_gone(how, ["sim.run", "two.waypoints", "--out", "two.rrd", "--summary", "two.json"], tmp_path)
    assert done.returncode == 0
    summary = json.loads((tmp_path / "two.json").read_text())
    assert (summary["status"], summary["targets_reached"]) == ("completed", 2)
    assert (tmp_path / "two.rrd").stat().st_size > 0
    assert "targets reached    2 / 2" in done.stdout


def test_the_sparse_path_says_on_stderr_when_numba_compiles_it(monkeypatch, capsys):
    import re
    from contextlib import nullcontext

    import planner.cli
    from planner.problem import DENSE_LIMIT

    assert isinstance(planner.cli.compiling(DENSE_LIMIT), nullcontext)  # dense: nothing compiled
    monkeypatch.setattr(planner.cli, "cached_on_disk", lambda dispatcher: False)  # a fresh install
    with planner.cli.compiling(DENSE_LIMIT + 1):
        pass
    err = capsys.readouterr().err
    assert re.fullmatch(r"python -m planner: compiling the sparse planner with numba \(once after installing, "
                        r"about 20 s\): \d+ functions in \d+\.\d s\n", err), err
