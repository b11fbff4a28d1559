"""core.rotations against an independent source: SciPy's Rotation and closed forms.

SciPy stores quaternions x y z w; the conversion is core.rotations' own (wxyz_to_xyzw),
itself checked first. Tolerances are in units of EPS (2.2e-16, the spacing of floats at
1): two computations of the same rotation that round differently in a handful of
operations on numbers of magnitude at most 1 differ by a few EPS; each bound below is the
largest difference measured over the seeded samples, times about two.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import core.rotations as rot
from core.rotations import (SMALL_ANGLE_RAD, angle_between_rad, cross, euler_zyx_rad, quat_conjugate, quat_from_rotvec,
                            quat_from_yaw, quat_multiply, quat_to_rotmat, quat_to_rotvec, rotate_vector,
                            rotate_vector_back, rotmat_to_quat, wxyz_to_xyzw, xyzw_to_wxyz, yaw_of_quat)

REPO = Path(__file__).resolve().parents[1]
EPS = np.finfo(float).eps
N = 2000


def _quats(seed: int, n: int = N) -> np.ndarray:
    q = np.random.default_rng(seed).normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def _scipy(q) -> Rotation:
    return Rotation.from_quat(wxyz_to_xyzw(q))


def _same_rotation(a, b) -> np.ndarray:
    """``b`` or ``-b``, whichever is nearer ``a`` (one rotation, two quaternions)."""
    b = np.asarray(b, dtype=float)
    return b if np.dot(a, b) >= 0.0 else -b


def bits(values) -> tuple[str, ...]:
    return tuple(float(v).hex() for v in values) if isinstance(values, tuple) else (float(values).hex(),)


# -- the order -------------------------------------------------------------------------------


def test_the_reorder_is_scipys_scalar_last_order():
    q = np.array([0.1, 0.2, 0.3, 0.4])
    np.testing.assert_array_equal(wxyz_to_xyzw(q), [0.2, 0.3, 0.4, 0.1])
    np.testing.assert_array_equal(xyzw_to_wxyz(wxyz_to_xyzw(q)), q)
    qs = _quats(0, 10)
    np.testing.assert_array_equal(wxyz_to_xyzw(qs)[:, 3], qs[:, 0])  # arrays of quaternions, (n, 4)
    # SciPy's identity and its 90 deg about z, in our order.
    np.testing.assert_array_equal(xyzw_to_wxyz(Rotation.identity().as_quat()), [1.0, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(xyzw_to_wxyz(Rotation.from_euler("z", 90, degrees=True).as_quat()),
                               [math.sqrt(0.5), 0.0, 0.0, math.sqrt(0.5)], rtol=0, atol=EPS)


# -- against SciPy ------------------------------------------------------------------------------


def test_matrix_product_and_vectors_agree_with_scipy():
    qs, others = _quats(1), _quats(2)
    vs = np.random.default_rng(3).normal(0.0, 10.0, size=(N, 3))
    for q, p, v in zip(qs, others, vs):
        R = _scipy(q)
        np.testing.assert_allclose(quat_to_rotmat(q), R.as_matrix(), rtol=0, atol=8 * EPS)  # measured 4 EPS
        np.testing.assert_allclose(rotmat_to_quat(R.as_matrix()), xyzw_to_wxyz(R.as_quat(canonical=True)), rtol=0,
                                   atol=4 * EPS)  # measured 1.5 EPS
        pq = quat_multiply(q, p)
        np.testing.assert_allclose(pq, _same_rotation(pq, xyzw_to_wxyz((R * _scipy(p)).as_quat())), rtol=0,
                                   atol=4 * EPS)  # measured 2 EPS
        scale = np.linalg.norm(v)  # the error of a rotated vector grows with its length
        np.testing.assert_allclose(rotate_vector(q, v), R.apply(v), rtol=0, atol=8 * EPS * scale)
        np.testing.assert_allclose(rotate_vector_back(q, v), R.inv().apply(v), rtol=0, atol=8 * EPS * scale)
        qc = quat_conjugate(q)
        np.testing.assert_allclose(qc, _same_rotation(qc, xyzw_to_wxyz(R.inv().as_quat())), rtol=0, atol=2 * EPS)


def test_exp_log_yaw_euler_and_angle_agree_with_scipy():
    rng = np.random.default_rng(4)
    qs, others = _quats(5), _quats(6)
    for q, p in zip(qs, others):
        R = _scipy(q)
        v = rng.normal(size=3)
        v *= rng.uniform(0.0, math.pi) / np.linalg.norm(v)
        np.testing.assert_allclose(quat_from_rotvec(v), xyzw_to_wxyz(Rotation.from_rotvec(v).as_quat()), rtol=0,
                                   atol=4 * EPS)  # measured < EPS
        np.testing.assert_allclose(quat_to_rotvec(q), R.as_rotvec(), rtol=0, atol=8 * EPS)  # measured 4 EPS
        yaw, pitch, roll = R.as_euler("ZYX")
        # Near pitch +-90 deg roll and yaw are ill-conditioned: the two formulas differ by up
        # to 22 EPS there (measured), not elsewhere.
        assert yaw_of_quat(q) == pytest.approx(yaw, abs=48 * EPS)
        np.testing.assert_allclose(euler_zyx_rad(q)[0], [roll, pitch, yaw], rtol=0, atol=48 * EPS)
        assert angle_between_rad(q, p) == pytest.approx((R.inv() * _scipy(p)).magnitude(), abs=4 * EPS)
    np.testing.assert_allclose(euler_zyx_rad(qs), _scipy(qs).as_euler("ZYX")[:, ::-1], rtol=0, atol=48 * EPS)


def test_cross_product_is_numpys():
    for a, b in np.random.default_rng(7).normal(size=(200, 2, 3)):
        np.testing.assert_allclose(cross(a, b), np.cross(a, b), rtol=0, atol=4 * EPS * np.abs(a).max() * np.abs(b).max())


# -- closed forms ----------------------------------------------------------------------------------

H = math.sqrt(0.5)  # cos 45 deg = sin 45 deg
QUARTER_TURNS = {  # 90 deg about x, y, z (right-handed): quaternion and exact matrix
    "x": ([H, H, 0.0, 0.0], [[1, 0, 0], [0, 0, -1], [0, 1, 0]]),
    "y": ([H, 0.0, H, 0.0], [[0, 0, 1], [0, 1, 0], [-1, 0, 0]]),
    "z": ([H, 0.0, 0.0, H], [[0, -1, 0], [1, 0, 0], [0, 0, 1]]),
}


@pytest.mark.parametrize("axis", "xyz")
def test_a_quarter_turn_about_each_axis(axis):
    q, R = QUARTER_TURNS[axis]
    # sqrt(0.5) squared is 0.5 to one rounding: the elements to 2 EPS.
    np.testing.assert_allclose(quat_to_rotmat(q), R, rtol=0, atol=2 * EPS)
    np.testing.assert_allclose(rotmat_to_quat(R), q, rtol=0, atol=EPS)
    e = np.eye(3)["xyz".index(axis)]
    np.testing.assert_allclose(quat_to_rotvec(q), e * math.pi / 2, rtol=0, atol=2 * EPS)
    np.testing.assert_allclose(quat_from_rotvec(e * math.pi / 2), q, rtol=0, atol=EPS)
    for i in range(3):  # each basis vector onto the matrix's column, and back
        np.testing.assert_allclose(rotate_vector(q, np.eye(3)[i]), np.array(R)[:, i], rtol=0, atol=2 * EPS)
        np.testing.assert_allclose(rotate_vector_back(q, np.array(R)[:, i]), np.eye(3)[i], rtol=0, atol=2 * EPS)


def test_composition_of_quarter_turns():
    qz, qx = QUARTER_TURNS["z"][0], QUARTER_TURNS["x"][0]
    # Rz(90) Rx(90) takes x to y, y to z, z to x: 120 deg about (1, 1, 1), q = (1, 1, 1, 1) / 2.
    q = quat_multiply(qz, qx)
    np.testing.assert_allclose(q, [0.5, 0.5, 0.5, 0.5], rtol=0, atol=EPS)
    np.testing.assert_allclose(quat_to_rotmat(q), [[0, 0, 1], [1, 0, 0], [0, 1, 0]], rtol=0, atol=2 * EPS)
    np.testing.assert_allclose(quat_to_rotmat(q), np.array(QUARTER_TURNS["z"][1]) @ QUARTER_TURNS["x"][1], atol=2 * EPS)
    assert angle_between_rad(qz, q) == pytest.approx(math.pi / 2, abs=2 * EPS)  # q = qz (x) qx: 90 deg from qz
    np.testing.assert_allclose(quat_multiply(q, quat_conjugate(q)), [1.0, 0.0, 0.0, 0.0], rtol=0, atol=2 * EPS)


def test_yaw_round_trip_and_the_heading_convention():
    for yaw in np.linspace(-math.pi + 1e-9, math.pi - 1e-9, 101):
        assert yaw_of_quat(quat_from_yaw(yaw)) == pytest.approx(yaw, abs=2 * EPS * math.pi)
    # ENU: a 90 deg yaw turns the body x axis from east to north.
    np.testing.assert_allclose(rotate_vector(quat_from_yaw(math.pi / 2), [1.0, 0.0, 0.0]), [0.0, 1.0, 0.0], atol=2 * EPS)


def test_shepperd_keeps_its_precision_near_180_degrees():
    rng = np.random.default_rng(8)
    for _ in range(500):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        angle = math.pi - 10.0 ** rng.uniform(-12, -1)
        q = np.array([math.cos(angle / 2), *(math.sin(angle / 2) * axis)])
        # w ~ 1e-12 here: a trace-only formula would divide by 4 w and lose everything.
        np.testing.assert_allclose(rotmat_to_quat(quat_to_rotmat(q)), q, rtol=0, atol=4 * EPS)
    # Exactly 180 deg about z, and about (1, 1, 0) / sqrt 2.
    np.testing.assert_allclose(rotmat_to_quat(np.diag([-1.0, -1.0, 1.0])), [0, 0, 0, 1], atol=EPS)
    np.testing.assert_allclose(rotmat_to_quat([[0, 1, 0], [1, 0, 0], [0, 0, -1]]), [0, H, H, 0], atol=EPS)


@pytest.mark.parametrize("angle", [0.0, 1e-300, 1e-15, 1e-10, SMALL_ANGLE_RAD * (1 - 1e-9), SMALL_ANGLE_RAD,
                                   SMALL_ANGLE_RAD * (1 + 1e-9), 1e-7, 1e-3, 1.0, math.pi - 1e-3,
                                   math.pi - 1e-9])
def test_exp_and_log_round_trip(angle):
    rng = np.random.default_rng(9)
    for _ in range(50):
        axis = rng.normal(size=3)
        v = axis / np.linalg.norm(axis) * angle
        q = quat_from_rotvec(v)
        assert np.linalg.norm(q) == pytest.approx(1.0, abs=2 * EPS)
        # Relative to the angle near 0; near pi the log's angle is 2 atan2(s, w), to a few EPS of pi.
        np.testing.assert_allclose(quat_to_rotvec(q), v, rtol=4 * EPS, atol=4 * EPS * angle)
        np.testing.assert_array_equal(quat_to_rotvec(-q), quat_to_rotvec(q))  # q and -q: one rotation


def test_log_takes_the_short_way_round():
    v = np.array([0.0, 0.0, math.pi + 0.5])  # 208.6 deg about z is -151.4 deg
    np.testing.assert_allclose(quat_to_rotvec(quat_from_rotvec(v)), [0.0, 0.0, 0.5 - math.pi], rtol=0, atol=8 * EPS)
    # Half a turn about an axis is half a turn about its opposite: either may come back.
    for axis in np.random.default_rng(14).normal(size=(50, 3)):
        v = axis / np.linalg.norm(axis) * math.pi
        back = quat_to_rotvec(quat_from_rotvec(v))
        np.testing.assert_allclose(back if back @ v > 0 else -back, v, rtol=0, atol=8 * EPS)


def test_the_small_angle_series_meets_the_exact_formulas_at_the_threshold():
    """Below SMALL_ANGLE_RAD exp and log use their series; on either side of the cut they
    give the floats the exact formulas give (the neglected terms, a^2/24 relative, are
    1e-19 there), so there is no step."""
    rng = np.random.default_rng(10)
    for k in range(2000):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        a = SMALL_ANGLE_RAD * (1.0 + rng.uniform(-0.5, 0.5) if k % 2 else 1.0 + rng.uniform(-1e-12, 1e-12))
        v = axis * a
        angle = math.sqrt(float(v @ v))
        s = math.sin(0.5 * angle) / angle
        exact = (math.cos(0.5 * angle), s * v[0], s * v[1], s * v[2])
        assert bits(rot.quat_exp(*v)) == bits(exact), (a, rot.quat_exp(*v), exact)
        q = rot.quat_exp(*v)
        n = math.sqrt(q[1] ** 2 + q[2] ** 2 + q[3] ** 2)
        k_exact = 2.0 * math.atan2(n, q[0]) / n
        assert bits(rot.quat_log(*q)) == bits((q[1] * k_exact, q[2] * k_exact, q[3] * k_exact))


def test_the_angle_between_attitudes_is_precise_for_small_angles():
    # 2 acos(|a . b|) gives 3e-8 for the first two: acos is flat at 1.
    q = quat_from_yaw(0.3)
    for angle in (1e-12, 1e-9, 1e-6):
        p = quat_multiply(q, quat_from_rotvec([angle, 0.0, 0.0]))
        assert angle_between_rad(q, p) == pytest.approx(angle, rel=4 * EPS)
    assert angle_between_rad(q, -q) == 0.0


# -- one implementation: compiled and uncompiled to the bit -------------------------------------

def _cases():
    """Seeded arguments for every compiled function, reaching every branch."""
    rng = np.random.default_rng(11)
    cases = []
    pivots = set()
    for i in range(3000):
        q = _quats(100 + i, 1)[0]
        if i % 7 == 0:
            q = q * [1.0, 1e-13, 1e-13, 1e-13]  # near the identity: the log's series
            q = q / np.linalg.norm(q)
        p = _quats(10_000 + i, 1)[0]
        v = rng.normal(size=3) * 10.0 ** rng.uniform(-12, 0.5)
        R = rot.rotation_rows(*q.tolist())
        pivots.add(int(np.argmax(np.abs(q))))
        cases += [
            (rot.norm3, v.tolist()), (rot.cross3, [*v.tolist(), *p[1:].tolist()]),
            (rot.rotation_rows, q.tolist()), (rot.rotate, [R, *v.tolist()]), (rot.rotate_back, [R, *v.tolist()]),
            (rot.quat_mul, [*q.tolist(), *p.tolist()]), (rot.quat_conj, q.tolist()),
            (rot.quat_normalised, (3.0 * p).tolist()), (rot.quat_exp, v.tolist()), (rot.quat_log, q.tolist()),
            (rot.shepperd, list(R)), (rot.w_nonnegative, q.tolist()), (rot.quat_from_rows, list(R)),
            (rot.quat_yaw, q.tolist()), (rot.yaw_quat, [float(v[0])]), (rot.roll_pitch_yaw, q.tolist()),
            (rot.quat_angle, [*q.tolist(), *p.tolist()]),
        ]
    assert pivots == {0, 1, 2, 3}  # Shepperd's four branches
    return cases


def test_every_function_agrees_with_its_uncompiled_self():
    for fn, args in _cases():
        assert bits(fn(*args)) == bits(fn.py_func(*args)), (fn.__name__, args)
    qs = _quats(12, 300)
    out, out_py = np.empty((300, 3)), np.empty((300, 3))
    rot.euler_zyx_rows(qs, out)
    rot.euler_zyx_rows.py_func(qs, out_py)
    assert out.tobytes() == out_py.tobytes()


def test_the_functions_run_with_the_jit_disabled():
    """Under NUMBA_DISABLE_JIT=1 (for debugging) the functions are the Python ones: the
    same bits as compiled."""
    qs = _quats(13, 50).tolist()
    code = (
        "import json, sys\n"
        "from numba import config; assert config.DISABLE_JIT\n"
        "import core.rotations as rot\n"
        "qs = json.loads(sys.stdin.read())\n"
        "out = [[rot.rotation_rows(*q), rot.quat_log(*q), rot.quat_from_rows(*rot.rotation_rows(*q)),"
        " rot.quat_exp(*q[1:]), rot.roll_pitch_yaw(*q)] for q in qs]\n"
        "print(json.dumps([[[float(x).hex() for x in t] for t in row] for row in out]))\n"
    )
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    result = subprocess.run([sys.executable, "-c", code], cwd=REPO, env=env, input=json.dumps(qs),
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr[-3000:]
    compiled = [[list(bits(t)) for t in (rot.rotation_rows(*q), rot.quat_log(*q),
                                         rot.quat_from_rows(*rot.rotation_rows(*q)), rot.quat_exp(*q[1:]),
                                         rot.roll_pitch_yaw(*q))] for q in qs]
    assert json.loads(result.stdout) == compiled
