"""Tables and figures of a campaign, derived from its store.

Two kinds of table, overall (one per prior) and, when asked, per field:

* **fixed budgets** (``quality_at_budget.csv``): the map each strategy ends with at each budget.
  With several budgets every row is the final map of missions flown with that budget; with one,
  the rows are read off its missions' curves at 25, 50, 75 and 100 % of it. Beside each
  strategy's CES: the two baselines drawn from the same photos (nearest-neighbour
  interpolation, commonest class; :mod:`fieldscout.baselines`), the paired difference against
  the reference systematic design (``lattice``) and against its own nearest-neighbour map, each
  ± its standard error.
* **by sampled fraction** (``tables.csv``, the paper's Tables 1-2 layout): means per 5 % of the
  field sampled, with the baselines' CES beside.

Units of the means and standard errors: overall, the fields (each field's launch points averaged
first: launches of one field are not independent samples); per field, its launch points. ``n``
counts the units that reached a row.
"""

from __future__ import annotations

import csv
from collections import defaultdict
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from .._io import open_output, write_text
from ..fields import TruthFields
from ..grid import FieldGrid
from ..strategies import parse_strategy_spec
from .campaign import CHECKPOINTS, campaign_fields

__all__ = ["checkpoint_rows", "quality_at_budget", "reference_strategy", "table_rows", "write_report"]

CHECKPOINT_COLUMNS = ("strategy", "model", "field_set", "field", "launch", "budget", "sampled_fraction",
                      "observations", "distance_m", "energy_j", "replans", "eps_per_plot", "ces", "commonest_ces",
                      "nn_ces")
TABLE_COLUMNS = ("scope", "model", "strategy", "budget", "sampled_fraction", "n", "eps_per_plot", "eps_se", "ces",
                 "ces_se", "commonest_ces", "nn_ces", "distance_m", "energy_j", "replans")
BUDGET_COLUMNS = ("scope", "model", "budget", "read_off", "strategy", "n", "ces", "ces_se", "eps_per_plot",
                  "nn_ces", "commonest_ces", "distance_m", "energy_j", "reference", "vs_reference",
                  "vs_reference_se", "minus_nn", "minus_nn_se")
OVERALL = "overall"
#: Fractions of a single budget at which its missions' curves are read.
READ_OFF = (0.25, 0.5, 0.75, 1.0)


def _scope(rec: Mapping[str, Any]) -> str:
    return f"{rec['field_set']}[{rec['field']}]"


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


def _row(rec: Mapping[str, Any], fraction: str, c: Mapping[str, list], k: int) -> dict[str, Any]:
    return {"strategy": rec["strategy"], "model": rec["model"], "field_set": rec["field_set"], "field": rec["field"],
            "launch": rec["launch"], "budget": rec["budget"], "sampled_fraction": fraction,
            "observations": c["observations"][k], "distance_m": c["distance_m"][k], "energy_j": c["energy_j"][k],
            "replans": c["replans"][k], "eps_per_plot": c["eps_per_plot"][k], "ces": c["ces"][k],
            "commonest_ces": c["commonest_ces"][k], "nn_ces": c["nn_ces"][k]}


def _mean_se(values: Sequence[float | None]) -> tuple[float | None, float | None]:
    a = np.asarray([v for v in values if v is not None], dtype=float)
    if a.size == 0:
        return None, None
    se = float(a.std(ddof=1) / np.sqrt(a.size)) if a.size > 1 else None
    return float(a.mean()), se


def _over_units(items: Sequence[tuple[Any, Mapping[str, Any]]], keys: Sequence[str]) -> tuple[int, dict]:
    """Average ``keys`` per unit first (``items``: (unit, values)), then over units: (n, {key: (mean, se)})."""
    per_unit: dict[Any, list[Mapping[str, Any]]] = defaultdict(list)
    for unit, vals in items:
        per_unit[unit].append(vals)
    means: dict[str, list[float | None]] = {k: [] for k in keys}
    for unit_vals in per_unit.values():
        for k in keys:
            m, _ = _mean_se([v[k] for v in unit_vals])
            means[k].append(m)
    return len(per_unit), {k: _mean_se(means[k]) for k in keys}


