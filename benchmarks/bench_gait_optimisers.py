"""Benchmark: every optimiser on the gait problem at equal evaluations, several seeds, one
reference point.

The problem is the main job's (`naogait_jax.gait.problem.gait_problem`: `ng.evaluate` of the
default GaitConfig, the violation as one constraint G <= 0, the search box
`params.search_bounds`), population 100 throughout. Optimisers, each wired as the command line
(`naogait_jax.app.runner`) runs it, with the command line's settings:

- `ours-default`: our NSGA-II with the main job's default preset (`ng.DEFAULT_PRESET`: SBX p 0.9,
  eta 2; every gene mutated, eta 20; 100 offspring a generation);
- `ours-seed`: ours with the thesis preset (`--preset seed`: crossover 0.7, mutation 0.01 a gene,
  95 offspring a generation);
- `ours-pymoo-like`: ours with pymoo's operator settings (`ng.PYMOO_CONFIG`: SBX eta 15, mutation
  at 1/d a gene);
- `pymoo`: pymoo 0.6's NSGA-II with its defaults; `pymoo-seed`: pymoo with the thesis preset;
- `nsga2+refine` (`--algo nsga2+refine`): ours-default's NSGA-II, then one gradient refinement
  of the final first front (`RefineSettings`: Adam, learning rate 0.01, penalty 10, the whole
  front). Its evaluations count into the budget (a gradient counts as one evaluation, as the
  package counts it). The command line's 100 steps on a full front of 100 cost 10,200
  evaluations, more than a 10,000 budget, so the steps are scaled with the budget to keep the
  command line's own split (100 generations + 100 steps, about 20,300 evaluations):
  ``steps = round(100 * budget / 20300)``; the GA gets the generations that bring GA +
  refinement closest to the budget;
- `hybrid` (`--algo hybrid`): ours-default's NSGA-II with 5 refinement steps of the first front
  every 10 generations (`HybridSettings`); the generations are those whose evaluations, GA
  and gradient ones together, come closest to the budget;
- the evosax baselines (`--algo cma_es` etc., every name of `ng.ES_ALGORITHMS`) on the command
  line's scalarisation (`ESSettings`: equal-weight sum of normalised objectives, penalty 100):
  population 100, ``budget / 100 - 1`` generations; each yields one best point, its "front" (none
  if that point is infeasible).

NSGA-II (ours and pymoo) has no budget-dependent schedule, so each seed runs once to the largest
budget and the population is read after the generations of each smaller budget (our generation
chunks compose bitwise, see `nsga2_run`; the state read after G generations is the one a run of G
generations ends with); `nsga2+refine` refines ours-default's state of its chosen generation, and
`hybrid` is stepped the same way. The evosax baselines decay their step sizes over the run, so
they run once per budget (each a compile of its own: see ``--es-budgets``).

All fronts share one reference point: in objectives normalised by the ideal and nadir of the
union of every front of the record (all optimisers, seeds and budgets), 1.1 in each (1.331 would
be the whole box). The record has every run's front, hypervolume, actual evaluations and wall
time (not the figure of merit here; every program is compiled beforehand, two at a time, and that
time is recorded as ``warm_up_s``); the figure plots the mean hypervolume (min-max band over the
seeds) against evaluations.

Run:  python benchmarks/bench_gait_optimisers.py --seeds 5 --budget 10000 5000 2500 1000
      --es-budgets 10000 5000   (the defaults; docs/results.md has the table and the figure)
Writes benchmarks/results/<--name, default gait_optimisers_<platform>>.json and --figure.
"""

from __future__ import annotations

import argparse
import functools
import sys
import time
from dataclasses import asdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from _timing import print_environment, write_record  # noqa: E402

