"""Benchmark: NSGA-II variants on the gait problem at equal evaluations, several seeds.

The problem is the main job's (`cli.gait_problem`: `ng.evaluate` of the default GaitConfig, the
violation as one constraint G <= 0, the search box `params.search_bounds`). Optimisers:

- `ours-seed`: our NSGA-II with the thesis preset (the main job's default today: crossover 0.7,
  mutation 0.01 a gene, 95 offspring a generation);
- `ours-pymoo-like`: our NSGA-II with pymoo's operator settings (`NSGA2Config()`: SBX p 0.9,
  eta 15; polynomial mutation eta 20 at 1/d a gene; 100 offspring);
- `pymoo`: pymoo 0.6's NSGA-II with its defaults;
- `pymoo-seed`: pymoo with the thesis preset.

Every run gets the same evaluation budget (generations derived from its offspring count), and
all fronts share one reference point: the nadir of their union plus 10% of its range, in
objectives normalised by the union's ideal and nadir (so the hypervolume is comparable across
optimisers and seeds). The record has every run's front, hypervolume, evaluations and wall time
(wall times include compilation for ours; they are not the figure of merit here).

Run:  python benchmarks/bench_gait_optimisers.py [--seeds 5] [--budget 10000]
Writes benchmarks/results/<--name, default gait_optimisers_<platform>>.json.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import jax  # noqa: E402
import numpy as np  # noqa: E402
from _timing import print_environment, write_record  # noqa: E402

from naogait_jax.cli import gait_problem  # noqa: E402
from naogait_jax.hypervolume import hypervolume_host  # noqa: E402
from naogait_jax.nsga2 import SEED_PRESET, NSGA2Config, nsga2  # noqa: E402
from naogait_jax.params import DEFAULT_CONFIG, search_bounds  # noqa: E402
from naogait_jax.pareto import nondominated_mask  # noqa: E402

POP = 100
OPTIMISERS = ("ours-seed", "ours-pymoo-like", "pymoo", "pymoo-seed")


def _ours(config: NSGA2Config, budget: int, seed: int, fn, lower, upper):
    lam = config.n_offspring(POP)
    gens = max(1, round((budget - POP) / lam))
    r = nsga2(fn, lower, upper, pop_size=POP, generations=gens, key=jax.random.key(seed),
              config=config)  # fmt: skip
    F, v = np.asarray(r.F, np.float64), np.asarray(r.violation, np.float64)
    return F[v <= 0], POP + gens * lam


def _pymoo(thesis: bool, budget: int, seed: int, fn, lower, upper):
    from pymoo.algorithms.moo.nsga2 import NSGA2
    from pymoo.core.problem import Problem
    from pymoo.operators.crossover.sbx import SBX
    from pymoo.operators.mutation.pm import PM
    from pymoo.optimize import minimize

    class Gait(Problem):
        def __init__(self):
            super().__init__(n_var=6, n_obj=3, n_ieq_constr=1, xl=np.asarray(lower),
                             xu=np.asarray(upper))  # fmt: skip

        def _evaluate(self, X, out, *args, **kwargs):
            F, v = fn(jax.numpy.asarray(X, jax.numpy.float32))
            F, v = np.asarray(F, np.float64), np.asarray(v, np.float64)
            bad = ~np.isfinite(v)
            out["F"] = np.where(np.isfinite(F), F, 1e9)
            out["G"] = np.where(bad, 1e9, v)[:, None]

    if thesis:
        lam = SEED_PRESET.config.n_offspring(POP)
        algo = NSGA2(pop_size=POP, n_offsprings=lam, crossover=SBX(prob=0.7, eta=15),
                     mutation=PM(prob=1.0, prob_var=0.01, eta=20))  # fmt: skip
    else:
        lam = POP
        algo = NSGA2(pop_size=POP)
    gens = max(1, round((budget - POP) / lam))
    r = minimize(Gait(), algo, ("n_gen", gens + 1), seed=seed, verbose=False)
    F = np.atleast_2d(r.pop.get("F"))
    G = np.atleast_2d(r.pop.get("G"))[:, 0]
    return F[G <= 0], POP + gens * lam


def run(name: str, budget: int, seed: int, fn, lower, upper):
    if name == "ours-seed":
        return _ours(SEED_PRESET.config, budget, seed, fn, lower, upper)
    if name == "ours-pymoo-like":
        return _ours(NSGA2Config(), budget, seed, fn, lower, upper)
    return _pymoo(name == "pymoo-seed", budget, seed, fn, lower, upper)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--budget", type=int, nargs="+", default=[10000, 5000], help="evaluations")
    ap.add_argument("--optimisers", nargs="+", default=list(OPTIMISERS), choices=OPTIMISERS)
    ap.add_argument("--name", default=None)
    ap.add_argument("--out-dir", default=None, help="default benchmarks/results")
    args = ap.parse_args(argv)
    env = print_environment()
    import pymoo

    env["pymoo"] = pymoo.__version__
    fn, _ = gait_problem(DEFAULT_CONFIG)
    lower, upper = search_bounds(DEFAULT_CONFIG)
    runs = []
    for budget in args.budget:
        for opt in args.optimisers:
            for seed in range(args.seeds):
                t0 = time.perf_counter()
                F, evals = run(opt, budget, seed, fn, lower, upper)
                F = F[nondominated_mask(F)] if len(F) else F
                runs.append(dict(optimiser=opt, budget=budget, seed=seed, evals=evals,
                                 wall_s=time.perf_counter() - t0, front=F.tolist()))  # fmt: skip
                print(f"{opt:16s} budget {budget:6d} seed {seed}: {len(F):3d} front gaits, "
                      f"{evals} evaluations, {runs[-1]['wall_s']:.1f} s", flush=True)  # fmt: skip
    fronts = [np.asarray(r["front"]) for r in runs if len(r["front"])]
    union = np.concatenate(fronts)
    ideal, nadir = union.min(0), union.max(0)
    scale = np.where(nadir > ideal, nadir - ideal, 1.0)
    ref = np.full(3, 1.1)
    for r in runs:
        F = np.asarray(r["front"])
        r["hv"] = hypervolume_host((F - ideal) / scale, ref) if len(F) else 0.0
    table = {}
    for budget in args.budget:
        for opt in args.optimisers:
            hv = [r["hv"] for r in runs if r["optimiser"] == opt and r["budget"] == budget]
            table[f"{opt}@{budget}"] = {"hv": hv, "mean": float(np.mean(hv))}
            print(f"{opt:16s} budget {budget:6d}: HV {' / '.join(f'{h:.3f}' for h in hv)}, "
                  f"mean {np.mean(hv):.3f}")  # fmt: skip
    record = dict(env=env, args=vars(args), ideal=ideal.tolist(), nadir=nadir.tolist(),
                  ref_normalised=ref.tolist(), table=table, runs=runs)  # fmt: skip
    path = write_record(args.name or f"gait_optimisers_{jax.default_backend()}", record,
                        Path(args.out_dir) if args.out_dir else None)  # fmt: skip
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
