"""What every command line of the project shares: usage errors in one line, exit code 2."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

EXIT_USAGE = 2


class OneLineParser(argparse.ArgumentParser):
    """An argument parser whose usage errors are one line on stderr and exit code 2."""

    def error(self, message: str):  # noqa: D401 - argparse's signature
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


def usage_error(prog: str, message: str) -> int:
    """Print ``prog: error: message`` on stderr; return ``EXIT_USAGE``."""
    print(f"{prog}: error: {message}", file=sys.stderr)
    return EXIT_USAGE


def writable_problem(path: Path, what: str) -> str | None:
    """A one-line problem if an output file cannot be written at ``path``, else None."""
    if path.is_dir():
        return f"{what} {path}: is a directory"
    if not path.parent.is_dir():
        return f"{what} {path}: directory {path.parent} does not exist"
    return None
