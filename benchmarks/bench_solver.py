"""Benchmark: how coarse a Newton solver the dynamic verification can take.

Solver settings against a baseline (the first; default 8 Newton iterations and 16 line-search
iterations, finer than the model file's 8 / 4), on the same gaits: each setting simulates every
gait's whole walk (`ng.simulate`, 10 steady steps) and its verification metrics are compared
with the baseline's, gait by gait. Fewer iterations make MJX rollouts faster
(`bench_rollout.py --iterations N --ls-iterations M` times them); this says what that costs in
the answers.

Gaits: `--n` rows spread over a results folder's `pareto.csv` (`--pareto FILE`; default
`benchmarks/data/pareto_run_ga_pop100.csv`, the 96-gait Pareto set of the main job
`python scripts/run_ga.py --pop 100`, seed 0: the gaits a user verifies). Random in-bounds gaits
would not do: few of them are feasible.
Reported per setting: how many gaits fell, in how many the fall verdict differs from the
baseline, and for each metric the largest absolute and the median relative difference
over the gaits that stood in both. Run:
  python benchmarks/bench_solver.py [--backend native|mjx|warp] [--n 24] [--pareto FILE]
      [--settings 8/16 8/4 4/4 2/4 1/4 8/4/1e-6]   (ITERATIONS/LS_ITERATIONS[/TOLERANCE])
      [--baseline-backend native]   (the baseline setting simulated by another backend: e.g.
      `--backend warp --baseline-backend native --settings 8/4` checks one implementation
      of the physics against another at the model's setting)
Writes benchmarks/results/<--name, default solver_<backend>[_vs_<baseline backend>]>.json.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402
from _timing import print_environment, write_record  # noqa: E402

DEFAULT_PARETO = Path(__file__).resolve().parent / "data" / "pareto_run_ga_pop100.csv"
METRICS = (
    "forward_speed",
    "joint_rmse",
    "cop_rmse",
    "slip",
    "peak_torque_ratio",
    "energy",
    "max_tilt",
)


def _setting(text: str) -> tuple[int, int, float | None]:
    parts = text.split("/")
    try:
        if len(parts) not in (2, 3):
            raise ValueError
        it, ls = int(parts[0]), int(parts[1])
        tol = float(parts[2]) if len(parts) == 3 else None
    except ValueError:
        msg = f"a setting is ITERATIONS/LS_ITERATIONS[/TOLERANCE], got {text!r}"
        raise argparse.ArgumentTypeError(msg) from None
    if it < 1 or ls < 1:
        raise argparse.ArgumentTypeError(f"iterations must be >= 1, got {text!r}")
    if tol is not None and not tol > 0:
        raise argparse.ArgumentTypeError(f"the tolerance must be > 0, got {text!r}")
    return it, ls, tol


def _label(setting: tuple[int, int, float | None]) -> str:
    it, ls, tol = setting
    return f"{it}/{ls}" + ("" if tol is None else f"/{tol:g}")


def pareto_gaits(path: Path, n: int) -> np.ndarray:
    """(n, 6) [SI] gaits spread evenly over the rows of a results folder's pareto.csv."""
    from naogait_jax.app.verify import read_pareto

    gaits = read_pareto(path)
    if not gaits:
        raise SystemExit(f"{path}: no gaits")
    X = np.stack([g.x for g in gaits])
    return X[np.unique(np.linspace(0, len(X) - 1, min(n, len(X))).round().astype(int))]


def compare(m, base) -> dict:
    """Differences of SimMetrics ``m`` from ``base`` (gait by gait)."""
    stood = ~(np.asarray(m.fell) | np.asarray(base.fell))
    out = {
        "fell": int(np.sum(m.fell)),
        "fall_verdict_differs": int(np.sum(np.asarray(m.fell) != np.asarray(base.fell))),
        "stood_in_both": int(stood.sum()),
    }
    for f in METRICS:
        a = np.asarray(getattr(m, f), float)[stood]
        b = np.asarray(getattr(base, f), float)[stood]
        d = np.abs(a - b)
        out[f] = {
            "max_abs": float(d.max()) if d.size else 0.0,
            "median_rel": float(np.median(d / np.maximum(np.abs(b), 1e-12))) if d.size else 0.0,
        }
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--backend", choices=("native", "mjx", "warp"), default="native")
    ap.add_argument(
        "--baseline-backend",
        choices=("native", "mjx", "warp"),
        default=None,
        help="simulate the baseline (the first setting) with this backend (default: --backend)",
    )
    ap.add_argument("--n", type=int, default=24, help="gaits")
    ap.add_argument("--pareto", type=Path, default=DEFAULT_PARETO, help="a pareto.csv")
    ap.add_argument(
        "--settings",
        type=_setting,
        nargs="+",
        default=[(8, 16, None), (8, 4, None), (4, 4, None), (2, 4, None), (1, 4, None)],
        help="ITERATIONS/LS_ITERATIONS[/TOLERANCE] (tolerance default: the model file's); the "
        "first is the baseline",
    )
    ap.add_argument("--name", default=None)
    ap.add_argument("--out-dir", default=None, help="default benchmarks/results")
    args = ap.parse_args(argv)
    if args.n < 1:
        ap.error("--n must be >= 1")
    if not args.pareto.is_file():
        ap.error(f"--pareto: no such file: {args.pareto}")

    from naogait_jax.gait.params import GaitParams
    from naogait_jax.sim.mjx import warp_available
    from naogait_jax.sim.rollout import simulate

    if "warp" in (args.backend, args.baseline_backend) and not warp_available():
        ap.error("backend warp needs warp-lang (pip install 'naogait_jax[warp]')")

    env = print_environment()
    X = pareto_gaits(args.pareto, args.n)
    p = GaitParams(*X.T)
    print(f"{len(X)} gaits from {args.pareto}")
    record = {"env": env, "args": {**vars(args), "pareto": str(args.pareto)}, "gaits": X}
    runs = {}
    base = None
    if args.baseline_backend:
        it, ls, tol = args.settings[0]
        t0 = time.perf_counter()
        base = simulate(
            p, backend=args.baseline_backend, iterations=it, ls_iterations=ls, tolerance=tol
        )
        print(
            f"baseline {args.baseline_backend} {_label(args.settings[0])}: "
            f"{time.perf_counter() - t0:.1f} s, {int(base.fell.sum())} fell"
        )
    for setting in args.settings:
        it, ls, tol = setting
        t0 = time.perf_counter()
        runs[setting] = m = simulate(
            p, backend=args.backend, iterations=it, ls_iterations=ls, tolerance=tol
        )
        wall = time.perf_counter() - t0
        print(f"{_label(setting)}: {wall:.1f} s (compile included), {int(m.fell.sum())} fell")
    base = base if base is not None else runs[args.settings[0]]
    record["settings"] = []
    for setting, m in runs.items():
        it, ls, tol = setting
        c = compare(m, base)
        record["settings"].append({"iterations": it, "ls_iterations": ls, "tolerance": tol, **c})
        worst = ", ".join(f"{f} {c[f]['median_rel']:.2%}" for f in ("forward_speed", "cop_rmse"))
        print(
            f"{_label(setting):>10s} fell {c['fell']:3d}  verdict differs "
            f"{c['fall_verdict_differs']:3d}  median relative difference: {worst}, energy "
            f"{c['energy']['median_rel']:.2%}"
        )
    versus = f"_vs_{args.baseline_backend}" if args.baseline_backend else ""
    name = args.name or f"solver_{args.backend}{versus}"
    path = write_record(name, record, Path(args.out_dir) if args.out_dir else None)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
