"""Loading many targets: CSV and GeoJSON mission files against the scenario YAML, side by side.

Writes the same n seeded random targets (uniform in a 10 km square at Kaifeng, geodetic)
as CSV (``name,lon,lat,h``), as a GeoJSON FeatureCollection of Points and as a scenario
YAML (flow mappings, the README's layout), then times ``planner.scenario.load_scenario``
on each in turn, round after round, and prints the times and their ratios to the CSV's.
The YAML is timed at ``--yaml-n`` targets (default 10,000: at 100,000 PyYAML alone takes
about 38 s here) and its time per target scaled to n, which its linear cost allows;
``--yaml-n`` equal to n times it at full size. Also times the whole command line
``python -m planner FILE -a improved_prim`` on the CSV, in a fresh process.

    python benchmarks/mission_file_load.py [--n 100000] [--yaml-n 10000] [--rounds 3]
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


def targets(n: int, seed: int = 13) -> np.ndarray:
    rng = np.random.default_rng(seed)
    lon = KAIFENG[0] + SIDE_DEG * rng.random(n)
    lat = KAIFENG[1] + SIDE_DEG * rng.random(n)
    h = 50.0 * rng.random(n)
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
    ap.add_argument("--yaml-n", type=int, default=10_000)
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    t = targets(args.n)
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
        t0 = time.perf_counter()
        p = subprocess.run([sys.executable, "-m", "planner", str(files["csv"]), "-a", "improved_prim"], cwd=REPO,
                           capture_output=True, text=True)
        wall = time.perf_counter() - t0
        assert p.returncode == 0, p.stderr
        print(f"python -m planner many.csv -a improved_prim: {wall:.2f} s (a fresh process: imports, load, plan, print)")


if __name__ == "__main__":
    main()
