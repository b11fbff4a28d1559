"""Python's semantics of scalar arithmetic, for compiled code; and an exact fused multiply-add.

numba compiles ``max``, ``min``, ``numpy.clip`` and ``math.hypot`` to the C library's or
LLVM's versions, which differ from CPython's in the corner cases (signed zeros and NaN
for ``max``/``min``, the last bit for ``hypot`` in about 0.5 % of the arguments). The
functions here give CPython's results in both worlds, so that a kernel run compiled and
the same function run by the interpreter (``NUMBA_DISABLE_JIT=1`` or ``.py_func``) agree
bit for bit.

:func:`fma` is ``a b + c`` rounded once, in both worlds: the processor's instruction in
compiled code, exact rational arithmetic in the interpreter. It reproduces, operation by
operation, what OpenBLAS's kernels compute with fused multiply-adds (``np.linalg.norm``,
a 3x3 ``dgemm``), without calling them.
"""

from __future__ import annotations

import math
import sys
from fractions import Fraction

from llvmlite import ir
from numba import types

from core.jit import njit_cached
from numba.extending import intrinsic, overload

_DBL_MIN = 2.2250738585072014e-308
# Veltkamp's splitting constant for float64, 2^27 + 1 (exact products without an FMA).
_SPLITTER = 134217729.0
# How this interpreter's math.hypot treats two subnormal coordinates (see hypot2).
_HYPOT_RESCALES_SUBNORMALS = sys.version_info >= (3, 12)


@njit_cached()
def py_max(a, b):
    """``max(a, b)`` of Python: ``b`` only if ``b > a`` (signed zeros, NaN as Python)."""
    return b if b > a else a


@njit_cached()
def py_min(a, b):
    """``min(a, b)`` of Python: ``b`` only if ``b < a``."""
    return b if b < a else a


@njit_cached()
def np_clip(x, lo, hi):
    """``np.clip`` of one float: ``min(max(x, lo), hi)`` with numpy's tie rules."""
    if not math.isnan(x):
        x = x if x > lo else lo
    if not math.isnan(x):
        x = x if x < hi else hi
    return x


@njit_cached()
def sign(x):
    """``(x > 0.0) - (x < 0.0)`` as an int."""
    return (1 if x > 0.0 else 0) - (1 if x < 0.0 else 0)


@njit_cached()
def _two_product(a, b):
    """``(p, e)`` with ``p = fl(a b)`` and ``p + e = a b`` exactly (Dekker, Veltkamp split)."""
    p = a * b
    c = _SPLITTER * a
    a1 = c - (c - a)
    a2 = a - a1
    c = _SPLITTER * b
    b1 = c - (c - b)
    b2 = b - b1
    e = a2 * b2 - (((p - a1 * b1) - a2 * b1) - a1 * b2)
    return p, e


@njit_cached()
def _vector_norm2(x, y, mx):
    """CPython's ``vector_norm`` (Modules/mathmodule.c, 3.10 on) for two finite
    non-negative coordinates whose maximum ``mx > 0`` is at least 2^-1024."""
    max_e = math.frexp(mx)[1]
    scale = math.ldexp(1.0, -max_e)
    csum = 1.0
    frac1 = 0.0
    frac2 = 0.0
    for v in (x, y):
        v = v * scale  # lossless scaling
        hi, lo = _two_product(v, v)  # lossless squaring
        s = csum + hi  # dl_fast_sum(csum, hi)
        frac2 += (csum - s) + hi
        csum = s
        frac1 += lo
    h = math.sqrt(csum - 1.0 + (frac1 + frac2))
    hi, lo = _two_product(-h, h)
    s = csum + hi
    frac2 += (csum - s) + hi
    csum = s
    frac1 += lo
    d = csum - 1.0 + (frac1 + frac2)
    h += d / (2.0 * h)  # differential correction
    return h / scale


@njit_cached()
def hypot2(x, y):
    """``math.hypot(x, y)`` as CPython >= 3.10 computes it (its ``vector_norm``), for the
    compiled controller and estimator alike.

    The C library's ``hypot`` (what numba's ``math.hypot`` calls) differs from Python's in
    the last bit for ~0.5 % of arguments; this mirrors CPython's algorithm (lossless
    scaling, exact squares and sums, one differential correction) so that the norm limits
    cut at the same bit. Two subnormal coordinates follow the running interpreter's rule.
    Agreement with the running interpreter is a test of this module.
    """
    x = abs(x)
    y = abs(y)
    mx = 0.0
    if x > mx:
        mx = x
    if y > mx:
        mx = y
    if math.isinf(mx):
        return mx
    if math.isnan(x) or math.isnan(y):
        return math.nan
    if mx == 0.0:
        return mx
    if math.frexp(mx)[1] < -1023:  # both subnormal (ldexp(1, -max_e) would overflow)
        if _HYPOT_RESCALES_SUBNORMALS:  # CPython 3.12 on: into the normal range first
            return _DBL_MIN * _vector_norm2(x / _DBL_MIN, y / _DBL_MIN, mx / _DBL_MIN)
        # CPython 3.10 and 3.11: divide by the maximum, compensated sum, no correction.
        csum = 1.0
        frac = 0.0
        for v in (x, y):
            v = v / mx
            v = v * v
            old = csum
            csum += v
            frac += (old - csum) + v
        return mx * math.sqrt(csum - 1.0 + frac)
    return _vector_norm2(x, y, mx)


def fma(a: float, b: float, c: float) -> float:
    """``a b + c`` rounded once (IEEE 754 fusedMultiplyAdd): exactly, in Python; the
    processor's (LLVM's) instruction in compiled code, which rounds the same."""
    a, b, c = float(a), float(b), float(c)
    if not (math.isfinite(a) and math.isfinite(b) and math.isfinite(c)):
        return a * b + c
    exact = Fraction(a) * Fraction(b) + Fraction(c)
    if exact == 0:
        return a * b + c  # the sign of an exact zero, as IEEE's
    try:
        return float(exact)  # int / int: correctly rounded
    except OverflowError:
        return math.inf if exact > 0 else -math.inf


@intrinsic
def _llvm_fma(typingctx, a, b, c):
    sig = types.float64(types.float64, types.float64, types.float64)

    def codegen(context, builder, signature, args):
        d = ir.DoubleType()
        return builder.call(builder.module.declare_intrinsic("llvm.fma", [d], ir.FunctionType(d, [d, d, d])), args)

    return sig, codegen


@overload(fma)
def _fma_compiled(a, b, c):
    def impl(a, b, c):
        return _llvm_fma(float(a), float(b), float(c))

    return impl
