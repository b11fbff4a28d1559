"""core.jit: the disk cache keyed on several files, the dispatch-free call.

The cache test compiles in fresh interpreters (the disk cache is what is under test), in
a temporary package, so it never touches the project's own cache.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
from numba import njit

from core.jit import cached_on_disk, njit_cached, without_dispatch

REPO = Path(__file__).resolve().parents[1]

DEP = """
from numba import njit

@njit(cache=True)
def gain():
    return {value}
"""

FUSED = """
import dep
from core.jit import njit_cached

@njit_cached(dep)
def fused(x):
    return dep.gain() * x
"""

PLAIN = """
import dep
from numba import njit

@njit(cache=True)
def fused(x):
    return dep.gain() * x
"""

CALL = """
import sys
sys.path.insert(0, {folder!r})
from core.jit import cached_on_disk
import {module} as m
print(cached_on_disk(m.fused), m.fused(2.0), cached_on_disk(m.fused))
"""


def _call(folder: Path, module: str) -> list[str]:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]))
    env.pop("NUMBA_CACHE_DIR", None)
    out = subprocess.run([sys.executable, "-c", CALL.format(folder=str(folder), module=module)], env=env,
                         capture_output=True, text=True, timeout=300, check=True)
    return out.stdout.split()


def test_a_fused_kernel_is_recompiled_when_a_file_it_compiles_in_changes(tmp_path: Path) -> None:
    (tmp_path / "dep.py").write_text(DEP.format(value=3.0))
    (tmp_path / "fused_mod.py").write_text(FUSED)
    # First process: compiles and writes the cache; second: loads it.
    assert _call(tmp_path, "fused_mod") == ["False", "6.0", "True"]
    assert _call(tmp_path, "fused_mod") == ["True", "6.0", "True"]
    # The dependency changes (the fused module does not): the cache must not be used.
    (tmp_path / "dep.py").write_text(DEP.format(value=5.0))
    assert _call(tmp_path, "fused_mod")[1] == "10.0"


def test_without_dispatch_calls_the_same_compiled_code() -> None:
    @njit
    def axpy(a, x, y, out):
        for i in range(x.shape[0]):
            out[i] = a * x[i] + y[i]
        return out.sum()

    x, y, out = np.arange(4.0), np.ones(4), np.zeros(4)
    first, fast = without_dispatch(axpy, 2.0, x, y, out)
    assert first == 16.0 and fast is not axpy  # the entry point, not the dispatcher
    out[:] = 0.0
    assert fast(3.0, x, y, out) == 22.0 and out.tolist() == [1.0, 4.0, 7.0, 10.0]


def test_without_dispatch_falls_back_to_the_dispatcher_with_several_signatures() -> None:
    @njit
    def twice(x):
        return 2 * x

    twice(1)  # an int signature first
    result, fast = without_dispatch(twice, 1.5)
    assert result == 3.0 and fast is twice


def test_a_function_never_cached_is_reported_as_such(tmp_path: Path) -> None:
    (tmp_path / "dep.py").write_text(DEP.format(value=1.0))
    (tmp_path / "plain_mod.py").write_text(PLAIN)
    sys.path.insert(0, str(tmp_path))
    try:
        import plain_mod  # noqa: PLC0415 - a module of the temporary package

        assert not cached_on_disk(plain_mod.fused)  # numba's own cache: no index before a call
        assert not cached_on_disk(njit_cached()(lambda x: x))  # never compiled
    finally:
        sys.path.remove(str(tmp_path))
        sys.modules.pop("plain_mod", None)
        sys.modules.pop("dep", None)
