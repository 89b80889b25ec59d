"""Tables and figures of a campaign, derived from its store: the paper's Tables 1-2 layout
(means per sampled fraction), quality at fixed budgets, Fig. 4 (quality vs distance) and Fig. 5
(one flown path)."""

from __future__ import annotations

import csv
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..grid import FieldGrid
from .campaign import CHECKPOINTS

__all__ = ["checkpoint_rows", "quality_at_budget", "write_report"]

CHECKPOINT_COLUMNS = ("strategy", "model", "field", "sampled_fraction", "observations", "distance_m", "energy_j",
                      "replans", "eps_per_plot", "ces")


def checkpoint_rows(records: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per (mission, checkpoint reached), plus one ``final`` row per mission."""
    rows = []
    for rec in records:
        c = rec["curve"]
        n_plots = int(rec["n_plots"])
        last = len(c["observations"]) - 1
        for f in CHECKPOINTS:
            k = round(f * n_plots)
            if k <= last:
                rows.append(_row(rec, f"{f:.2f}", c, k))
        rows.append(_row(rec, "final", c, last))
    return rows


def _row(rec, fraction, c, k):
    return {"strategy": rec["strategy"], "model": rec["model"], "field": rec["field"],
            "sampled_fraction": fraction, "observations": c["observations"][k],
            "distance_m": c["distance_m"][k], "energy_j": c["energy_j"][k], "replans": c["replans"][k],
            "eps_per_plot": c["eps_per_plot"][k], "ces": c["ces"][k]}


def _mean_se(values: list[float]) -> tuple[float, float]:
    a = np.asarray(values, dtype=float)
    se = float(a.std(ddof=1) / np.sqrt(len(a))) if len(a) > 1 else 0.0
    return float(a.mean()), se


def table_rows(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Means over fields per (model, strategy, checkpoint), with the count of fields and SEs."""
    groups: dict[tuple, list[dict]] = defaultdict(list)
    for r in rows:
        groups[(r["model"], r["strategy"], r["sampled_fraction"])].append(r)
    out = []
    for (model, strategy, frac), rs in sorted(groups.items()):
        ces_m, ces_se = _mean_se([r["ces"] for r in rs])
        eps_m, eps_se = _mean_se([r["eps_per_plot"] for r in rs])
        out.append({"model": model, "strategy": strategy, "sampled_fraction": frac, "fields": len(rs),
                    "eps_per_plot": eps_m, "eps_se": eps_se, "ces": ces_m, "ces_se": ces_se,
                    "distance_m": float(np.mean([r["distance_m"] for r in rs])),
                    "energy_j": float(np.mean([r["energy_j"] for r in rs])),
                    "replans": float(np.mean([r["replans"] for r in rs]))})
    return out


def quality_at_budget(records: Sequence[dict[str, Any]], levels: Sequence[float], key: str) -> list[dict[str, Any]]:
    """CES and eps/N of the map each mission had when it had spent ``level`` of ``key``
    (``distance_m`` or ``energy_j``); a mission that stopped earlier keeps its final map."""
    groups: dict[tuple, list[tuple[float, float]]] = defaultdict(list)
    for rec in records:
        c = rec["curve"]
        spent = np.asarray(c[key])
        for level in levels:
            k = int(np.searchsorted(spent, level + 1e-9, side="right") - 1)
            groups[(rec["model"], rec["strategy"], level)].append((c["ces"][k], c["eps_per_plot"][k]))
    out = []
    for (model, strategy, level), vals in sorted(groups.items()):
        a = np.asarray(vals)
        out.append({"model": model, "strategy": strategy, key.replace("_", " ").split()[0] + "_budget": level,
                    "fields": len(a), "ces": float(a[:, 0].mean()), "eps_per_plot": float(a[:, 1].mean())})
    return out


def _write_csv(path: Path, rows: list[dict[str, Any]], columns: Sequence[str] | None = None) -> None:
    cols = list(columns or (rows[0].keys() if rows else []))
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=cols)
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items() if k in cols})


def _markdown(trows: list[dict[str, Any]], strategies: Sequence[str], unit_energy: bool) -> str:
    lines = []
    for model in sorted({r["model"] for r in trows}):
        lines.append(f"### {model.upper()}\n")
        head = "| sampling |" + "".join(f" {s} eps/N | CES | {'energy kJ' if unit_energy else 'dist m'} | n |"
                                      for s in strategies)
        lines.append(head)
        lines.append("|---|" + "---|---|---|---|" * len(strategies))
        by = {(r["strategy"], r["sampled_fraction"]): r for r in trows if r["model"] == model}
        for frac in [f"{f:.2f}" for f in CHECKPOINTS] + ["final"]:
            cells = []
            for s in strategies:
                r = by.get((s, frac))
                if r is None:
                    cells.append(" - | - | - | 0 |")
                else:
                    spent = r["energy_j"] / 1000 if unit_energy else r["distance_m"]
                    cells.append(f" {r['eps_per_plot']:.3f}±{r['eps_se']:.3f} | {r['ces']:.3f}±{r['ces_se']:.3f} |"
                                 f" {spent:.0f} | {r['fields']} |")
            label = frac if frac == "final" else f"{100 * float(frac):.0f}%"
            lines.append(f"| {label} |" + "".join(cells))
        lines.append("")
    return "\n".join(lines)