import naogait_jax as ng  # noqa: E402
from naogait_jax.app.settings import ESSettings, HybridSettings, RefineSettings  # noqa: E402
from naogait_jax.gait.objectives import reference_point  # noqa: E402
from naogait_jax.gait.params import DEFAULT_CONFIG, search_bounds  # noqa: E402
from naogait_jax.gait.problem import gait_problem  # noqa: E402
from naogait_jax.optim.hybrid import refine_front_jit  # noqa: E402
from naogait_jax.optim.hypervolume import hypervolume_host  # noqa: E402
from naogait_jax.optim.nsga2 import nsga2_init, nsga2_run  # noqa: E402
from naogait_jax.optim.pareto import nondominated_mask  # noqa: E402

POP = 100
GA = {
    "ours-default": ng.DEFAULT_PRESET.config,
    "ours-seed": ng.SEED_PRESET.config,
    "ours-pymoo-like": ng.PYMOO_CONFIG,
}
OPTIMISERS = (*GA, "pymoo", "pymoo-seed", "nsga2+refine", "hybrid", *ng.ES_ALGORITHMS)
FIGURE = Path(__file__).resolve().parents[1] / "docs" / "figures" / "gait_optimisers_hv.png"


class Problem:
    """The gait problem as the command line sets it up (float32 bounds, its reference point for
    the run loop's own history)."""

    def __init__(self):
        self.fn, self.fn_one = gait_problem(DEFAULT_CONFIG)
        self.lower, self.upper = search_bounds(DEFAULT_CONFIG, jnp.result_type(float))
        self.ref = np.asarray(reference_point(DEFAULT_CONFIG), np.float64)


def _front(F, v) -> np.ndarray:
    """Feasible non-dominated rows of F."""
    F, v = np.asarray(F, np.float64).reshape(-1, 3), np.asarray(v, np.float64).reshape(-1)
    F = F[(v <= 0) & np.all(np.isfinite(F), axis=1)]
    return F[nondominated_mask(F)] if len(F) else F


def _refine(p: Problem, state, rs, steps: int, config):
    """One refinement of the first front, as the command line's `runner._refine_front`."""
    dt = state.X.dtype
    new, m = refine_front_jit(
        state,
        p.fn_one,
        p.lower,
        p.upper,
        jnp.asarray(rs.learning_rate, dt),
        jnp.asarray(rs.penalty, dt),
        config=config,
        grad_steps=int(steps),
        n_refine=int(rs.n_refine or POP),
        eps=float(rs.eps),
        temperature=float(rs.temperature),
    )
    return new, int(m["fn_evals"]) + int(m["grad_evals"])


@functools.cache  # nsga2+refine reuses ours-default's
def _trajectory(p: Problem, config, seed: int, gens: int, hybrid: HybridSettings | None = None):
    """[(state, evaluations so far)] after 0..gens generations of the command line's run loop
    (nsga2_init, then nsga2_run a generation at a time with one run key; with ``hybrid``, a
    refinement after every ``grad_every``-th generation), and the wall time."""
    t0 = time.perf_counter()
    k_init, k_run = jax.random.split(jax.random.key(seed))
    state = nsga2_init(k_init, p.fn, p.lower, p.upper, POP, config, separate_fn=True)
    out, extra = [(state, int(state.n_evals))], 0
    for g in range(1, gens + 1):
        state, _ = nsga2_run(state, k_run, p.fn, p.lower, p.upper, config, 1, p.ref,
                             separate_fn=True)  # fmt: skip
        if hybrid is not None and g % hybrid.grad_every == 0 and hybrid.grad_steps > 0:
            state, n = _refine(p, state, hybrid, hybrid.grad_steps, config)
            extra += n
        out.append((state, int(state.n_evals) + extra))
    jax.block_until_ready(state)
    return out, time.perf_counter() - t0


def _ga_gens(config, budget: int) -> int:
    return max(1, round((budget - POP) / config.n_offspring(POP)))


def _closest(totals: list[int], budget: int) -> int:
    """Index of the total closest to the budget (the smaller on a tie)."""
    return min(range(len(totals)), key=lambda i: (abs(totals[i] - budget), totals[i]))


