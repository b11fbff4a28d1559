"""What every command line of the project shares: usage errors in one line (exit code 2),
output files checked before any work, a progress bar, and standard output and standard
error that outlive their readers (``| head -1``, ``| true``, ``2>&-``)."""

from __future__ import annotations

import argparse
import io
import math
import os
import signal
import sys
import time
from collections.abc import Callable
from pathlib import Path

EXIT_USAGE = 2
# 128 + the signal's number: what the shell reports of a process the signal ended.
EXIT_SIGINT = 128 + int(signal.SIGINT)
EXIT_SIGTERM = 128 + int(signal.SIGTERM)
EXIT_SIGPIPE = 128 + int(signal.SIGPIPE)  # a writer whose reader has gone


class OneLineParser(argparse.ArgumentParser):
    """An argument parser whose usage errors are one line on stderr and exit code 2."""

    def error(self, message: str):  # noqa: D401 - argparse's signature
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


def usage_error(prog: str, message: str) -> int:
    """Print ``prog: error: message`` on stderr; return ``EXIT_USAGE``."""
    print(f"{prog}: error: {message}", file=sys.stderr)
    return EXIT_USAGE


def integer_in(lo: int, hi: int) -> Callable[[str], int]:
    """An argparse ``type``: an integer in ``[lo, hi]``."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f"expected an integer in [{lo}, {hi}], got {text!r}")
        return value
    return parse


def unwritable(*outputs: tuple[str | Path | None, str]) -> str | None:
    """The first of ``(path, option)`` (None paths skipped) that cannot be written, as one
    line; None when all can. A file that does not exist yet is created and removed again:
    only that finds a directory that exists but takes no files (``/proc``, a read-only mount)."""
    for path, what in ((Path(name), what) for name, what in outputs if name is not None):
        if path.is_dir():
            return f"{what} {path}: is a directory"
        if not path.parent.is_dir():
            return f"{what} {path}: directory {path.parent} does not exist"
        try:
            if not path.exists():
                path.touch(exist_ok=False)
                path.unlink()
            elif not os.access(path, os.W_OK):
                raise PermissionError("permission denied")
        except OSError as err:
            return f"{what} {path}: cannot write ({err.strerror or err})"
    return None


class Stdout:
    """Standard output whose reader may go away (``| head -1``): from then on what is
    printed is dropped, quietly, and :meth:`status` makes a success ``EXIT_SIGPIPE``; the
    program itself goes on (``python -m sim.run`` finishes the flight and its files)."""

    def __init__(self) -> None:
        self.gone = False

    def print(self, text: str) -> None:
        if self.gone:
            return
        try:
            print(text, flush=True)
        except BrokenPipeError:
            self.gone = True
            # Python's recipe (the signal module's "Note on SIGPIPE"): the descriptor then
            # points at /dev/null, so that the interpreter's last flush does not fail again.
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())

    def status(self, code: int) -> int:
        """``code``, but ``EXIT_SIGPIPE`` for a success whose output was cut short (a
        failure's own code says more, and is kept)."""
        return EXIT_SIGPIPE if self.gone and code == 0 else code


def survive_closed_stderr() -> None:
    """Make this process's standard error outlive its reader; call it first thing in a
    command line's ``__main__``.

    Diagnostics (errors, notes, the progress bar, warnings) are then dropped, quietly,
    once standard error cannot be written (a pipe whose reader has gone, ``2>&-``), and
    the program goes on with its exit status unchanged: an error still exits 2, a flight
    still writes its files. Without this, the first such write raises ``BrokenPipeError``,
    and so does printing its traceback ("Exception ignored ... BrokenPipeError": exit 1).

    A descriptor the shell closed (``1>&-``, ``2>&-``) is opened on /dev/null first, so
    that the next file opened does not become descriptor 2 and take what C libraries
    (MuJoCo) write to their stderr; Python then has no ``sys.stderr`` (None), and
    ``print(..., file=None)`` would write to standard output instead.
    """
    for fd in (1, 2):
        try:
            os.fstat(fd)
        except OSError:
            null = os.open(os.devnull, os.O_WRONLY)  # the lowest free descriptor: fd itself
            if null != fd:
                os.dup2(null, fd)
                os.close(null)
    if sys.stdout is None:
        sys.stdout = open(os.devnull, "w", encoding="utf-8")
    if sys.stderr is None:
        sys.stderr = open(os.devnull, "w", encoding="utf-8")
    if not isinstance(sys.stderr, _Diagnostics):
        sys.stderr = _Diagnostics(sys.stderr)


class _Diagnostics(io.TextIOBase):
    """``sys.stderr`` that, when a write or flush fails (``OSError``: the reader has
    gone, the disk is full), points descriptor 2 at /dev/null, as :class:`Stdout` does
    for descriptor 1, and carries on: what the stream still buffers, and all that
    follows, goes there, and the interpreter's last flush at exit succeeds."""

    def __init__(self, stream) -> None:
        super().__init__()
        self._stream = stream

    def write(self, text: str) -> int:
        try:
            return self._stream.write(text)
        except OSError:
            self._lost()
            return len(text)

    def flush(self) -> None:
        try:
            self._stream.flush()
        except OSError:
            self._lost()

    def _lost(self) -> None:
        null = os.open(os.devnull, os.O_WRONLY)
        try:
            os.dup2(null, self._stream.fileno())
        except (OSError, ValueError, io.UnsupportedOperation):
            pass  # not a descriptor (a test's capture): nothing holds the bytes
        finally:
            os.close(null)

    def fileno(self) -> int:
        return self._stream.fileno()

    def isatty(self) -> bool:
        return self._stream.isatty()

    def writable(self) -> bool:
        return True

    @property
    def encoding(self) -> str:
        return self._stream.encoding

    @property
    def errors(self) -> str | None:
        return getattr(self._stream, "errors", None)


class ProgressBar:
    """A one-line progress bar, redrawn in place on a terminal at most every ``redraw_s`` of wall time."""

    WIDTH = 30

    def __init__(self, stream, redraw_s: float = 0.2) -> None:
        self.stream, self.redraw_s = stream, redraw_s
        self.wall0 = time.perf_counter()
        self._last = -math.inf
        self._drawn = False

    def draw(self, fraction: float, text: str, force: bool = False) -> None:
        """Draw the bar ``fraction`` (0 to 1) full, then ``text``; ``force`` draws it however recent the last."""
        now = time.perf_counter()
        if now - self._last < self.redraw_s and not force:
            return
        self._last = now
        filled = int(round(min(max(fraction, 0.0), 1.0) * self.WIDTH))
        self.stream.write(f"\r[{'#' * filled}{'.' * (self.WIDTH - filled)}] {text} ")
        self.stream.flush()
        self._drawn = True

    def clear(self) -> None:
        if self._drawn:
            self.stream.write("\r" + " " * (self.WIDTH + 60) + "\r")
            self.stream.flush()
