"""A corpus of malformed scenarios against every CLI that reads scenarios.

Each file of ``tests/malformed/`` opens with ``# expect: TEXT``: the text its one-line
error must contain (the field and the problem); ``# expect-file: PATH`` may follow when
the error is in another file the scenario names (a gains file of
``tests/malformed/gains_files/``), which the error then names. Every CLI (``python -m planner``,
``python -m sim.run``, ``python -m sim.batch``) must answer with exit code 2 and exactly
one line on stderr naming the file, no traceback, and nothing on stdout: the planner too
refuses a fault in a flight section (mission, controller, physics, sensors, wind,
recording, seed, faults), as all read files through the one validation of
``sim.scenario`` (issue 15, item 3).
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

import planner.cli
import planner.scenario
import sim.batch
import sim.run

REPO = Path(__file__).resolve().parents[1]
CORPUS = sorted((REPO / "tests" / "malformed").glob("*.yaml"))
EXPECT = re.compile(r"# expect: (.+)\n(?:# expect-file: (.+)\n)?")


def _planner(path: str, tmp: Path) -> int:
    return planner.cli.main([path])


def _run(path: str, tmp: Path) -> int:
    return sim.run.main([path, "--out", str(tmp / "flight.rrd")])


def _batch(path: str, tmp: Path) -> int:
    return sim.batch.main([path, "--runs", "2", "--jobs", "1", "--out", str(tmp / "runs.csv")])


CLIS = {"python -m planner": _planner, "python -m sim.run": _run, "python -m sim.batch": _batch}


def expected(path: Path) -> tuple[str, Path | None]:
    """(the error's text, the other file it names or None)."""
    match = EXPECT.match(path.read_text(encoding="utf-8"))
    assert match, f"{path.name}: first line must be '# expect: TEXT'"
    return match.group(1), (path.parent / match.group(2) if match.group(2) else None)


def test_the_corpus_covers_every_section_nan_ranges_and_tags():
    names = {p.stem for p in CORPUS}
    for section in ("mission", "controller", "physics", "sensors", "wind", "recording", "seed", "faults", "planner",
                    "targets", "home", "name"):
        assert any(n.startswith(section + "_") for n in names), section
    for kind in ("nan", "out_of_range", "yaml_tag", "alias_bomb", "huge_integer", "deep_nesting"):
        assert any(kind in n for n in names), kind


@pytest.mark.parametrize("prog", CLIS)
@pytest.mark.parametrize("path", CORPUS, ids=lambda p: p.stem)
def test_malformed_scenario_exits_2_with_one_line_naming_the_file(path, prog, tmp_path, capsys):
    text, other = expected(path)
    code = CLIS[prog](str(path), tmp_path)
    out, err = capsys.readouterr()
    assert code == 2
    assert err.count("\n") == 1 and err.endswith("\n"), err
    assert err.startswith(f"{prog}: error: {other or path}: "), err
    assert text in err
    assert "Traceback" not in err and out == ""
    assert list(tmp_path.iterdir()) == []  # nothing flown, nothing written


@pytest.mark.parametrize("prog", CLIS)
def test_a_target_count_over_the_limit_is_refused(prog, tmp_path, capsys, monkeypatch):
    # The limit is planner.scenario.MAX_TARGETS (100,000): a file of 100,001 targets takes
    # ~20 s to parse here, so the test lowers the limit and writes one target more.
    limit = 1000
    monkeypatch.setattr(planner.scenario, "MAX_TARGETS", limit)
    path = tmp_path / "many.yaml"
    path.write_text("targets:\n" + "".join(f"  - {{name: t{i}, x: {i}, y: 0}}\n" for i in range(limit + 1)))
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    assert CLIS[prog](str(path), out_dir) == 2
    err = capsys.readouterr().err
    assert err == f"{prog}: error: {path}: targets: expected at most {limit} targets, got {limit + 1}\n"


@pytest.mark.parametrize("module", ["planner", "sim.run"])
def test_as_python_m_a_python_tag_is_one_line_without_traceback(module, tmp_path):
    path = REPO / "tests" / "malformed" / "yaml_tag_python_object.yaml"
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]))
    p = subprocess.run([sys.executable, "-m", module, str(path)], cwd=tmp_path, env=env, capture_output=True,
                       text=True, timeout=120)
    assert p.returncode == 2 and p.stdout == ""
    assert p.stderr.count("\n") == 1 and "Traceback" not in p.stderr
    assert expected(path)[0] in p.stderr and str(path) in p.stderr
    assert list(tmp_path.iterdir()) == []  # and os.system never ran: nothing echoed