def run_ours(p, name, seed, budgets):
    config = GA[name]
    traj, wall = _trajectory(p, config, seed, max(_ga_gens(config, b) for b in budgets))
    out = {}
    for b in budgets:
        g = _ga_gens(config, b)
        state, evals = traj[g]
        out[b] = dict(front=_front(state.F, state.violation), evals=evals, generations=g)
    return out, wall


def run_refine(p, seed, budgets):
    """nsga2+refine: ours-default's trajectory, refined at the generation that fits the budget."""
    rs, config = RefineSettings(), ng.DEFAULT_PRESET.config
    traj, wall = _trajectory(p, config, seed, max(_ga_gens(config, b) for b in budgets))
    out = {}
    for b, steps in zip(budgets, _refine_steps(budgets), strict=True):
        t0 = time.perf_counter()
        n_ref = int(rs.n_refine or POP)
        totals = [e + (2 + steps) * min(int(np.sum(np.asarray(s.rank) == 0)), n_ref)
                  for s, e in traj[1:]]  # fmt: skip
        g = 1 + _closest(totals, b)
        state, evals = traj[g]
        new, n = _refine(p, state, rs, steps, config)
        out[b] = dict(front=_front(new.F, new.violation), evals=evals + n, generations=g,
                      refine_steps=steps, refine_evals=n)  # fmt: skip
        wall += time.perf_counter() - t0
    return out, wall


