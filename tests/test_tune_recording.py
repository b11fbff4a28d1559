"""``python -m sim.tune --out``: both step responses recorded, to be overlaid in rerun."""

from __future__ import annotations

import numpy as np
import pyarrow as pa
from rerun.chunk import RrdReader

from sim.recorder import TUNE_TIMELINE
from sim.tune import main


def read_series(path) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Every temporal scalar series of a tuning recording: entity -> (time s, values)."""
    out: dict[str, list] = {}
    texts = {}
    for chunk in RrdReader(str(path)).store().stream():
        rb = chunk.to_record_batch()
        if chunk.is_static:
            if "TextDocument:text" in rb.schema.names:
                texts[chunk.entity_path] = rb.column("TextDocument:text").to_pylist()[-1][0]
            continue
        t = rb.column(TUNE_TIMELINE).cast(pa.int64()).to_numpy() * 1e-9
        y = np.array([v[0] for v in rb.column("Scalars:scalars").to_pylist()])
        out.setdefault(chunk.entity_path, []).append((t, y))
    series = {}
    for entity, parts in out.items():
        t = np.concatenate([p[0] for p in parts])
        y = np.concatenate([p[1] for p in parts])
        order = np.argsort(t, kind="stable")
        series[entity] = (t[order], y[order])
    series["texts"] = texts
    return series


def test_the_recording_overlays_the_linear_and_the_simulated_step(tmp_path, capsys):
    path = tmp_path / "tune.rrd"
    assert main(["--loop", "pitch", "vertical_velocity", "--out", str(path), "--json"]) == 0
    capsys.readouterr()
    data = read_series(path)
    assert "pitch" in data["texts"]["/tune/summary"]
    for loop in ("pitch", "vertical_velocity"):
        t_lin, y_lin = data[f"/tune/{loop}/linear"]
        t_sim, y_sim = data[f"/tune/{loop}/mujoco"]
        _, y_step = data[f"/tune/{loop}/setpoint"]
        step = y_step[0]
        # The prediction is cut where the flight ends, and both start from 0 at the step.
        assert t_lin[0] == 0.0 and t_sim[0] == 0.0 and t_lin[-1] <= t_sim[-1] + 1e-9
        assert y_lin[0] == 0.0 and y_sim[0] == 0.0
        # Both settle on the step, and agree at the linear model's sample instants to
        # 0.2 % of the step (as tests/test_tune_loops.py checks on the report itself).
        assert abs(y_sim[-1] - step) < 0.02 * step
        at = np.searchsorted(t_sim, t_lin - 1e-6)
        assert np.abs(y_sim[at] - y_lin).max() < 2e-3 * step
