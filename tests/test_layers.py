"""The layers: what each package may import (README, "Layout"; issue 12, item 5).

* ``core`` is the bottom layer: it imports none of the project's other packages, nor
  mujoco, rerun or scipy.
* ``planner`` and ``controllers`` import neither mujoco nor rerun; ``controllers``
  imports neither ``sim`` nor ``planner``, and ``import controllers`` loads neither scipy
  nor mujoco (the controller runs on a vehicle's logged data, on a machine without them).
  numba's import alone opens scipy's top-level package, when scipy is installed, to check
  its version: so the test runs the controller with scipy and mujoco made unimportable.
* One module talks to rerun: ``sim/recorder.py``.

Read from the sources (every ``import`` and ``from ... import`` statement, wherever it
stands), and, for what ``import controllers`` loads, in a fresh interpreter.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def _imports(package: str) -> dict[str, set[str]]:
    """Per source file of ``package``, the top-level names of the modules it imports."""
    found = {}
    for path in sorted((REPO / package).rglob("*.py")):
        names = set()
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                names.update(alias.name.split(".")[0] for alias in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names.add(node.module.split(".")[0])
        found[str(path.relative_to(REPO))] = names
    return found


@pytest.mark.parametrize("package, forbidden", [
    ("core", {"planner", "sim", "controllers", "mujoco", "rerun", "scipy"}),
    ("planner", {"sim", "controllers", "mujoco", "rerun"}),
    ("controllers", {"sim", "planner", "mujoco", "rerun", "scipy"}),
])
def test_a_package_imports_nothing_above_its_layer(package: str, forbidden: set[str]) -> None:
    offending = {f: sorted(names & forbidden) for f, names in _imports(package).items() if names & forbidden}
    # python -m planner validates its files with sim.scenario, as sim.run does (issue 15, item 3);
    # tests/test_planner_cli.py checks that this loads neither mujoco, rerun nor the flight's machinery.
    if package == "planner" and offending.get("planner/cli.py") == ["sim"]:
        del offending["planner/cli.py"]
    assert not offending, offending


def test_one_module_talks_to_rerun() -> None:
    users = sorted(f for package in ("core", "planner", "controllers", "sim")
                   for f, names in _imports(package).items() if "rerun" in names)
    assert users == ["sim/recorder.py"]


def test_the_controller_runs_without_scipy_mujoco_sim_or_planner() -> None:
    """In a fresh interpreter where scipy, mujoco, rerun, sim and planner cannot be
    imported, the controller loads its gains and computes rotor thrusts."""
    code = """
import sys
for name in ("scipy", "mujoco", "rerun", "sim", "planner"):
    sys.modules[name] = None  # an import of it raises ImportError
import numpy as np
from controllers import Airframe, CascadeController, Setpoint, load_gains
from types import SimpleNamespace
frame = Airframe(mass_kg=1.5, inertia_body_kg_m2=np.diag([0.014, 0.015, 0.023]), gravity_m_s2=9.81,
                 rotor_pos_body_m=np.array([[0.16, -0.16, 0.0], [-0.16, 0.16, 0.0], [0.16, 0.16, 0.0],
                                            [-0.16, -0.16, 0.0]]),
                 rotor_spin=np.array([1.0, 1.0, -1.0, -1.0]), torque_per_thrust_m=0.016,
                 thrust_min_n=np.zeros(4), thrust_max_n=np.full(4, 8.0))
c = CascadeController(frame, load_gains())
state = SimpleNamespace(time_s=0.0, pos_enu_m=np.zeros(3), vel_enu_m_s=np.zeros(3),
                        quat_wxyz=np.array([1.0, 0.0, 0.0, 0.0]), omega_body_rad_s=np.zeros(3))
thrust = c.update_thrust(state, Setpoint(np.zeros(3), 0.0), 0.0)
print(round(float(np.sum(thrust)), 6))
"""
    done = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    # At the setpoint, at rest, at t = 0 (no integrator yet): the rotors carry the weight,
    # m g = 1.5 kg x 9.81 m/s^2, to the rounding of the allocation's sums (~1e-15
    # relative); 1e-9 leaves room for the printed rounding (6 decimals of 14.715 N).
    assert float(done.stdout.strip()) == pytest.approx(1.5 * 9.81, rel=1e-9)
