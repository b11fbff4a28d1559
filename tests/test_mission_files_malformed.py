"""Malformed mission files (tests/malformed/mission_files/, expectations in its EXPECT.txt)
against the command lines that read them (issue 13, "Bad input").

Every file, given directly and as the targets file of a scenario, gets exit code 2 and
exactly one line on stderr, ``PROG: error: FILE: item or field: problem``, naming the
mission file, with no traceback, nothing on stdout and nothing written.
"""

from __future__ import annotations

from pathlib import Path

import pytest

import planner.cli
import sim.run

REPO = Path(__file__).resolve().parents[1]
CORPUS_DIR = REPO / "tests" / "malformed" / "mission_files"


def _expectations() -> dict[str, str]:
    out = {}
    for line in (CORPUS_DIR / "EXPECT.txt").read_text(encoding="utf-8").splitlines():
        if line and not line.startswith("#"):
            name, text = line.split("\t", 1)
            out[name] = text
    return out


EXPECT = _expectations()
CLIS = {
    "python -m planner": lambda path, out: planner.cli.main([path, "--export", str(out / "mission.plan")]),
    "python -m sim.run": lambda path, out: sim.run.main([path, "--out", str(out / "flight.rrd")]),
}


def test_every_file_of_the_corpus_has_an_expectation_and_the_issue_cases_are_there():
    files = {p.name for p in CORPUS_DIR.iterdir() if p.name != "EXPECT.txt"}
    assert files == set(EXPECT)
    for case in ("plan_bad_json", "plan_wrong_filetype", "wpl_eleven_fields", "kml_no_points",
                 "csv_no_coordinate_columns", "out_of_range", "nan", "plan_complex_item"):
        assert any(case in name for name in files), case


def _check(code: int, out: str, err: str, prog: str, path: Path, text: str, written: Path) -> None:
    assert code == 2, err
    assert err.count("\n") == 1 and err.endswith("\n"), err
    assert err.startswith(f"{prog}: error: {path}: "), err
    assert text in err, err
    assert "Traceback" not in err and out == ""
    assert list(written.iterdir()) == []


@pytest.mark.parametrize("prog", CLIS)
@pytest.mark.parametrize("name", sorted(EXPECT))
def test_a_malformed_file_given_directly(name, prog, tmp_path, capsys):
    path = CORPUS_DIR / name
    code = CLIS[prog](str(path), tmp_path)
    out, err = capsys.readouterr()
    _check(code, out, err, prog, path, EXPECT[name], tmp_path)


@pytest.mark.parametrize("prog", CLIS)
@pytest.mark.parametrize("name", sorted(EXPECT))
def test_a_malformed_file_as_a_scenarios_targets(name, prog, tmp_path, capsys):
    scenario = tmp_path / "scenario.yaml"
    scenario.write_text(f"targets: {{file: {CORPUS_DIR / name}}}\n", encoding="utf-8")
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    code = CLIS[prog](str(scenario), out_dir)
    out, err = capsys.readouterr()
    _check(code, out, err, prog, CORPUS_DIR / name, EXPECT[name], out_dir)


@pytest.mark.parametrize("targets, field, text", [
    ("{file: missing.csv}", None, "file not found"),
    ("{file: notes.txt}", "targets.file", "not a mission file"),
    ("{file: t.csv, colour: red}", "targets.colour", "unknown key"),
    ("{file: t.csv, format: shapefile}", "targets.format", "expected one of plan, wpl, geojson, kml, csv"),
    ("{file: 3}", "targets.file", "expected a file name"),
    ("{format: csv}", "targets", "expected a list of targets, got a mapping without file"),
])
@pytest.mark.parametrize("prog", CLIS)
def test_a_bad_targets_file_key_names_the_scenario(targets, field, text, prog, tmp_path, capsys):
    (tmp_path / "t.csv").write_text("name,x,y\nA,0,0\nB,10,0\n", encoding="utf-8")
    (tmp_path / "notes.txt").write_text("not a mission\n", encoding="utf-8")
    scenario = tmp_path / "scenario.yaml"
    scenario.write_text(f"targets: {targets}\n", encoding="utf-8")
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    code = CLIS[prog](str(scenario), out_dir)
    out, err = capsys.readouterr()
    named = tmp_path / "missing.csv" if field is None else scenario
    prefix = f"{prog}: error: {named}: " + (f"{field}: " if field else "")
    _check(code, out, err, prog, named, text, out_dir)
    assert err.startswith(prefix), err
