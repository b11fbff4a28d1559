"""Reading the TSPLIB instances of ``tests/data/tsplib`` and measuring tours in their metrics.

Shared by ``tests/test_tsplib.py`` and ``benchmarks/tsp_quality.py``. The metrics follow the
TSPLIB95 documentation (section 2, and its reference code for ``GEO``); the optima are the
table in ``tests/data/tsplib/README.md``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

DATA = Path(__file__).resolve().parent / "data" / "tsplib"


@dataclass(frozen=True)
class Instance:
    name: str
    metric: str  # EUC_2D, ATT or GEO
    coords: np.ndarray  # (n, 2), as in the file
    optimum: int  # published optimal closed-tour length, in the metric

    @property
    def n(self) -> int:
        return len(self.coords)

    def matrix(self) -> np.ndarray:
        """The ``(n, n)`` integer distances of the instance's metric, as float64."""
        d = self.distances(self.coords[:, None, :], self.coords[None, :, :])
        np.fill_diagonal(d, 0.0)
        return d

    def distances(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """The metric's integer distances between coordinate arrays ``a`` and ``b``
        (``(..., 2)``, broadcast), as float64."""
        if self.metric == "GEO":
            # DDD.MM: degrees, then minutes; PI as TSPLIB's reference code writes it.
            def radians(c):
                deg = np.trunc(c)
                return 3.141592 * (deg + 5.0 * (c - deg) / 3.0) / 180.0

            ra, rb = radians(a), radians(b)
            q1 = np.cos(ra[..., 1] - rb[..., 1])
            q2 = np.cos(ra[..., 0] - rb[..., 0])
            q3 = np.cos(ra[..., 0] + rb[..., 0])
            arg = np.clip(0.5 * ((1.0 + q1) * q2 - (1.0 - q1) * q3), -1.0, 1.0)
            return np.trunc(6378.388 * np.arccos(arg) + 1.0)  # TSPLIB's d(i, i) is 0: see matrix
        sq = (a[..., 0] - b[..., 0]) ** 2 + (a[..., 1] - b[..., 1]) ** 2
        if self.metric == "ATT":
            r = np.sqrt(sq / 10.0)
            t = np.floor(r + 0.5)
            return np.where(t < r, t + 1.0, t)
        return np.floor(np.sqrt(sq) + 0.5)  # EUC_2D: nint

    def tour_length(self, order, matrix: np.ndarray | None = None) -> int:
        """Length of the closed tour ``order`` in the instance's metric (from ``matrix``
        where given, else edge by edge: no ``n x n`` matrix)."""
        o = np.asarray(order)
        nxt = np.roll(o, -1)
        if matrix is not None:
            return int(matrix[o, nxt].sum())
        return int(self.distances(self.coords[o], self.coords[nxt]).sum())


def optima() -> dict[str, int]:
    """The published optima of the README's table."""
    rows = re.findall(r"^\| (\w+) \| \d+ \| \w+ \| (\d+) \|", (DATA / "README.md").read_text(), re.M)
    return {name: int(opt) for name, opt in rows}


def load(name: str) -> Instance:
    """One instance of ``tests/data/tsplib``, by name."""
    text = (DATA / f"{name}.tsp").read_text()
    metric = re.search(r"EDGE_WEIGHT_TYPE\s*:\s*(\w+)", text).group(1)
    body = text.split("NODE_COORD_SECTION", 1)[1]
    rows = [line.split() for line in body.splitlines() if line.strip() and line.strip() != "EOF"]
    coords = np.array([[float(r[1]), float(r[2])] for r in rows])
    dim = int(re.search(r"DIMENSION\s*:\s*(\d+)", text).group(1))
    assert len(coords) == dim, f"{name}: {len(coords)} coordinates, DIMENSION {dim}"
    return Instance(name, metric, coords, optima()[name])


def load_tour(name: str) -> np.ndarray:
    """A published optimal tour ``{name}.opt.tour`` of ``tests/data/tsplib``, 0-based.

    Reads the TOUR_SECTION's city numbers (up to ``-1``). One copy (see the README) leaves
    out the tour's first city, 1: it is put back where it is missing.
    """
    text = (DATA / f"{name}.opt.tour").read_text()
    body = text.split("TOUR_SECTION", 1)[-1].split()
    cities = [int(c) for c in body[: body.index("-1")] if c.lstrip("-").isdigit()] if "-1" in body else [
        int(c) for c in body if c.isdigit()]
    if 1 not in cities:
        cities.insert(0, 1)
    return np.array(cities) - 1
