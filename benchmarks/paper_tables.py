"""Put a campaign's tables beside the paper's Tables 1 and 2 (markdown on stdout).

Run: ``python benchmarks/paper_tables.py CAMPAIGN_DIR`` after
``fieldscout campaign --model m1,m2 --count 150 --seed 2026 --out CAMPAIGN_DIR``, or, for the
lattice rule the reproduction used, with
``--strategies "replanning,greedy,greedy-constrained,lattice(rule=densest-whole),random"``.
Reads the campaign's overall rows at its largest budget; a strategy column takes the spec of that name
(``lattice(rule=densest-whole)`` before ``lattice``, the first otherwise).
"""

from __future__ import annotations

import csv
import sys
from pathlib import Path

# The paper's Tables 1-2: sampling % -> (eps/N, CES, dist m[, replans]) per method.
PAPER = {
    "m1": {
        "planning": {0: (0.77, 0.37, 0, 0), 5: (0.71, 0.41, 540, 1), 10: (0.67, 0.45, 1032, 2),
                     15: (0.63, 0.48, 1539, 4), 20: (0.58, 0.52, 2094, 5), 25: (0.54, 0.55, 2625, 6),
                     30: (0.49, 0.59, 3144, 7), 35: (0.45, 0.62, 3699, 8), 40: (0.41, 0.66, 4242, 9),
                     45: (0.40, 0.67, 4653, 15)},
        "greedy": {0: (0.71, 0.39, 0), 5: (0.66, 0.41, 3498), 10: (0.62, 0.45, 6219), 15: (0.57, 0.49, 8232),
                   20: (0.52, 0.53, 10044), 25: (0.48, 0.56, 11829), 30: (0.44, 0.60, 13785),
                   35: (0.41, 0.63, 15816), 40: (0.37, 0.66, 17784), 45: (0.33, 0.69, 19677),
                   50: (0.42, 0.72, 21795)},
        "greedy-constrained": {0: (0.76, 0.37, 0), 5: (0.71, 0.41, 3648), 10: (0.66, 0.45, 6393),
                               15: (0.61, 0.49, 8283), 20: (0.57, 0.53, 10410), 25: (0.53, 0.56, 12552),
                               30: (0.48, 0.60, 14739), 35: (0.44, 0.63, 17211), 40: (0.42, 0.65, 18501),
                               45: (0.42, 0.65, 18516), 50: (0.42, 0.65, 18516)},
    },
    "m2": {
        "planning": {0: (0.74, 0.38, 0, 0), 5: (0.72, 0.41, 537, 1), 10: (0.69, 0.43, 1026, 3),
                     15: (0.66, 0.46, 1533, 4), 20: (0.63, 0.48, 2091, 6), 25: (0.61, 0.51, 2631, 7),
                     30: (0.58, 0.53, 3159, 8), 35: (0.55, 0.55, 3780, 10), 40: (0.53, 0.57, 4440, 11),
                     45: (0.42, 0.66, 4635, 15)},
        "greedy": {0: (0.71, 0.37, 0), 5: (0.70, 0.42, 3429), 10: (0.67, 0.45, 6297), 15: (0.64, 0.48, 9051),
                   20: (0.60, 0.51, 10947), 25: (0.56, 0.54, 12789), 30: (0.53, 0.57, 14661),
                   35: (0.49, 0.60, 16710), 40: (0.45, 0.63, 18774), 45: (0.42, 0.66, 20748),
                   50: (0.38, 0.69, 23031)},
        "greedy-constrained": {0: (0.75, 0.37, 0), 5: (0.69, 0.42, 3630), 10: (0.67, 0.45, 6297),
                               15: (0.63, 0.48, 8460), 20: (0.60, 0.51, 10551), 25: (0.57, 0.54, 12681),
                               30: (0.54, 0.57, 14895), 35: (0.50, 0.60, 17322), 40: (0.48, 0.61, 18561),
                               45: (0.48, 0.61, 18588), 50: (0.48, 0.61, 18588)},
    },
}
OURS_FOR = {"planning": "replanning", "greedy": "greedy", "greedy-constrained": "greedy-constrained"}


#: For each column, the specs it takes, in order of preference.
PREFER = {"lattice": ("lattice(rule=densest-whole)", "lattice")}


def load(campaign: Path) -> dict:
    with open(campaign / "tables.csv") as fh:
        rows = [r for r in csv.DictReader(fh) if r.get("scope", "overall") == "overall"]
    top = max((float(r["budget"]) for r in rows if r.get("budget")), default=None)
    specs = list(dict.fromkeys(r["strategy"] for r in rows))
    column = {}
    for base in ("replanning", "greedy", "greedy-constrained", "lattice", "random"):
        named = [s for s in PREFER.get(base, ()) if s in specs] + [s for s in specs if s.split("(")[0] == base]
        if named:
            column[named[0]] = base
    out = {}
    for r in rows:
        if r["sampled_fraction"] == "final" or r["strategy"] not in column:
            continue
        if top is not None and float(r["budget"]) != top:
            continue
        out[(r["model"], column[r["strategy"]], round(100 * float(r["sampled_fraction"])))] = r
    return out


def main() -> None:
    campaign = Path(sys.argv[1])
    ours = load(campaign)
    for model in ("m1", "m2"):
        print(f"\n### {model.upper()}: paper vs fieldscout (eps/N, CES, dist m; fields reaching the row)\n")
        print("| sampling | paper planning | ours replanning | paper greedy | ours greedy "
              "| paper greedy-c. | ours greedy-c. | ours lattice | ours random |")
        print("|---|---|---|---|---|---|---|---|---|")
        for pct in range(0, 55, 5):
            cells = []
            for method in ("planning", "greedy", "greedy-constrained"):
                p = PAPER[model][method].get(pct)
                cells.append(f"{p[0]:.2f} / {p[1]:.2f} / {p[2]}" + (f" ({p[3]} replans)" if len(p) > 3 else "")
                             if p else "-")
                o = ours.get((model, OURS_FOR[method], pct))
                cells.append(_fmt(o, method == "planning"))
            for extra in ("lattice", "random"):
                cells.append(_fmt(ours.get((model, extra, pct)), False))
            print(f"| {pct}% | " + " | ".join(cells) + " |")


def _fmt(r, replans: bool) -> str:
    if r is None:
        return "-"
    s = f"{float(r['eps_per_plot']):.2f} / {float(r['ces']):.2f} / {float(r['distance_m']):.0f}"
    if replans:
        s += f" ({float(r['replans']):.1f} replans)"
    return s + f" [{r.get('n') or r.get('fields')}]"


if __name__ == "__main__":
    main()