def write_report(records: Sequence[dict[str, Any]], out: str | Path, *, strategies: Sequence[str],
                 budget: float, cost_model: str, fields: dict[str, np.ndarray], plot_size: float = 3.0,
                 n_classes: int = 4, noise: float = 0.0) -> list[Path]:
    """Write checkpoints.csv, tables.md/.csv, quality_at_budget.csv and the two figures."""
    out = Path(out)
    rows = checkpoint_rows(records)
    _write_csv(out / "checkpoints.csv", rows, CHECKPOINT_COLUMNS)
    trows = table_rows(rows)
    _write_csv(out / "tables.csv", trows)
    energy = cost_model == "energy"
    camera = f", camera error rate {noise:g}" if noise else ""
    md = [f"# Campaign: {', '.join(sorted(fields))}, {cost_model} cost model, budget {budget:g} "
          f"{'J' if energy else 'm'}{camera}\n",
          "Means over fields per sampled fraction (± standard error); n = fields that reached the row.\n",
          _markdown(trows, strategies, energy)]
    levels = [budget * f for f in (0.25, 0.5, 0.75, 1.0)] if energy else [1000.0, 2000.0, 3000.0, 4500.0]
    qrows = quality_at_budget(records, levels, "energy_j" if energy else "distance_m")
    _write_csv(out / "quality_at_budget.csv", qrows)
    md.append("## Quality at fixed budgets\n")
    md.append("| model | strategy | budget | CES | eps/N |\n|---|---|---|---|---|")
    for q in qrows:
        b = next(v for k, v in q.items() if k.endswith("_budget"))
        md.append(f"| {q['model']} | {q['strategy']} | {b:g} | {q['ces']:.3f} | {q['eps_per_plot']:.3f} |")
    (out / "tables.md").write_text("\n".join(md) + "\n", encoding="utf-8")
    written = [out / n for n in ("checkpoints.csv", "tables.csv", "tables.md", "quality_at_budget.csv")]
    written.append(_figure_quality(records, out / "quality_vs_distance.png", strategies, budget, energy))
    ex = _figure_path(records, out / "path_example.png", fields, plot_size, n_classes, strategies)
    if ex is not None:
        written.append(ex)
    return written


def _figure_quality(records, path: Path, strategies, budget, energy) -> Path:
    from ..plotting import new_figure, save_figure

    key = "energy_j" if energy else "distance_m"
    models = sorted({r["model"] for r in records})
    fig, axes = new_figure((6.5 * len(models), 4.5), ncols=len(models))
    axes = np.atleast_1d(axes)
    top = max(max(r["curve"][key]) for r in records) if records else 1.0
    top = max(top, budget) * 1.05 if np.isfinite(budget) else top * 1.05
    grid = np.linspace(0, top, 300)
    styles = {"replanning": "-", "greedy": ":", "greedy-constrained": "--", "lattice": "-.", "random": (0, (1, 3))}
    for ax, model in zip(axes, models, strict=True):
        for s in strategies:
            recs = [r for r in records if r["model"] == model and r["strategy"] == s]
            if not recs:
                continue
            curves = []
            for r in recs:
                spent = np.asarray(r["curve"][key])
                k = np.searchsorted(spent, grid + 1e-9, side="right") - 1
                curves.append(np.asarray(r["curve"]["ces"])[k])
            ax.plot(grid / (1000 if energy else 1), np.mean(curves, axis=0), linestyle=styles.get(s, "-"),
                    label=f"{s} ({len(recs)} fields)")
        if np.isfinite(budget):
            ax.axvspan(budget / (1000 if energy else 1), top / (1000 if energy else 1), color="0.85",
                       label="beyond the budget")
        ax.set_xlabel("energy spent (kJ)" if energy else "distance flown (m)")
        ax.set_ylabel("CES (fraction of plots correct)")
        ax.set_title(f"{model.upper()}: map quality against flight")
        ax.legend(fontsize=8, loc="lower right")
        ax.grid(alpha=0.3)
    fig.tight_layout()
    return save_figure(fig, path)


def _figure_path(records, path: Path, fields, plot_size, n_classes, strategies) -> Path | None:
    from ..plotting import plot_path

    pick = next((s for s in ("replanning", *strategies) if any(r["strategy"] == s for r in records)), None)
    if pick is None:
        return None
    rec = min((r for r in records if r["strategy"] == pick), key=lambda r: (r["model"], r["field"]))
    truth = fields[rec["model"]][rec["field"]]
    grid = FieldGrid(*truth.shape, plot_size)
    s = rec["summary"]
    return plot_path(truth, grid, n_classes, rec["launch"], rec["path"], path,
                     f"{pick} on {rec['model'].upper()} field {rec['field']}: {s['observations']} observations, "
                     f"{s['distance_m']:.0f} m")