def run_hybrid(p, seed, budgets):
    hs, config = HybridSettings(), ng.DEFAULT_PRESET.config
    lam = config.n_offspring(POP)
    per_block = hs.grad_every * lam + (2 + hs.grad_steps) * (hs.n_refine or POP)
    gmax = max(hs.grad_every * (b // per_block + 2) for b in budgets)  # past every budget
    traj, wall = _trajectory(p, config, seed, gmax, hs)
    out = {}
    for b in budgets:
        g = 1 + _closest([e for _, e in traj[1:]], b)
        state, evals = traj[g]
        out[b] = dict(front=_front(state.F, state.violation), evals=evals, generations=g,
                      refinements=g // hs.grad_every)  # fmt: skip
    return out, wall


def run_pymoo(p, thesis: bool, seed, budgets):
    from pymoo.algorithms.moo.nsga2 import NSGA2
    from pymoo.core.problem import Problem as PymooProblem
    from pymoo.operators.crossover.sbx import SBX
    from pymoo.operators.mutation.pm import PM
    from pymoo.optimize import minimize

    class Gait(PymooProblem):
        def __init__(self):
            super().__init__(n_var=6, n_obj=3, n_ieq_constr=1, xl=np.asarray(p.lower),
                             xu=np.asarray(p.upper))  # fmt: skip

        def _evaluate(self, X, out, *args, **kwargs):
            F, v = p.fn(jnp.asarray(X, jnp.float32))
            F, v = np.asarray(F, np.float64), np.asarray(v, np.float64)
            out["F"] = np.where(np.isfinite(F), F, 1e9)
            out["G"] = np.where(np.isfinite(v), v, 1e9)[:, None]

    if thesis:
        c = ng.SEED_PRESET.config
        lam = c.n_offspring(POP)
        algo = NSGA2(pop_size=POP, n_offsprings=lam, crossover=SBX(prob=c.crossover_prob, eta=15),
                     mutation=PM(prob=1.0, prob_var=c.mutation_prob, eta=20))  # fmt: skip
    else:
        lam = POP
        algo = NSGA2(pop_size=POP)
    gens = {b: max(1, round((b - POP) / lam)) for b in budgets}
    want = {g + 1: b for b, g in gens.items()}  # pymoo's n_gen 1 is the initial population
    out = {}

    def callback(a):
        for b in [b for g1, b in want.items() if g1 == a.n_gen]:
            out[b] = dict(front=_front(a.pop.get("F"), a.pop.get("G")[:, 0]),
                          evals=int(a.evaluator.n_eval), generations=gens[b])  # fmt: skip

    t0 = time.perf_counter()
    minimize(Gait(), algo, ("n_gen", max(want)), seed=seed, callback=callback, verbose=False)
    return out, time.perf_counter() - t0


def run_es(p, algorithm, seed, budgets):
    es = ESSettings()
    out, wall = {}, 0.0
    for b in budgets:
        t0 = time.perf_counter()
        r = ng.run_es(p.fn, p.lower, p.upper, algorithm=algorithm, pop_size=POP,
                      generations=b // POP - 1, key=jax.random.key(seed), penalty=es.penalty,
                      bound_penalty=es.bound_penalty, std_init=es.std_init)  # fmt: skip
        jax.block_until_ready(r)
        out[b] = dict(front=_front(r.best_F, r.best_violation),
                      evals=int(np.asarray(r.history.n_evals)[-1]), generations=b // POP - 1,
                      best_F=np.asarray(r.best_F, np.float64).tolist(),
                      best_violation=float(r.best_violation))  # fmt: skip
        wall += time.perf_counter() - t0
    return out, wall


def _refine_steps(budgets) -> list[int]:
    """Refinement step counts of nsga2+refine at these budgets (see the module doc)."""
    rs, lam = RefineSettings(), ng.DEFAULT_PRESET.config.n_offspring(POP)
    cli_total = POP + ng.DEFAULT_PRESET.generations * lam + (2 + rs.steps) * POP
    return [max(1, round(rs.steps * b / cli_total)) for b in budgets]


def warm_up(p, optimisers, budgets, es_budgets) -> float:
    """Compile every program of the runs beforehand, the slow ones two at a time (a refinement
    takes minutes to compile on a 2-core CPU, an evosax run about a minute; XLA compiles with
    one core), so the runs' wall times leave compilation out. Returns the wall time."""
    from concurrent.futures import ThreadPoolExecutor

    t0 = time.perf_counter()
    configs = {GA[o] for o in optimisers if o in GA}
    if {"nsga2+refine", "hybrid"} & set(optimisers):
        configs.add(ng.DEFAULT_PRESET.config)
    for c in configs:  # one at a time: they share the gait fn's program
        k = jax.random.key(0)
        s = nsga2_init(k, p.fn, p.lower, p.upper, POP, c, separate_fn=True)
        jax.block_until_ready(nsga2_run(s, k, p.fn, p.lower, p.upper, c, 1, p.ref,
                                        separate_fn=True))  # fmt: skip
    tasks = []
    steps = set(_refine_steps(budgets)) if "nsga2+refine" in optimisers else set()
    if "hybrid" in optimisers and HybridSettings().grad_steps > 0:
        steps.add(HybridSettings().grad_steps)
    if steps:
        c = ng.DEFAULT_PRESET.config
        s0 = nsga2_init(jax.random.key(0), p.fn, p.lower, p.upper, POP, c, separate_fn=True)
        _ = refine_front_jit.lower  # makes the optioned jit before the threads race to make it
        tasks += [functools.partial(_refine, p, s0, RefineSettings(), n, c) for n in steps]
    es = [o for o in optimisers if o in ng.ES_ALGORITHMS]
    if es:
        from naogait_jax.optim import es as es_module

        _ = getattr(getattr(es_module, "_run_es", None), "lower", None)
        tasks += [functools.partial(run_es, p, a, 0, [b]) for a in es for b in es_budgets]
    with ThreadPoolExecutor(2) as pool:
        for f in [pool.submit(t) for t in tasks]:
            jax.block_until_ready(f.result())
    return time.perf_counter() - t0


def run(p, name, seed, budgets, es_budgets):
    if name in GA:
        return run_ours(p, name, seed, budgets)
    if name in ("pymoo", "pymoo-seed"):
        return run_pymoo(p, name == "pymoo-seed", seed, budgets)
    if name == "nsga2+refine":
        return run_refine(p, seed, budgets)
    if name == "hybrid":
        return run_hybrid(p, seed, budgets)
    return run_es(p, name, seed, es_budgets)


# Colour: the operator settings; line style: the engine (ours solid, pymoo dashed).
_STYLE = {
    "ours-default": dict(color="C0"),
    "ours-seed": dict(color="C1"),
    "pymoo-seed": dict(color="C1", ls="--"),
    "ours-pymoo-like": dict(color="C3"),
    "pymoo": dict(color="C3", ls="--"),
    "nsga2+refine": dict(color="C5"),
    "hybrid": dict(color="C6"),
}
_PANELS = (
    ("NSGA-II settings: ours and pymoo", ("ours-default", "ours-seed", "ours-pymoo-like",
                                          "pymoo", "pymoo-seed")),
    ("gradient refinement and the evosax baselines",
     ("ours-default", "pymoo", "nsga2+refine", "hybrid", *ng.ES_ALGORITHMS)),
)  # fmt: skip


def plot(path: Path, table: dict, optimisers, n_seeds: int) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(13, 5.6), sharey=True, constrained_layout=True)
    es_colours = plt.get_cmap("Dark2").colors
    budgets = sorted({v["budget"] for v in table.values()})
    for ax, (title, names) in zip(axes, _PANELS, strict=True):
        es_i = 0
        for opt in [o for o in names if o in optimisers]:
            rows = sorted((v for v in table.values() if v["optimiser"] == opt),
                          key=lambda v: v["budget"])  # fmt: skip
            if not rows:
                continue
            x = [np.mean(r["evals"]) for r in rows]
            if opt in ng.ES_ALGORITHMS:
                style = dict(color=es_colours[es_i % 8], ls=":", lw=1.3, marker="x", ms=5)
                es_i, alpha = es_i + 1, 0.05
            else:
                style = dict(lw=2.2, marker="o", ms=4, ls="-") | _STYLE.get(opt, {})
                alpha = 0.12
            ax.plot(x, [r["mean"] for r in rows], label=opt, **style)
            ax.fill_between(x, [r["min"] for r in rows], [r["max"] for r in rows],
                            color=style["color"], alpha=alpha, lw=0)  # fmt: skip
        ax.set_xscale("log")
        ax.set_xticks(budgets, [f"{b:,}" for b in budgets])
        ax.minorticks_off()
        ax.set_xlabel("evaluations (a gradient counts as one)")
        ax.set_title(title)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="lower left" if ax is axes[1] else "lower right", fontsize=9)
    axes[0].set_ylabel("normalised hypervolume of the feasible front")
    fig.suptitle(f"Gait problem, population 100: mean over {n_seeds} seeds, band min to max "
                 "(one reference point for all)")  # fmt: skip
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=5, help="seeds 0 .. N-1")
    ap.add_argument("--budget", type=int, nargs="+", default=[10000, 5000, 2500, 1000],
                    help="evaluations")  # fmt: skip
    ap.add_argument("--es-budgets", type=int, nargs="+", default=[10000, 5000],
                    help="budgets of the evosax baselines (a compile each: about a minute on a "
                    "2-core CPU)")  # fmt: skip
    ap.add_argument("--optimisers", nargs="+", default=list(OPTIMISERS), choices=OPTIMISERS)
    ap.add_argument("--name", default=None)
    ap.add_argument("--out-dir", default=None, help="default benchmarks/results")
    ap.add_argument("--figure", default=str(FIGURE), help="PNG path; '' for none")
    ap.add_argument("--plot-only", metavar="RECORD", help="redraw --figure from a record")
    args = ap.parse_args(argv)
    if args.plot_only:
        import json

        rec = json.loads(Path(args.plot_only).read_text())
        plot(Path(args.figure), rec["table"], rec["args"]["optimisers"], rec["args"]["seeds"])
        print(f"wrote {args.figure}")
        return 0
    env = print_environment()
    import pymoo

    env["pymoo"] = pymoo.__version__
    t_start = time.perf_counter()
    p = Problem()
    warm_s = warm_up(p, args.optimisers, sorted(args.budget), sorted(args.es_budgets))
    print(f"compiled in {warm_s:.0f} s", flush=True)
    runs = []
    for opt in args.optimisers:
        for seed in range(args.seeds):
            res, wall = run(p, opt, seed, sorted(args.budget), sorted(args.es_budgets))
            for b, r in sorted(res.items(), reverse=True):
                F = r.pop("front")
                runs.append(dict(optimiser=opt, budget=b, seed=seed, wall_s=wall,
                                 front=F.tolist(), **r))  # fmt: skip
                print(f"{opt:22s} budget {b:6d} seed {seed}: {len(F):3d} front gaits, "
                      f"{r['evals']} evaluations", flush=True)  # fmt: skip
            print(f"{opt:22s} seed {seed}: {wall:.1f} s (all budgets)", flush=True)
    fronts = [np.asarray(r["front"]) for r in runs if len(r["front"])]
    union = np.concatenate(fronts)
    ideal, nadir = union.min(0), union.max(0)
    scale = np.where(nadir > ideal, nadir - ideal, 1.0)
    ref = np.full(3, 1.1)
    for r in runs:
        F = np.asarray(r["front"])
        r["hv"] = hypervolume_host((F - ideal) / scale, ref) if len(F) else 0.0
    table = {}
    for b in sorted({r["budget"] for r in runs}, reverse=True):
        for opt in args.optimisers:
            rs = sorted((r for r in runs if r["optimiser"] == opt and r["budget"] == b),
                        key=lambda r: r["seed"])  # fmt: skip
            if not rs:
                continue
            hv = [r["hv"] for r in rs]
            table[f"{opt}@{b}"] = dict(optimiser=opt, budget=b, hv=hv, mean=float(np.mean(hv)),
                                       min=float(np.min(hv)), max=float(np.max(hv)),
                                       evals=[r["evals"] for r in rs])  # fmt: skip
            print(f"{opt:22s} budget {b:6d}: HV {' / '.join(f'{h:.3f}' for h in hv)}, "
                  f"mean {np.mean(hv):.3f}; evaluations {min(table[f'{opt}@{b}']['evals'])}-"
                  f"{max(table[f'{opt}@{b}']['evals'])}")  # fmt: skip
    ratios = {}
    for a, b in (("ours-default@10000", "pymoo@10000"), ("ours-default@5000", "pymoo@10000"),
                 ("ours-default@5000", "pymoo@5000")):  # fmt: skip
        if a in table and b in table:
            ratios[f"{a} / {b}"] = table[a]["mean"] / table[b]["mean"]
            print(f"mean HV {a} / {b} = {ratios[f'{a} / {b}']:.3f}")
    wall = time.perf_counter() - t_start
    print(f"total wall time {wall:.0f} s")
    settings = dict(refine=asdict(RefineSettings()), hybrid=asdict(HybridSettings()),
                    es=asdict(ESSettings()), pop_size=POP)  # fmt: skip
    record = dict(env=env, args=vars(args), settings=settings, ideal=ideal.tolist(),
                  nadir=nadir.tolist(), ref_normalised=ref.tolist(), table=table, ratios=ratios,
                  warm_up_s=warm_s, wall_s=wall, runs=runs)  # fmt: skip
    path = write_record(args.name or f"gait_optimisers_{jax.default_backend()}", record,
                        Path(args.out_dir) if args.out_dir else None)  # fmt: skip
    print(f"wrote {path}")
    if args.figure:
        plot(Path(args.figure), table, args.optimisers, args.seeds)
        print(f"wrote {args.figure}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
