"""How the "walks" verdict holds when the simulated robot differs from the planned one.

`sensitivity(X)` simulates gaits under each model error of a table (`sim.ModelError`: servo gain,
total mass, torso CoM, sole friction; the commands always assume the nominal robot, as a real
robot's would) and counts the gaits that walk. `spread_over_front(F, n)` picks the gaits: n
Pareto members spread along the front's speed axis. `scripts/sensitivity.py RUN_DIR` runs it on
a results folder and writes sensitivity.csv / .json there; docs/results.md shows the table.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from naogait_jax.app import verify
from naogait_jax.gait.params import GaitConfig, GaitParams
from naogait_jax.sim import rollout as sim
from naogait_jax.sim import servo

# The perturbations docs/results.md reports: (label, ModelError).
DEFAULT_CASES: tuple[tuple[str, sim.ModelError], ...] = (
    ("nominal", sim.NOMINAL),
    ("servo gain x0.7", sim.ModelError(kp_scale=0.7)),
    ("servo gain x1.4", sim.ModelError(kp_scale=1.4)),
    ("torso CoM +10 mm (forward)", sim.ModelError(torso_com=(0.010, 0.0, 0.0))),
    ("torso CoM -10 mm (back)", sim.ModelError(torso_com=(-0.010, 0.0, 0.0))),
    ("total mass +10%", sim.ModelError(mass_scale=1.1)),
    ("total mass -10%", sim.ModelError(mass_scale=0.9)),
    ("friction 0.5", sim.ModelError(friction=0.5)),
    ("friction 0.7", sim.ModelError(friction=0.7)),
    ("friction 1.0", sim.ModelError(friction=1.0)),
    ("friction 1.2", sim.ModelError(friction=1.2)),
)


def spread_over_front(F: np.ndarray, n: int) -> np.ndarray:
    """Indices of n members of a front F (N, 3) [S, E, F_v] spread evenly along F_v (the
    speed axis: from the fastest to the slowest), without repeats."""
    order = np.argsort(F[:, 2], kind="stable")
    picks = np.unique(np.round(np.linspace(0, len(order) - 1, min(n, len(order)))).astype(int))
    return order[picks]


def sensitivity(
    X: np.ndarray,
    config: GaitConfig | None = None,
    cases: tuple[tuple[str, sim.ModelError], ...] = DEFAULT_CASES,
    **sim_kwargs: Any,
) -> list[dict[str, Any]]:
    """One row per case: label, the error, n gaits, how many walk and fall, and the medians of
    speed ratio, swing load and net slip. X (n, 6) gait parameters [SI]; sim_kwargs go to
    `sim.simulate` (backend, steady_steps, controller, ...)."""
    p = GaitParams(*np.asarray(X, float).T)
    rows = []
    for label, err in cases:
        m = sim.simulate(p, config, model_error=err, **sim_kwargs)
        v = verify.walk_summary(m, list(range(len(X))))  # NaN medians where nothing is finite
        rows.append(
            {
                "case": label,
                **err._asdict(),
                "n": len(X),
                "walk": v["n_walk"],
                "fell": v["n_fell"],
                "median_speed_ratio": v["median_speed_ratio"],
                "median_swing_load": v["median_swing_load"],
                "median_net_slip_m": v["median_net_slip"],
                "walks": m.walks.astype(int).tolist(),
            }
        )
    return rows


def main(argv: list[str] | None = None) -> int:
    """`scripts/sensitivity.py RESULTS_DIR [--gaits 8] [--steady-steps 10]`: the table for a
    results folder's Pareto set, printed and written to sensitivity.csv / sensitivity.json
    there. Exit 2 with one line on bad arguments or an unusable folder."""
    import json
    import sys
    from pathlib import Path

    from naogait_jax.app import io

    ap = verify._Parser(description="The walks verdict under model errors (naogait_jax).")
    ap.add_argument("results_dir")
    ap.add_argument("--gaits", type=int, default=8, help="Pareto gaits spread over the front")
    ap.add_argument("--steady-steps", type=int, default=sim.DEFAULT_STEADY_STEPS)
    ap.add_argument("--controller", choices=servo.CONTROLLERS, default="feedforward")
    args = ap.parse_args(argv)
    if args.gaits < 1 or args.steady_steps < 1:
        ap.error("--gaits and --steady-steps must be >= 1")
    out = Path(args.results_dir)
    try:
        gaits = verify.read_pareto(out / verify.PARETO_FILE)
        if not gaits or any(g.objectives is None for g in gaits):
            raise verify.ResultsError(f"{out / verify.PARETO_FILE}: no gaits with objectives")
        config = verify.read_gait_config(out / verify.CONFIG_FILE)
        config = sim.sim_config(config, args.steady_steps)
    except (OSError, verify.ResultsError) as e:
        print(f"sensitivity: {e}", file=sys.stderr)
        return 2
    F = np.stack([g.objectives for g in gaits])
    pick = spread_over_front(F, args.gaits)
    X = np.stack([gaits[i].x for i in pick])
    rows = sensitivity(X, config, controller=args.controller)
    for r in rows:
        print(
            f"{r['case']:<28} {r['walk']}/{r['n']} walk, {r['fell']} fell, speed ratio "
            f"{r['median_speed_ratio']:.3f}, swing load {100 * r['median_swing_load']:.2f}%, "
            f"net slip {1e3 * r['median_net_slip_m']:.1f} mm a step"
        )
    cols = ["case", "kp_scale", "mass_scale", "torso_com", "friction", "n", "walk", "fell",
            "median_speed_ratio", "median_swing_load", "median_net_slip_m"]  # fmt: skip
    io.write_csv(out / "sensitivity.csv", cols, ([r[c] for c in cols] for r in rows))
    rec = {"pareto_rows": [int(i) for i in pick], "controller": args.controller,
           "steady_steps": args.steady_steps, "rows": rows}  # fmt: skip
    io.atomic_write_text(out / "sensitivity.json", json.dumps(io.to_jsonable(rec), indent=2))
    print(f"wrote {out / 'sensitivity.csv'} and sensitivity.json")
    return 0
