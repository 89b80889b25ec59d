"""Writing a finished mission to a folder: summary, trace and figures."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from .._io import open_output, write_text
from .mission import MissionResult
from .observers import TRACE_COLUMNS

__all__ = ["write_mission_outputs"]


def _cell(value: object) -> object:
    if value is None:
        return ""
    if isinstance(value, dict):  # the prior's parameters: one JSON cell
        return json.dumps(value, separators=(",", ":"))
    return value


def write_mission_outputs(result: MissionResult, out: Path) -> list[Path]:
    """Write ``summary.json``, ``trace.csv`` and the PNG figures; return the paths written."""
    from ..plotting import plot_class_map, plot_path, plot_scalar_map

    out.mkdir(parents=True, exist_ok=True)
    model = result.posterior.model
    grid = model.grid
    k = model.n_classes
    written = []
    with open_output(out / "trace.csv") as fh:
        w = csv.DictWriter(fh, fieldnames=list(TRACE_COLUMNS))
        w.writeheader()
        for row in result.trace:
            w.writerow({c: _cell(row[c]) for c in TRACE_COLUMNS})
    written.append(out / "trace.csv")
    s = result.summary
    title = f"{s['strategy']} on {s['model'].upper()}, {s['cost_model']} cost model"
    if result.truth is not None:
        written.append(plot_class_map(result.truth, grid, k, out / "truth.png", "truth", mask=model.mask))
    score = f"CES {s['ces']:.2f}, eps/N {s['eps_per_plot']:.2f}" if s["ces"] is not None else ""
    written.append(plot_class_map(result.estimate, grid, k, out / "map.png",
                                  f"estimated map (MPM) - {score}", mask=model.mask))
    uncertainty = np.where(model.mask, 1 - result.posterior.max_marginals(), np.nan)
    written.append(plot_scalar_map(uncertainty, grid, out / "uncertainty.png",
                                   "uncertainty: 1 - max marginal", "1 - max_k P(x_i = k | observations)",
                                   vmin=0.0, vmax=1 - 1 / k))
    background = result.truth if result.truth is not None else result.estimate
    written.append(plot_path(background, grid, k, result.launch, result.path, out / "path.png",
                             f"{title}: {s['observations']} observations, {s['distance_m']:.0f} m",
                             mask=model.mask))
    summary = {k_: (float(v) if isinstance(v, np.floating) else v) for k_, v in s.items()}
    write_text(out / "summary.json", json.dumps(summary, indent=2) + "\n")
    written.append(out / "summary.json")
    return written
