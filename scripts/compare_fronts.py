#!/usr/bin/env python
"""Draw the Pareto fronts of results folders side by side: S against F_v and E against F_v.

    python scripts/compare_fronts.py RUN_DIR [RUN_DIR ...] --out fronts.png [--labels A B ...]

Each RUN_DIR is a folder of `scripts/run_ga.py` (its pareto.csv; with verify.csv from --verify,
the gaits that walk in MuJoCo are drawn filled, the others hollow). Exit status 2 with one line
on bad arguments or an unreadable folder.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path


def _front(run: Path) -> tuple[list[dict], list[bool] | None, int]:
    with open(run / "pareto.csv") as f:
        rows = list(csv.DictReader(f))
    with open(run / "config.json") as f:
        per_step = int(json.load(f)["gait"]["samples_per_step"])
    walks = None
    if (run / "verify.csv").exists():
        with open(run / "verify.csv") as f:
            # The representative's row is labelled "best" and carries its pareto_row.
            v = [r for r in csv.DictReader(f) if r.get("pareto_row", "") not in ("", "nan")]
        by_row = {int(float(r["pareto_row"])): r["walks"] == "1" for r in v}
        walks = [by_row.get(i, False) for i in range(len(rows))]
    return rows, walks, per_step


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="compare_fronts", description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--out", type=Path, required=True, help="the figure (.png, .pdf or .svg)")
    ap.add_argument("--labels", nargs="+", help="one per run (default: the folder names)")
    args = ap.parse_args(argv)
    labels = args.labels or [r.name for r in args.runs]
    if len(labels) != len(args.runs):
        ap.exit(2, f"compare_fronts: error: {len(labels)} labels for {len(args.runs)} runs\n")
    fronts = []
    for run in args.runs:
        try:
            fronts.append(_front(run))
        except (OSError, KeyError, ValueError) as e:
            ap.exit(2, f"compare_fronts: error: cannot read the front of {str(run)!r}: {e}\n")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4), constrained_layout=True)
    for (rows, walks, per_step), label, colour in zip(
        fronts, labels, ("C0", "C3", "C2", "C1"), strict=False
    ):
        speed = [1.0 / float(r["F_v_s_per_m"]) for r in rows]
        for ax, key, scale in ((axes[0], "S_m", 1e3 / per_step), (axes[1], "E_J", 1.0)):
            y = [float(r[key]) * scale for r in rows]
            filled = walks if walks is not None else [True] * len(rows)
            ax.scatter(
                [s for s, w in zip(speed, filled, strict=True) if w],
                [v for v, w in zip(y, filled, strict=True) if w],
                s=14, c=colour, label=f"{label} (walks)" if walks is not None else label,
            )  # fmt: skip
            if walks is not None and not all(walks):
                ax.scatter(
                    [s for s, w in zip(speed, filled, strict=True) if not w],
                    [v for v, w in zip(y, filled, strict=True) if not w],
                    s=14, facecolors="none", edgecolors=colour, label=f"{label} (does not walk)",
                )  # fmt: skip
    axes[0].set_ylabel("mean ZMP error a steady sample [mm]")
    axes[1].set_ylabel("E, sagittal work a step [J]")
    for ax in axes:
        ax.set_xlabel("planned speed 1 / F_v = H / T [m/s]")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle("Pareto fronts (population 100, default budget)")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=120)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
