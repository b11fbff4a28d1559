"""core.pymath.fma: one rounding, the same compiled (the processor's instruction) and
interpreted (exact rational arithmetic). The hypot2 tests are in test_controller_kernels."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from core.pymath import fma


@njit(cache=False)
def _fma_compiled(a, b, c):
    return fma(a, b, c)


def test_fma_rounds_once():
    # (1 + 2^-30)^2 = 1 + 2^-29 + 2^-60: the product rounds the last term away, fma keeps it.
    a = 1.0 + 2.0 ** -30
    assert a * a - (1.0 + 2.0 ** -29) == 0.0
    assert fma(a, a, -(1.0 + 2.0 ** -29)) == 2.0 ** -60 == _fma_compiled(a, a, -(1.0 + 2.0 ** -29))
    assert str(fma(0.0, -1.0, 0.0)) == str(_fma_compiled(0.0, -1.0, 0.0)) == "0.0"  # IEEE's sign of zero
    assert str(fma(-0.0, 1.0, -0.0)) == "-0.0"
    assert fma(1e308, 10.0, -1e308) == math.inf == _fma_compiled(1e308, 10.0, -1e308)  # 9e308 overflows


def test_fma_is_the_same_compiled_and_interpreted():
    rng = np.random.default_rng(0)
    triples = rng.normal(size=(20000, 3)) * np.exp(rng.uniform(-20.0, 20.0, size=(20000, 3)))
    differs = 0
    for a, b, c in triples.tolist():
        got = fma(a, b, c)
        assert got.hex() == _fma_compiled(a, b, c).hex(), (a, b, c)
        differs += got != a * b + c
    assert differs > 100  # the cases where one rounding is not two are exercised