def table_rows(rows: Sequence[dict[str, Any]], *, by_field: bool = False) -> list[dict[str, Any]]:
    """Means per (model, strategy, budget, sampled fraction): overall (units: fields) and, with
    ``by_field``, per field (units: launch points)."""
    keys = ("eps_per_plot", "ces", "commonest_ces", "nn_ces", "distance_m", "energy_j", "replans")
    groups: dict[tuple, list[tuple[Any, dict]]] = defaultdict(list)
    for r in rows:
        base = (r["model"], r["strategy"], float(r["budget"]), r["sampled_fraction"])
        groups[(OVERALL, *base)].append(((r["field_set"], r["field"]), r))
        if by_field:
            groups[(_scope(r), *base)].append((r["launch"], r))
    out = []
    for (scope, model, strategy, budget, frac), items in sorted(groups.items(), key=_group_order):
        n, s = _over_units(items, keys)
        out.append({"scope": scope, "model": model, "strategy": strategy, "budget": budget,
                    "sampled_fraction": frac, "n": n, "eps_per_plot": s["eps_per_plot"][0],
                    "eps_se": s["eps_per_plot"][1], "ces": s["ces"][0], "ces_se": s["ces"][1],
                    "commonest_ces": s["commonest_ces"][0], "nn_ces": s["nn_ces"][0],
                    "distance_m": s["distance_m"][0], "energy_j": s["energy_j"][0], "replans": s["replans"][0]})
    return out


def _group_order(item: tuple[tuple, Any]) -> tuple:
    scope = item[0][0]
    return (scope != OVERALL, scope, *item[0][1:])


def reference_strategy(strategies: Sequence[str]) -> str | None:
    """The design the paired differences are taken against: ``lattice`` (the best systematic
    design for the budget) if flown, else the first lattice spec, else none."""
    if "lattice" in strategies:
        return "lattice"
    return next((s for s in strategies if parse_strategy_spec(s)[0] == "lattice"), None)


def _at(curve: Mapping[str, list], key: str, level: float) -> int:
    spent = np.asarray(curve[key], dtype=float)
    return int(np.searchsorted(spent, level + 1e-9, side="right") - 1)


