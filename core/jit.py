"""Two pieces of numba plumbing the compiled flight loop needs.

* :func:`njit_cached`: numba's on-disk cache keyed on several source files. numba
  checks only the file a cached function is written in, but the fused loop compiles the
  kernels of other files into itself: changing ``sim/estimation/estimator.py`` alone
  would leave a stale loop in the cache. Here the cache's source stamp is the hash of
  every file listed. It relies on numba's cache classes (``numba.core.caching``); should
  they move, the function is compiled in every process instead (correct, only slower).
* :func:`without_dispatch`: a compiled function called without numba's per-call type
  dispatch, for the flight loop's call from Python (60 times a second of simulated time).
* :func:`cached_on_disk`: whether the first compilation is still to come (the CLIs say
  so, it takes 30-40 s).
* :class:`CompileProgress`: one line that says what numba is compiling, while it does.
* :func:`call_c2`: a call to a C function ``void f(void *, void *)`` at an address held in
  a variable, such as MuJoCo's ``mj_step1(m, d)``. A ctypes function in a compiled
  function would be a dynamic global, which numba refuses to cache; an address passed in
  as data is not.
"""

from __future__ import annotations

import ctypes
import hashlib
import inspect
import os
import pickle
import sys
import time
from collections.abc import Callable
from typing import TextIO
from types import ModuleType

import numba
from llvmlite import ir
from numba import types
from numba.core import event
from numba.extending import intrinsic


def _stamp(files: tuple[str, ...]) -> str:
    digest = hashlib.sha256()
    for path in files:
        with open(path, "rb") as f:
            digest.update(f.read())
    return digest.hexdigest()


def _cache_for(py_func: Callable, files: tuple[str, ...]):
    """A numba FunctionCache whose source stamp covers ``files``."""
    from numba.core import caching

    class Stamped:
        def get_source_stamp(self) -> str:
            return _stamp(files)

    class UserProvided(Stamped, caching.UserProvidedCacheLocator):  # NUMBA_CACHE_DIR, when set
        pass

    class InTree(Stamped, caching.InTreeCacheLocator):
        pass

    class UserWide(Stamped, caching.UserWideCacheLocator):
        pass

    class Impl(caching.CompileResultCacheImpl):
        _locator_classes = [UserProvided, InTree, UserWide]

    class Cache(caching.FunctionCache):
        _impl_class = Impl

        def __init__(self, py_func):
            super().__init__(py_func)
            # An index written by other sources may not even unpickle (its types name a
            # module that has gone), and numba reads it before it compares the stamps:
            # such an index counts as stale, as one with another stamp does.
            cache_file = self._cache_file
            load_index = cache_file._load_index

            def load_index_or_nothing():
                try:
                    return load_index()
                except (ImportError, AttributeError, EOFError, pickle.UnpicklingError):
                    return {}

            cache_file._load_index = load_index_or_nothing

    return Cache(py_func)


def njit_cached(*depends_on: ModuleType, **options) -> Callable:
    """``numba.njit(cache=True, **options)``, the cache also invalidated by the modules
    ``depends_on``."""

    def wrap(py_func: Callable):
        dispatcher = numba.njit(**options)(py_func)
        files = tuple(os.path.abspath(f) for f in (inspect.getfile(py_func), *(m.__file__ for m in depends_on)))
        try:
            dispatcher._cache = _cache_for(dispatcher.py_func, files)
        except (AttributeError, ImportError, TypeError, RuntimeError):
            pass  # numba's cache classes moved: no disk cache for this function
        return dispatcher

    return wrap


def without_dispatch(dispatcher, *args):
    """Call a compiled function and return ``(result, fast)``: ``fast`` calls the same
    compiled code for arguments of the same types as ``args`` without numba's type
    dispatch (which costs ~0.1 us per array argument, ~8 us for the flight loop's call).
    ``fast`` is the dispatcher itself where that is not possible (numba's internals moved,
    or more than one compiled signature)."""
    result = dispatcher(*args)
    try:
        (signature,) = dispatcher.signatures
        fast = dispatcher.overloads[signature].entry_point
    except (AttributeError, KeyError, ValueError):
        fast = dispatcher
    return result, fast


