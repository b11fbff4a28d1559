"""``python -m planner``: in-process through ``main(argv)`` and as a subprocess."""

import json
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
    done = subprocess.run([sys.executable, "-m", "planner", KAIFENG], capture_output=True, text=True, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert "improved_prim" in done.stdout and "exact" in done.stdout


def test_python_dash_m_planner_bad_input_has_no_traceback(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("targets:\n  - {name: a, lon: 200, lat: 0}\n  - {name: b, lon: 1, lat: 1}\n")
    done = subprocess.run([sys.executable, "-m", "planner", str(bad)], capture_output=True, text=True)
    assert done.returncode == 2
    assert done.stderr.strip() == f"python -m planner: error: {bad}: targets[0].lon: expected a number in [-180, 180], got 200"
    assert "Traceback" not in done.stderr
