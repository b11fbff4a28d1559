"""What every command line of the project shares: usage errors in one line (exit code 2),
output files checked before any work, a progress bar, and standard output that outlives
its reader (``| head -1``, ``| true``)."""

from __future__ import annotations

import argparse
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
