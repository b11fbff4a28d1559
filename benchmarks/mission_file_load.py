"""Loading many targets: CSV and GeoJSON mission files against the scenario YAML, side by side.

Writes the same n seeded random targets (uniform in a 0.1 deg square at Kaifeng, about
9 x 11 km, geodetic, heights uniform in 0 to ``--max-height-m``; the default 0 puts them
all on the ellipsoid, whose curvature makes their ENU coordinates a thin curved slab) as
CSV (``name,lon,lat,h``), as a GeoJSON FeatureCollection of Points and as a scenario YAML
(flow mappings, the README's layout), then times ``planner.scenario.load_scenario`` on
each in turn, round after round, and prints the times and their ratios to the CSV's.
The YAML is timed at ``--yaml-n`` targets (default: all n) and its time per target scaled
to n, which its linear cost allows. Then times the whole command line ``python -m
planner FILE -a improved_prim`` on each file (the YAML at full size only), in a fresh
process, with its peak resident memory (issue 15's goals at n = 100,000: 15 s from CSV
or GeoJSON, 60 s from YAML, 2 GB).

    python benchmarks/mission_file_load.py [--n 100000] [--yaml-n N] [--max-height-m 0] [--rounds 3]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from planner.scenario import load_scenario

REPO = Path(__file__).resolve().parents[1]
KAIFENG = (114.3194, 34.8249)
SIDE_DEG = 0.1  # about 9 x 11 km


def targets(n: int, seed: int = 13, max_height_m: float = 0.0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    lon = KAIFENG[0] + SIDE_DEG * rng.random(n)
    lat = KAIFENG[1] + SIDE_DEG * rng.random(n)
    h = max_height_m * rng.random(n)
    return np.column_stack([lon, lat, h])


def write_all(folder: Path, t: np.ndarray, yaml_n: int) -> dict[str, Path]:
    csv = folder / "many.csv"
    csv.write_text("name,lon,lat,h\n" + "".join(f"t{i},{lon!r},{lat!r},{h!r}\n" for i, (lon, lat, h) in enumerate(t.tolist())))
    gj = folder / "many.geojson"
    gj.write_text(json.dumps({"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {"name": f"t{i}"}, "geometry": {"type": "Point", "coordinates": p}}
        for i, p in enumerate(t.tolist())]}))
    yml = folder / "many.yaml"
    yml.write_text("targets:\n" + "".join(f"  - {{name: t{i}, lon: {lon!r}, lat: {lat!r}, h: {h!r}}}\n"
                                          for i, (lon, lat, h) in enumerate(t[:yaml_n].tolist())))
    return {"csv": csv, "geojson": gj, "yaml": yml}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=100_000)
    ap.add_argument("--yaml-n", type=int, help="targets in the YAML (default: n)")
    ap.add_argument("--max-height-m", type=float, default=0.0, help="heights uniform in [0, this] (m)")
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    args.yaml_n = args.n if args.yaml_n is None else args.yaml_n
    t = targets(args.n, max_height_m=args.max_height_m)
    with tempfile.TemporaryDirectory() as tmp:
        files = write_all(Path(tmp), t, min(args.yaml_n, args.n))
        best = {k: float("inf") for k in files}
        for _ in range(args.rounds):
            for kind, path in files.items():
                t0 = time.perf_counter()
                s = load_scenario(path)
                best[kind] = min(best[kind], time.perf_counter() - t0)
                assert len(s.targets) == (args.n if kind != "yaml" else min(args.yaml_n, args.n))
        yaml_scaled = best["yaml"] * args.n / min(args.yaml_n, args.n)
        print(f"{args.n} targets, load_scenario, best of {args.rounds} rounds (one shared machine: +-20 %)")
        print(f"{'file':<10} {'time_s':>8} {'x csv':>7}")
        for kind, seconds in (("csv", best["csv"]), ("geojson", best["geojson"]), ("yaml", yaml_scaled)):
            note = f"  (measured {best['yaml']:.2f} s at {min(args.yaml_n, args.n)}, scaled)" if kind == "yaml" and args.yaml_n < args.n else ""
            print(f"{kind:<10} {seconds:8.2f} {seconds / best['csv']:7.1f}{note}")
        print(f"python -m planner FILE -a improved_prim, {args.n} targets, heights 0-{args.max_height_m:g} m "
              "(a fresh process: imports, load, plan, print)")
        for kind in ("csv", "geojson", "yaml") if args.yaml_n >= args.n else ("csv", "geojson"):
            wall, peak_mb = _whole_cli(files[kind])
            print(f"{kind:<10} {wall:8.2f} s, peak {peak_mb:.0f} MB")


def _whole_cli(path: Path) -> tuple[float, float]:
    """Wall time (s) and peak resident memory (MB) of ``python -m planner PATH -a improved_prim``."""
    # The module run as -m runs it, in a process that reports its own peak at exit: Linux's
    # VmHWM (ru_maxrss would count this parent's peak, which a forked child inherits).
    code = ("import runpy, sys\n"
            "try:\n    runpy.run_module('planner', run_name='__main__', alter_sys=True)\n"
            "finally:\n    hwm = [l for l in open('/proc/self/status') if l.startswith('VmHWM:')][0]\n"
            "    print('peak_kb', hwm.split()[1], file=sys.stderr)\n")
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, "-c", code, str(path), "-a", "improved_prim"], cwd=REPO,
                       capture_output=True, text=True)
    wall = time.perf_counter() - t0
    assert p.returncode == 0, p.stderr
    return wall, int(p.stderr.split()[-1]) / 1024.0


if __name__ == "__main__":
    main()
