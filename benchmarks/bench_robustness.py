"""Walks per second of the robustness batch (`ng.robustness`): native MuJoCo or MJX.

Rolls out N gaits of a front (tests/data/front_sample.csv) K times each on randomised robots
(the default perturbations, the balance controller) and reports closed-loop rollouts per
second, for a few batch shapes and steady-step counts. The first call of each shape (planning
compiles for its batch size, MJX its rollout) is timed apart as the warm-up; the figure is the
median of the repeats. Writes benchmarks/results/robustness_<cpu|gpu>[_mjx].json.

    python benchmarks/bench_robustness.py [--repeat 3] [--shapes 8x4 16x8] [--steady 4 10]
    python benchmarks/bench_robustness.py --backend mjx --shapes 256x8 1024x8  # on a GPU
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _timing import environment, measure, print_environment, write_record  # noqa: E402

import naogait_jax as ng  # noqa: E402

FRONT = Path(__file__).resolve().parents[1] / "tests" / "data" / "front_sample.csv"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--shapes", nargs="+", default=["8x4", "16x8"], help="GAITSxROLLOUTS")
    ap.add_argument("--steady", nargs="+", type=int, default=[4, 10], help="steady steps")
    ap.add_argument("--nthread", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--backend", choices=("native", "mjx"), default="native")
    args = ap.parse_args(argv)
    env = print_environment(environment())
    front = np.loadtxt(FRONT, delimiter=",", skiprows=1)[:, :6]
    rows = []
    for shape in args.shapes:
        n, k = (int(v) for v in shape.split("x"))
        p = ng.GaitParams(*front[np.arange(n) % len(front)].T)
        for steady in args.steady:
            call = lambda i, p=p, k=k, steady=steady: ng.robustness(  # noqa: E731
                p,
                n_rollouts=k,
                key=i,
                steady_steps=steady,
                nthread=args.nthread,
                backend=args.backend,
            )
            t0 = time.perf_counter()
            share = call(0)
            first_s = time.perf_counter() - t0
            t = measure(call, warmup=0, repeat=args.repeat)
            row = {"gaits": n, "rollouts_each": k, "steady_steps": steady, "first_call_s": first_s,
                   "rollouts_per_s": n * k / t.median_s, "mean_robustness": float(np.mean(share)),
                   **t.as_dict()}  # fmt: skip
            rows.append(row)
            print(
                f"{n} gaits x {k} rollouts, {steady} steady steps: {row['rollouts_per_s']:.1f} "
                f"rollouts/s (median of {args.repeat}: {t.median_s:.2f} s; first call "
                f"{first_s:.1f} s), mean robustness {row['mean_robustness']:.2f}",
                flush=True,
            )
    import jax

    name = f"robustness_{'cpu' if jax.default_backend() == 'cpu' else 'gpu'}"
    name += "" if args.backend == "native" else f"_{args.backend}"
    rec = {"env": env, "backend": args.backend, "nthread": args.nthread, "rows": rows}
    path = write_record(name, rec)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