def quality_at_budget(records: Sequence[dict[str, Any]], *, reference: str | None = None,
                      by_field: bool = False, strategies: Sequence[str] | None = None) -> list[dict[str, Any]]:
    """The fixed-budget rows (module docstring): per (scope, model, budget, strategy).

    Parameters
    ----------
    records : campaign records
    reference : str, optional
        Strategy spec the paired differences ``vs_reference`` are taken against (default:
        :func:`reference_strategy` of the strategies present).
    by_field : bool
        Add per-field rows (units: launch points) to the overall ones (units: fields).
    strategies : sequence of str, optional
        Row order (default: as the records come).
    """
    present = list(dict.fromkeys(r["strategy"] for r in records))
    strategies = [s for s in strategies if s in present] + [s for s in present if s not in strategies] \
        if strategies is not None else present
    reference = reference_strategy(strategies) if reference is None else reference
    budgets = sorted({float(r["budget"]) for r in records})
    read_off = len(budgets) == 1
    # one entry per (mission, level): its map's quality then
    entries: dict[tuple, dict[str, Any]] = {}
    for rec in records:
        c = rec["curve"]
        key = "energy_j" if rec["summary"].get("cost_model") == "energy" else "distance_m"
        levels = [float(rec["budget"]) * f for f in READ_OFF] if read_off else [float(rec["budget"])]
        for level in levels:
            k = _at(c, key, level) if read_off else len(c["ces"]) - 1
            entries[(rec["model"], rec["field_set"], rec["field"], rec["launch"], level, rec["strategy"])] = {
                "ces": c["ces"][k], "eps_per_plot": c["eps_per_plot"][k], "nn_ces": c["nn_ces"][k],
                "commonest_ces": c["commonest_ces"][k], "distance_m": c["distance_m"][k], "energy_j": c["energy_j"][k],
                "minus_nn": None if c["nn_ces"][k] is None else c["ces"][k] - c["nn_ces"][k]}
    for (model, fs_, f, la, level, _strategy), e in entries.items():
        ref = entries.get((model, fs_, f, la, level, reference)) if reference else None
        e["vs_reference"] = None if ref is None else e["ces"] - ref["ces"]
    keys = ("ces", "eps_per_plot", "nn_ces", "commonest_ces", "distance_m", "energy_j", "vs_reference", "minus_nn")
    groups: dict[tuple, list[tuple[Any, dict]]] = defaultdict(list)
    for (model, fs_, f, la, level, strategy), e in entries.items():
        groups[(OVERALL, model, level, strategy)].append(((fs_, f), e))
        if by_field:
            groups[(f"{fs_}[{f}]", model, level, strategy)].append((la, e))
    order = {s: i for i, s in enumerate(strategies)}
    out = []
    for (scope, model, level, strategy), items in sorted(
            groups.items(), key=lambda it: (it[0][0] != OVERALL, it[0][0], it[0][1], it[0][2], order[it[0][3]])):
        n, s = _over_units(items, keys)
        out.append({"scope": scope, "model": model, "budget": level, "read_off": read_off, "strategy": strategy,
                    "n": n, "ces": s["ces"][0], "ces_se": s["ces"][1], "eps_per_plot": s["eps_per_plot"][0],
                    "nn_ces": s["nn_ces"][0], "commonest_ces": s["commonest_ces"][0],
                    "distance_m": s["distance_m"][0], "energy_j": s["energy_j"][0],
                    "reference": reference if strategy != reference else None,
                    "vs_reference": s["vs_reference"][0] if strategy != reference else None,
                    "vs_reference_se": s["vs_reference"][1] if strategy != reference else None,
                    "minus_nn": s["minus_nn"][0], "minus_nn_se": s["minus_nn"][1]})
    return out