def cached_on_disk(dispatcher) -> bool:
    """Whether a cached function's disk cache has an index (it was compiled once since its
    sources last changed, as far as can be told without loading it); False if unknown."""
    try:
        return os.path.exists(dispatcher._cache._cache_file._index_path)
    except AttributeError:
        return False


class CompileProgress(event.Listener):
    """Say, on one line, what numba compiles while the ``with`` block runs: the function
    being compiled, how many so far, the time taken against the time expected.

    On a terminal the line is rewritten in place; elsewhere (a log, CI) it is printed
    once at the start and completed at the end, so that it stays one line.

    Args:
        what: what is being built, for the line (``"the flight engine"``).
        expected_s: about how long it takes, s (said on the line).
        prefix: the program's name, first on the line.
        stream: where the line goes (standard error by default).
    """

    def __init__(self, what: str, expected_s: float, prefix: str, stream: TextIO | None = None) -> None:
        self.what, self.expected_s, self.prefix = what, expected_s, prefix
        self.stream = stream if stream is not None else sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.count = 0
        self._t0 = 0.0

    def _head(self) -> str:
        return (f"{self.prefix}: compiling {self.what} with numba (once after installing, "
                f"about {self.expected_s:.0f} s)")

    def on_start(self, ev) -> None:
        self.count += 1
        if self.tty:
            dispatcher = ev.data.get("dispatcher") if isinstance(ev.data, dict) else None
            name = getattr(getattr(dispatcher, "py_func", None), "__qualname__", "")
            module = getattr(getattr(dispatcher, "py_func", None), "__module__", "")
            line = f"{self._head()}: {time.perf_counter() - self._t0:4.0f} s, {self.count:3d} functions, {module}.{name}"
            self.stream.write("\r" + line[:150].ljust(150))
            self.stream.flush()

    def on_end(self, ev) -> None:
        pass

    def __enter__(self) -> CompileProgress:
        self._t0 = time.perf_counter()
        if not self.tty:
            self.stream.write(self._head() + ": ")
            self.stream.flush()
        event.register("numba:compile", self)
        return self

    def __exit__(self, *exc) -> None:
        event.unregister("numba:compile", self)
        done = f"{self.count} functions in {time.perf_counter() - self._t0:.1f} s"
        if self.tty:
            self.stream.write("\r" + f"{self._head()}: {done}".ljust(150) + "\n")
        else:
            self.stream.write(done + "\n")
        self.stream.flush()


def _call_c2_interpreted(address: int, a: int, b: int) -> None:
    """:func:`call_c2` in the interpreter (``NUMBA_DISABLE_JIT=1``): through ctypes."""
    ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_void_p)(int(address))(int(a), int(b))


@intrinsic
def _call_c2_compiled(typingctx, address, a, b):
    """``((void (*)(void *, void *)) address)(a, b)``: all three are int64 (addresses)."""
    sig = types.void(types.int64, types.int64, types.int64)

    def codegen(context, builder, signature, args):
        fn_address, a_address, b_address = args
        pointer = ir.IntType(8).as_pointer()
        fn_type = ir.FunctionType(ir.VoidType(), [pointer, pointer])
        fn = builder.inttoptr(fn_address, fn_type.as_pointer())
        builder.call(fn, [builder.inttoptr(a_address, pointer), builder.inttoptr(b_address, pointer)])
        return context.get_dummy_value()

    return sig, codegen


# An intrinsic exists only in compiled code: with the JIT disabled the same call goes through ctypes.
call_c2 = _call_c2_interpreted if numba.config.DISABLE_JIT else _call_c2_compiled
