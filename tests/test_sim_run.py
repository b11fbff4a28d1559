"""``python -m sim.run``: whole flights, in-process through ``main(argv)`` and as a subprocess.

The three Kaifeng flights (still air, 8 m/s wind, GPS outage) take ~15 s each: they
are started together as subprocesses when this module starts and checked by the last
tests, while the short in-process flights run meanwhile.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from sim.navigation.plan import plan_flight
from sim.compiled import BUILD_TIME_S
from sim.run import EXIT_SIGINT, EXIT_SIGTERM, main
from sim.scenario import load_sim_scenario
from sim.summary import WALL_CLOCK_FIELDS
from test_sim_recorder import read_rrd

REPO = Path(__file__).resolve().parents[1]
SCENARIOS = REPO / "scenarios"
KAIFENG_FLIGHTS = ("kaifeng", "kaifeng_windy", "kaifeng_gps_outage")
KAIFENG_TIMEOUT_S = 400
# Two targets 20 m apart at 5 m: ~15 s of simulated flight, ~1 s of wall time.
SHORT = """
mission: {cruise_altitude_m: 5, dwell_s: 0.5}
targets:
  - {name: a, x: 20, y: 0}
  - {name: b, x: 20, y: 20}
"""
# A 40 m/s downburst 6 s after power-on slams the vehicle into the ground.
DOWNBURST = SHORT + "wind: {gusts: [{start_s: 6, duration_s: 3, speed_m_s: 0, up_m_s: -40}]}\n"


def _env() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")])
    return env


def _cli(*args: str, **kwargs) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "sim.run", *args], cwd=kwargs.pop("cwd", REPO), env=_env(),
                            stdout=kwargs.pop("stdout", subprocess.PIPE), stderr=subprocess.PIPE, text=True, **kwargs)


class _Background:
    """The Kaifeng flights, run as subprocesses while the other tests run."""

    def __init__(self, tmp: Path) -> None:
        self.tmp = tmp
        self.procs = {
            name: _cli(str(SCENARIOS / f"{name}.yaml"), "--out", str(tmp / f"{name}.rrd"),
                       "--summary", str(tmp / f"{name}.json"))
            for name in KAIFENG_FLIGHTS
        }
        self._done: dict[str, tuple[int, str, str]] = {}

    def result(self, name: str, expected_code: int = 0) -> tuple[int, dict, Path, str]:
        """(exit code, summary JSON, recording path, stdout) of a finished flight, which
        exited with ``expected_code``."""
        if name not in self._done:
            out, err = self.procs[name].communicate(timeout=KAIFENG_TIMEOUT_S)
            self._done[name] = (self.procs[name].returncode, out, err)
        code, out, err = self._done[name]
        assert code == expected_code, err
        return code, json.loads((self.tmp / f"{name}.json").read_text()), self.tmp / f"{name}.rrd", out

    def close(self) -> None:
        for p in self.procs.values():
            if p.poll() is None:
                p.kill()
                p.communicate()


@pytest.fixture(scope="module", autouse=True)
def kaifeng(tmp_path_factory):
    bg = _Background(tmp_path_factory.mktemp("kaifeng"))
    yield bg
    bg.close()


def scenario(tmp_path: Path, text: str, name: str = "short.yaml") -> str:
    path = tmp_path / name
    path.write_text(text)
    return str(path)


def run_main(tmp_path: Path, text: str, *extra: str, tag: str = "run") -> tuple[int, dict]:
    code = main([scenario(tmp_path, text), "--out", str(tmp_path / f"{tag}.rrd"),
                 "--summary", str(tmp_path / f"{tag}.json"), *extra])
    return code, json.loads((tmp_path / f"{tag}.json").read_text())


def comparable(summary: dict) -> dict:
    out = {k: v for k, v in summary.items() if k not in WALL_CLOCK_FIELDS and k != "recording"}
    return out


# -- bad input -----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "text, expected",
    [
        (SHORT + "mission: {speed_m_s: -1}\n", "duplicate key"),  # YAML refuses the second 'mission'
        (SHORT.replace("cruise_altitude_m: 5", "cruise_altitude_m: high"), "mission.cruise_altitude_m: expected a number"),
        (SHORT + "wind: {speed: 3}\n", "wind.speed: unknown key"),
        (SHORT.replace("dwell_s: 0.5", "dwell_s: 0.5, speed_m_s: -1"), "mission.speed_m_s: expected a number > 0"),
        ("targets: [{name: a, x: 1, y: 2}]\n", "targets: expected at least 2 targets"),
    ],
)
def test_bad_input_is_one_line_and_exit_code_2(tmp_path, capsys, text, expected):
    assert main([scenario(tmp_path, text), "--out", str(tmp_path / "x.rrd")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and expected in err and err.startswith("python -m sim.run: error: ")
    assert not (tmp_path / "x.rrd").exists()  # nothing flown, nothing recorded


def test_usage_errors_exit_2(tmp_path, capsys):
    path = scenario(tmp_path, SHORT)
    for argv in ([path, "--seed", "-3"], [path, "--planner", "greedy"], []):
        with pytest.raises(SystemExit) as info:
            main(argv)
        assert info.value.code == 2
        assert capsys.readouterr().err.count("\n") == 1
    assert main([str(tmp_path / "missing.yaml")]) == 2
    assert "missing.yaml: file not found" in capsys.readouterr().err
    assert main([path, "--out", str(tmp_path / "no" / "dir" / "x.rrd")]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert main([path, "--planner", "exact", "--summary", str(tmp_path)]) == 2  # a directory
    assert "is a directory" in capsys.readouterr().err
    # A directory that exists but takes no files: refused before the flight, nothing recorded.
    for argv, option in (([path, "--summary", "/proc/s.json"], "--summary /proc/s.json"), ([path], "--out /proc/x.rrd")):
        argv += ["--out", "/proc/x.rrd"] if option.startswith("--out") else ["--out", str(tmp_path / "x.rrd")]
        assert main(argv) == 2
        assert capsys.readouterr().err.startswith(f"python -m sim.run: error: {option}: cannot write (")
        assert not (tmp_path / "x.rrd").exists()


def test_bad_input_as_python_m_sim_run_is_one_line_without_traceback(tmp_path):
    bad = scenario(tmp_path, SHORT.replace("dwell_s: 0.5", "dwell_s: -2"))
    p = _cli(bad, cwd=tmp_path)
    out, err = p.communicate(timeout=120)
    assert p.returncode == 2
    assert err.strip() == f"python -m sim.run: error: {bad}: mission.dwell_s: expected a number >= 0, got -2"
    assert "Traceback" not in err and out == ""


# -- short flights in-process ---------------------------------------------------------------------


def test_the_same_seed_gives_the_identical_summary_and_another_seed_a_slightly_different_one(tmp_path):
    code_a, a = run_main(tmp_path, SHORT, "--seed", "5", tag="a")
    code_b, b = run_main(tmp_path, SHORT, "--seed", "5", tag="b")
    code_c, c = run_main(tmp_path, SHORT, "--seed", "6", tag="c")
    assert code_a == code_b == code_c == 0
    assert comparable(a) == comparable(b)
    assert comparable(a) != comparable(c)
    assert a["status"] == c["status"] == "completed"
    assert c["flown_length_m"] == pytest.approx(a["flown_length_m"], rel=0.05)  # slightly different
    assert c["flown_length_m"] != a["flown_length_m"]
    assert (a["seed"], c["seed"]) == (5, 6)


def test_the_summary_json_has_the_keys_of_issue_5(tmp_path, capsys):
    code, s = run_main(tmp_path, SHORT, "--truth")
    assert code == 0
    required = {"status": str, "targets_total": int, "targets_reached": int, "planned_length_m": float,
                "flown_length_m": float, "mission_time_s": float, "sim_time_s": float, "wall_time_s": float,
                "real_time_factor": float, "max_cross_track_m": float, "visits": list}
    assert list(s)[: len(required)] == list(required)
    for key, kind in required.items():
        assert isinstance(s[key], kind), key
    assert [set(v) for v in s["visits"]] == [{"name", "t_s", "miss_m", "photo"}] * 2  # photo: issue 14
    assert s["targets_total"] == s["targets_reached"] == 2
    out = capsys.readouterr().out
    assert out.startswith("python -m sim.run: short: 2 targets") and "targets reached    2 / 2" in out


def test_an_unbuilt_loop_is_compiled_first_and_says_so_on_one_line(tmp_path, capsys, monkeypatch):
    """No compiled loop on disk (the first run after installing): it is compiled before the
    flight, and one line on stderr says what and about how long; the flight is the same."""
    import sim.run

    _, compiled = run_main(tmp_path, SHORT, tag="compiled")
    built = []
    monkeypatch.setattr(sim.run, "compiled_on_disk", lambda: False)
    monkeypatch.setattr(sim.run, "prepare_engine", lambda *a: built.append(1))
    capsys.readouterr()
    code, first = run_main(tmp_path, SHORT, tag="first")
    assert code == 0 and built == [1]
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if "compiling" in line]
    assert len(lines) == 1 and "compiling the flight loop with numba" in lines[0] and f"about {BUILD_TIME_S:.0f} s" in lines[0]
    assert lines[0].rstrip().endswith("s") and "functions in" in lines[0]
    assert comparable(first) == comparable(compiled)


def test_python_m_sim_compiled_says_the_engine_is_built():
    # The suite's earlier flights built it (numba's disk cache): nothing left to do.
    done = subprocess.run([sys.executable, "-m", "sim.compiled"], cwd=REPO, env=_env(), capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "compiled" in done.stdout


def test_flying_on_truth_is_named_and_follows_the_route_closely(tmp_path):
    code, s = run_main(tmp_path, SHORT, "--truth")
    assert code == 0 and s["truth"] is True
    assert s["nav_error_max_h_m"] == 0.0
    assert s["max_cross_track_m"] < 0.5  # on truth the vehicle tracks its legs to centimetres-decimetres
    assert all(v["miss_m"] < 0.2 for v in s["visits"])


def test_physics_and_control_rates_come_from_the_scenario(tmp_path):
    fast = SHORT + ("physics: {rate_hz: 1000}\nsensors: {imu: {rate_hz: 500}}\n"
                    "controller: {rates: {rate_hz: 500, attitude_hz: 250, position_hz: 50}}\n")
    code, s = run_main(tmp_path, fast, "--truth")
    assert code == 0 and s["status"] == "completed"
    assert s["rates_hz"] == {"physics": pytest.approx(1000.0), "imu": 500.0, "navigator": 50.0}


def test_a_timeout_exits_1_with_its_status_and_keeps_the_recording(tmp_path, capsys):
    code, s = run_main(tmp_path, SHORT.replace("dwell_s: 0.5", "dwell_s: 0.5, time_limit_s: 6"))
    assert code == 1
    assert s["status"] == "timeout" and s["targets_reached"] < 2
    assert "mission failed: timeout" in capsys.readouterr().err
    data = read_rrd(tmp_path / "run.rrd")
    assert len(data["/world/vehicle"].time_s) == s["pose_samples"]
    assert data["/world/vehicle"].time_s[-1] == pytest.approx(s["sim_time_s"])
    assert "timeout" in data["/events"].column("TextLog:text")[-1][0]


def test_a_crash_exits_1_with_its_status_and_keeps_the_recording(tmp_path):
    code, s = run_main(tmp_path, DOWNBURST)
    assert code == 1
    assert s["status"] == "crashed" and "ground contact" in s["message"]
    data = read_rrd(tmp_path / "run.rrd")
    assert len(data["/world/vehicle"].time_s) == s["pose_samples"] > 0
    levels = [lv[0] for lv in data["/events"].column("TextLog:level")]
    assert levels[-1] == "ERROR"


@pytest.mark.parametrize("sig, code", [(signal.SIGTERM, EXIT_SIGTERM), (signal.SIGINT, EXIT_SIGINT)])
def test_an_interrupted_run_leaves_a_complete_recording_and_a_summary(tmp_path, sig, code):
    long_dwell = SHORT.replace("dwell_s: 0.5", "dwell_s: 600")  # still flying when the signal comes
    p = _cli(scenario(tmp_path, long_dwell), "--out", "run.rrd", "--summary", "run.json", cwd=tmp_path)
    header = p.stdout.readline()
    assert header.startswith("python -m sim.run: short:")
    time.sleep(2.0)
    p.send_signal(sig)
    out, err = p.communicate(timeout=60)
    assert p.returncode == code, err
    assert "Traceback" not in err
    s = json.loads((tmp_path / "run.json").read_text())
    assert s["status"] == "interrupted"
    assert ("SIGTERM" if sig == signal.SIGTERM else "SIGINT") in s["message"]
    data = read_rrd(tmp_path / "run.rrd")  # readable: the footer was written
    assert len(data["/world/vehicle"].time_s) == s["pose_samples"] > 10
    assert data["/world/vehicle"].time_s[-1] == pytest.approx(s["sim_time_s"])


@pytest.mark.parametrize("reader", ["gone before the first line", "reads one line (| head -1)"])
def test_a_closed_stdout_does_not_stop_the_flight_nor_its_files(tmp_path, reader):
    if reader.startswith("gone"):
        read, write = os.pipe()
        os.close(read)
        p = _cli(scenario(tmp_path, SHORT), "--out", "run.rrd", "--summary", "run.json", cwd=tmp_path, stdout=write)
        os.close(write)
    else:
        p = _cli(scenario(tmp_path, SHORT), "--out", "run.rrd", "--summary", "run.json", cwd=tmp_path)
        assert p.stdout.readline().startswith("python -m sim.run: short:")
        p.stdout.close()  # long before the flight's end (~15 s simulated) and its table
    err = p.communicate(timeout=KAIFENG_TIMEOUT_S)[1]
    assert p.returncode == 141  # 128 + SIGPIPE
    assert "Traceback" not in err and "Error" not in err  # (a first run's compile line may be there)
    s = json.loads((tmp_path / "run.json").read_text())
    assert s["status"] == "completed" and s["targets_reached"] == 2
    data = read_rrd(tmp_path / "run.rrd")
    assert len(data["/world/vehicle"].time_s) == s["pose_samples"] > 10


def test_the_recording_defaults_to_the_scenario_name_in_the_current_directory(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main([scenario(tmp_path, SHORT.replace("dwell_s: 0.5", "dwell_s: 0.5, time_limit_s: 2"), "tiny.yaml")]) == 1
    assert (tmp_path / "tiny.rrd").is_file()


# -- the Kaifeng flights (started in the background at the top of the module) ------------------


def test_kaifeng_reaches_all_11_targets_and_flies_the_planned_length(kaifeng):
    _, s, _, out = kaifeng.result("kaifeng")
    assert s["status"] == "completed"
    assert s["targets_total"] == s["targets_reached"] == 11
    assert [v["name"] for v in s["visits"]] == s["planner"]["order"]
    assert all(v["miss_m"] <= 5.0 for v in s["visits"])  # the acceptance radius, on the true position
    # Flown: the planned cruise plus the climb and the descent, and a little more for the
    # wander that the estimate's GPS-driven error imposes on the vehicle.
    nominal = s["planned_length_m"] + s["climb_m"] + s["descent_m"]
    assert nominal <= s["flown_length_m"] <= 1.02 * nominal
    assert s["planned_length_m"] == pytest.approx(s["planner"]["route_length_m"], rel=1e-3)
    assert s["mission_time_s"] == pytest.approx(s["estimated_mission_time_s"], rel=0.05)
    assert s["max_cross_track_m"] < 8.0
    assert "targets reached    11 / 11" in out


def test_the_kaifeng_recording_matches_the_summary(kaifeng):
    _, s, rrd, _ = kaifeng.result("kaifeng")
    data = read_rrd(rrd)
    pose = data["/world/vehicle"].time_s
    assert len(pose) == s["pose_samples"]
    # 50 samples per simulated second from power-on (those before the end), and the final state.
    assert len(pose) == math.ceil(s["sim_time_s"] * 50.0 - 1e-6) + 1
    assert pose[-1] == pytest.approx(s["sim_time_s"]) and np.allclose(np.diff(pose[:-1]), 0.02)
    # The route's vertices in planned order: home, over home, the targets, the landing point.
    plan = plan_flight(load_sim_scenario(SCENARIOS / "kaifeng.yaml"))
    assert plan.names == tuple(s["planner"]["order"])
    (strip,) = data["/world/route"].static["LineStrips3D:strips"]
    assert np.allclose(strip, plan.full_path_enu_m, atol=1e-3)
    # The final flown length equals the summary's.
    flown = data["/plots/path_length"].column("Scalars:scalars")[-1][1]
    assert flown == pytest.approx(s["flown_length_m"], abs=1e-9)
    planned = data["/plots/path_length"].column("Scalars:scalars")[-1][0]
    assert planned == pytest.approx(s["planned_length_m"] + s["climb_m"] + s["descent_m"], rel=1e-9)
    texts = [t[0] for t in data["/events"].column("TextLog:text")]
    assert sum(t.startswith("reached:") for t in texts) == 11
    assert texts[0].startswith("armed") and texts[-1].startswith("end: completed")


def test_kaifeng_in_an_8_m_s_wind_completes(kaifeng):
    _, s, rrd, _ = kaifeng.result("kaifeng_windy")
    assert s["status"] == "completed" and s["targets_reached"] == 11
    wind = np.array(read_rrd(rrd)["/plots/wind"].column("Scalars:scalars"))
    assert wind[:, 0].mean() == pytest.approx(8.0, abs=0.5)  # the westerly, blowing east
    assert wind[:, 0].std() > 0.5  # with turbulence
    _, still, _, _ = kaifeng.result("kaifeng")
    assert s["energy_j"] / s["mission_time_s"] > 1.05 * still["energy_j"] / still["mission_time_s"]


def test_kaifeng_through_a_15_s_gps_outage_lands_by_the_position_loss_failsafe(kaifeng):
    _, s, rrd, out = kaifeng.result("kaifeng_gps_outage", 1)  # exit 1: the mission was not completed
    assert "status             failsafe_landed: landed in place by the position-loss failsafe" in out
    # PX4's defaults: no horizontal aiding for EKF2_NOAID_TOUT (5 s) held COM_POS_FS_DELAY (1 s)
    # after the last fix before the outage (within a GPS period, 0.2 s, of 60 s): the mission is
    # abandoned and the vehicle lands in place (tests/test_failsafe.py has the machine).
    assert s["status"] == "failsafe_landed" and s["failsafe"]["trigger"] == "no_aiding"
    assert 65.8 - 1e-6 <= s["failsafe"]["t_s"] <= 66.02 + 1e-6
    fixes = read_rrd(rrd)["/world/gps"].time_s
    assert not np.any((fixes >= 60.0) & (fixes < 75.0)) and np.any(fixes > 75.0)
    sensor_events = [e["message"] for e in s["events"] if e["kind"] == "sensor"]
    # The outage's start and end, then the position filter's reset to GPS (issue 16): the
    # first fix after 15 s without one resets it (EKF2 restarts GPS fusion so), during the
    # failsafe's descent, which goes on (PX4 does not resume the mission).
    assert sensor_events[:2] == ["GPS outage begins", "GPS outage ends"]
    assert sensor_events[2:] and all("reset to GPS" in m for m in sensor_events[2:])