def _field_rows(records: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per field: its grid, K, plots inside, the true-commonest reference, launch plots."""
    seen: dict[tuple, dict[str, Any]] = {}
    for rec in records:
        k = (rec["field_set"], rec["field"])
        row = seen.setdefault(k, {"field_set": rec["field_set"], "field": rec["field"], "rows": rec["grid"][0],
                                  "cols": rec["grid"][1], "n_classes": rec["n_classes"], "plots_inside": rec["n_plots"],
                                  "true_commonest_ces": rec["true_commonest_ces"], "launch_plots": {}})
        row["launch_plots"][int(rec["launch"])] = int(rec["launch_plot"])
    out = []
    for k in sorted(seen):
        row = dict(seen[k])
        row["launch_plots"] = " ".join(str(row["launch_plots"][i]) for i in sorted(row["launch_plots"]))
        out.append(row)
    return out


# ------------------------------------------------------------------ writing
def _fmt(v: Any) -> Any:
    if v is None:
        return ""
    if isinstance(v, float):
        return f"{v:.6g}"
    return v


def _write_csv(path: Path, rows: Sequence[dict[str, Any]], columns: Sequence[str]) -> Path:
    with open_output(path, "w") as fh:
        w = csv.DictWriter(fh, fieldnames=list(columns), extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: _fmt(r.get(k)) for k in columns})
    return path


def _num(v: float | None, digits: int = 3) -> str:
    return "-" if v is None else f"{v:.{digits}f}"


def _pm(v: float | None, se: float | None, digits: int = 3, sign: bool = False) -> str:
    if v is None:
        return "-"
    text = f"{v:+.{digits}f}" if sign else f"{v:.{digits}f}"
    return text if se is None else f"{text} ± {se:.{digits}f}"


def _model_title(model: str, records: Sequence[dict[str, Any]]) -> str:
    sampled = all(r["field_set"] == model for r in records if r["model"] == model)
    return model.upper() if sampled else f"{model.upper()} prior"


def _budget_md(qrows: Sequence[dict[str, Any]], scope: str, model: str, unit: str) -> list[str]:
    rows = [q for q in qrows if q["scope"] == scope and q["model"] == model]
    if not rows:
        return []
    ref = next((q["reference"] for q in rows if q["reference"]), None)
    lines = [f"| budget {unit} | strategy | n | CES | NN CES | commonest CES | eps/N | "
             f"{'energy kJ' if unit == 'J' else 'dist m'} | Δ CES vs {ref or 'lattice'} | CES − NN |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for q in rows:
        spent = q["energy_j"] / 1000 if unit == "J" else q["distance_m"]
        lines.append(f"| {q['budget']:g} | {q['strategy']} | {q['n']} | {_pm(q['ces'], q['ces_se'])} | "
                     f"{_num(q['nn_ces'])} | {_num(q['commonest_ces'])} | {_num(q['eps_per_plot'])} | "
                     f"{_num(spent, 0)} | {_pm(q['vs_reference'], q['vs_reference_se'], sign=True)} | "
                     f"{_pm(q['minus_nn'], q['minus_nn_se'], sign=True)} |")
    return lines


def _fraction_md(trows: Sequence[dict[str, Any]], scope: str, model: str, budget: float,
                 strategies: Sequence[str], unit: str) -> list[str]:
    by = {(r["strategy"], r["sampled_fraction"]): r for r in trows
          if r["scope"] == scope and r["model"] == model and r["budget"] == budget}
    if not by:
        return []
    spent_h = "energy kJ" if unit == "J" else "dist m"
    lines = ["| sampling |" + "".join(f" {s} eps/N | CES | NN | commonest | {spent_h} | n |" for s in strategies),
             "|---|" + "---|---|---|---|---|---|" * len(strategies)]
    fracs = [f"{f:.2f}" for f in CHECKPOINTS]
    # rows past the largest fraction any strategy's missions reached would be dashes only
    reached = [f for f in fracs if any((s, f) in by for s in strategies)]
    shown = fracs[:fracs.index(reached[-1]) + 1] if reached else []
    for frac in [*shown, "final"]:
        cells = []
        for s in strategies:
            r = by.get((s, frac))
            if r is None:
                cells.append(" - | - | - | - | - | 0 |")
                continue
            spent = r["energy_j"] / 1000 if unit == "J" else r["distance_m"]
            cells.append(f" {_pm(r['eps_per_plot'], r['eps_se'])} | {_pm(r['ces'], r['ces_se'])} | "
                         f"{_num(r['nn_ces'])} | {_num(r['commonest_ces'])} | {_num(spent, 0)} | {r['n']} |")
        label = frac if frac == "final" else f"{100 * float(frac):.0f}%"
        lines.append(f"| {label} |" + "".join(cells))
    if len(shown) < len(fracs):
        lines.append(f"\n(No mission sampled more than {100 * float(shown[-1]) if shown else 0:.0f} % of its field at "
                     "this budget; the rows beyond are left out.)")
    return lines


def write_report(records: Sequence[dict[str, Any]], out: str | Path, *, strategies: Sequence[str],
                 cost_model: str, fields: Mapping[str, ArrayLike | TruthFields], budget: float | None = None,
                 budgets: Sequence[float] | None = None, plot_size: float = 3.0, n_classes: int = 4,
                 noise: float = 0.0, launches: str = "default", per_field: bool = False) -> list[Path]:
    """Write checkpoints.csv, tables.csv, quality_at_budget.csv, fields.csv, tables.md and the
    two figures; return their paths.

    Parameters
    ----------
    records : campaign records (only those of ``strategies`` and ``budgets`` are reported)
    out : folder
    strategies : strategy specs, in column order
    cost_model : "paper" or "energy"
    fields : the campaign's fields (for the path figure)
    plot_size : the plot side of records that do not say which plot size they flew
    budget, budgets : the campaign's budget(s)
    per_field : bool
        Also tabulate each field on its own (real-field campaigns).
    """
    out = Path(out)
    blist = sorted(float(b) for b in (budgets if budgets is not None else [budget] if budget is not None else []))
    keep = set(strategies)
    records = [r for r in records if r["strategy"] in keep and (not blist or float(r["budget"]) in blist)]
    if not blist:
        blist = sorted({float(r["budget"]) for r in records})
    energy = cost_model == "energy"
    unit = "J" if energy else "m"
    rows = checkpoint_rows(records)
    written = [_write_csv(out / "checkpoints.csv", rows, CHECKPOINT_COLUMNS)]
    trows = table_rows(rows, by_field=per_field)
    written.append(_write_csv(out / "tables.csv", trows, TABLE_COLUMNS))
    qrows = quality_at_budget(records, by_field=per_field, strategies=strategies)
    written.append(_write_csv(out / "quality_at_budget.csv", qrows, BUDGET_COLUMNS))
    frows = _field_rows(records)
    written.append(_write_csv(out / "fields.csv", frows, ("field_set", "field", "rows", "cols", "n_classes",
                                                          "plots_inside", "true_commonest_ces", "launch_plots")))
    models = sorted({r["model"] for r in records})
    sets = list(dict.fromkeys(r["field_set"] for r in records))
    top = blist[-1] if blist else 0.0
    camera = f", camera error rate {noise:g}" if noise else ""
    if any(r["summary"].get("learn") for r in records):
        camera += ", priors re-estimated from the photos in flight"
    n_launch = max((len(f["launch_plots"].split()) for f in frows), default=0)
    priors_of: dict[tuple[str, int], set[str]] = {}
    for r in records:  # sampled fields are flown under their own model only, real ones under each
        priors_of.setdefault((r["field_set"], int(r["field"])), set()).add(r["model"])
    n_priors = max((len(m) for m in priors_of.values()), default=0)
    md = [f"# Campaign: {', '.join(sets)}; priors {', '.join(m.upper() for m in models)}; {cost_model} cost model, "
          f"{'budgets' if len(blist) > 1 else 'budget'} {', '.join(f'{b:g}' for b in blist)} {unit}; "
          f"launches {launches}{camera}\n",
          f"{len(records)} missions: {len(frows)} field(s) x {n_launch} launch point(s) x "
          f"{len(blist)} budget(s) x {len(strategies)} strategies x {n_priors} prior(s) per field (launch points "
          "and priors: at most). "
          + ("Each budget is flown as its own mission. " if len(blist) > 1 else
             "Fixed-budget rows below 100 % are read off the missions' curves. ")
          + "Baselines from each mission's own photos (the classes the camera reported): NN = nearest-neighbour "
          "interpolation, commonest = the commonest class among the photos painted everywhere. Means ± standard "
          "error; overall the units are fields (each field's launch points averaged first), per field its launch "
          "points; n = units that reached the row. Δ and CES − NN are paired differences (same field, launch point "
          "and budget; same mission).\n"]
    shares = [f["true_commonest_ces"] for f in frows]
    ref_m, ref_se = _mean_se(shares)
    md.append("## Overall\n")
    md.append(f"Reference: painting each field with its true commonest class gets {_pm(ref_m, ref_se)} of its plots "
              f"right ({len(shares)} fields).\n")
    for model in models:
        title = _model_title(model, records)
        md.append(f"### {title}: map quality at fixed budgets\n")
        md += _budget_md(qrows, OVERALL, model, unit)
        md.append("")
        md.append(f"### {title}: by sampled fraction, budget {top:g} {unit}\n")
        md += _fraction_md(trows, OVERALL, model, top, strategies, unit)
        md.append("")
    if per_field:
        md.append("## Per field\n")
        for f in frows:
            scope = f"{f['field_set']}[{f['field']}]"
            md.append(f"### {scope}: {f['rows']} x {f['cols']} plots, {f['plots_inside']} inside, "
                      f"K = {f['n_classes']}; launch plots {f['launch_plots']}\n")
            md.append(f"Reference: its true commonest class painted everywhere gets {f['true_commonest_ces']:.3f} "
                      "of its plots right.\n")
            for model in models:
                md.append(f"#### {model.upper()} prior: fixed budgets\n")
                md += _budget_md(qrows, scope, model, unit)
                md.append("")
                md.append(f"#### {model.upper()} prior: by sampled fraction, budget {top:g} {unit}\n")
                md += _fraction_md(trows, scope, model, top, strategies, unit)
                md.append("")
    written.append(write_text(out / "tables.md", "\n".join(md) + "\n"))
    tops = [r for r in records if float(r["budget"]) == top]
    several = len({float(r["budget"]) for r in records}) > 1
    written.append(_figure_quality(tops, out / "quality_vs_distance.png", strategies, top, energy, several))
    ex = _figure_path(tops, out / "path_example.png", fields, plot_size, n_classes, strategies)
    if ex is not None:
        written.append(ex)
    return written


def _figure_quality(records: Sequence[dict[str, Any]], path: Path, strategies: Sequence[str], budget: float,
                    energy: bool, several_budgets: bool = False) -> Path:
    from ..plotting import new_figure, save_figure

    key = "energy_j" if energy else "distance_m"
    models = sorted({r["model"] for r in records}) or ["-"]
    fig, axes = new_figure((6.5 * len(models), 4.5), ncols=len(models))
    axes = np.atleast_1d(axes)
    top = max(max(r["curve"][key]) for r in records) if records else 1.0
    top = max(top, budget) * 1.05 if np.isfinite(budget) and budget > 0 else max(top, 1.0) * 1.05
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
            ax.plot(grid / (1000 if energy else 1), np.mean(curves, axis=0),
                    linestyle=styles.get(s.split("(")[0], "-"), label=f"{s} ({len(recs)} missions)")
        if np.isfinite(budget):
            ax.axvspan(budget / (1000 if energy else 1), top / (1000 if energy else 1), color="0.85",
                       label="beyond the budget")
        ax.set_xlabel("energy spent (kJ)" if energy else "distance flown (m)")
        ax.set_ylabel("CES (fraction of plots correct)")
        title = f"{model.upper()}: map quality against flight"
        if several_budgets:  # each budget is its own mission: this figure shows the largest one's
            title += f"\nmissions flown with {budget / (1000 if energy else 1):g} {'kJ' if energy else 'm'}, " \
                     "the largest budget (the others: tables.md)"
        ax.set_title(title, fontsize=10 if several_budgets else None)
        ax.legend(fontsize=8, loc="lower right")
        ax.grid(alpha=0.3)
    fig.tight_layout()
    return save_figure(fig, path)


def _figure_path(records: Sequence[dict[str, Any]], path: Path, fields: Mapping[str, ArrayLike | TruthFields],
                 plot_size: float, n_classes: int, strategies: Sequence[str]) -> Path | None:
    from ..plotting import plot_path

    pick = next((s for s in ("replanning", *strategies) if any(r["strategy"] == s for r in records)), None)
    if pick is None:
        return None
    rec = min((r for r in records if r["strategy"] == pick),
              key=lambda r: (r["model"], r["field_set"], r["field"], r["launch"]))
    truth = next((f for f in campaign_fields(fields, n_classes)
                  if f.field_set == rec["field_set"] and f.index == rec["field"]), None)
    if truth is None:
        return None
    s = rec["summary"]  # the plot size the mission flew (records before it was kept: plot_size)
    rows, cols = truth.classes.shape
    grid = FieldGrid(rows, cols, s.get("plot_width_m", plot_size), s.get("plot_length_m"))
    return plot_path(np.where(truth.mask, truth.classes, 0), grid, truth.n_classes, rec["launch_plot"], rec["path"],
                     path, f"{pick} on {rec['field_set']}[{rec['field']}] ({rec['model'].upper()} prior): "
                     f"{s['observations']} observations, {s['distance_m']:.0f} m",
                     mask=None if truth.mask.all() else truth.mask)
