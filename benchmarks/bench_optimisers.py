"""Benchmark: hypervolume per second and per evaluation of three optimisers on the gait problem.

The gait problem (``naogait_jax.gait.problem.gait_problem(DEFAULT_CONFIG)``,
bounds ``PARAM_BOUNDS``), the
seed's preset (population 100, crossover 0.7, mutation 0.01 per gene, generation gap 0.95), the
same seeds for every method:

* ``nsga2``: NSGA-II alone. ``nsga2_init`` and chained ``nsga2_run`` calls of ``--chunk``
  generations, which is bitwise ``ng.nsga2`` with the same key (``--check`` verifies it).
* ``nsga2+refine(S)``: NSGA-II to a budget of G generations (the same states as ``nsga2``), then
  ``S`` gradient steps on its first front: the refinement of ``--algo nsga2+refine`` (optax Adam,
  the CLI's defaults: learning rate 0.01, penalty 10, eps 1, the whole front), done by
  ``naogait_jax.optim.hybrid.refine_front``, which the CLI and ``ng.hybrid`` both refine with. One
  point per budget in ``--budgets``.
* ``hybrid(E:S)``: ``ng.hybrid``, a refinement of ``S`` steps every ``E`` GA generations, run
  as chained calls of its compiled loop (``--check`` verifies it against ``ng.hybrid``).

Every method starts from the same initial population per seed (same key, same ``nsga2_init``).
Hypervolume: exact (moocore, ``hypervolume_host``) of the feasible non-dominated members of the
population, against one reference point for all methods and seeds: ``default_ref_point`` (worst
plus 10% of the range) of the union of every method's final feasible first front over all seeds,
so that no final front is cut off. ``hv_init_ref`` is also recorded, against ``default_ref_point``
of the first seed's initial population; it is not the headline because a few feasible random
gaits have E of tens of millions of J, which leaves that hypervolume blind to E. The in-run
hypervolume history is off (``hv_backend="none"``) so no method pays for it.

Cost: (i) wall time of the compiled work, summed over the chained calls (each blocked on), the
initial population included; compile time is reported apart (all programs are compiled ahead of
time, concurrently in threads, and each is called once untimed before the timed seeds). (ii)
Evaluations, counted as ``ng.hybrid`` counts them: forward evaluations (GA children, the initial
population, a refinement's start and end) plus ``value_and_grad`` calls (one per refined front
member per step), i.e. a gradient counts as one evaluation; and cost-weighted, a gradient counted
as ``r`` evaluations, where ``r`` is the measured time of a vmapped ``value_and_grad`` call of the
gait problem over ``pop`` points divided by that of the forward call.

Run:  python benchmarks/bench_optimisers.py --small             # CPU smoke run: ~6 minutes
      python benchmarks/bench_optimisers.py --seeds 3 --gens 50 --ga-gens 300 \
          --budgets 10,20,50 --refine-steps 20 --hybrid 10:5      # CPU: ~15 minutes
      python benchmarks/bench_optimisers.py --seeds 10 --ga-gens 1000   # GPU: the full run
      python benchmarks/bench_optimisers.py --plot-only benchmarks/results/optimisers_gpu.json
Writes benchmarks/results/<--name, default optimisers_<platform>>.json (after every seed) and
the figure docs/figures/optimisers_hv.png (``--figure``; needs matplotlib).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from _timing import measure, print_environment, write_record, xla_cost  # noqa: E402

from naogait_jax import xla_options  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
FIGURE = ROOT / "docs" / "figures" / "optimisers_hv.png"

# The refinement settings of the CLI (RefineSettings / HybridSettings defaults).
LEARNING_RATE, PENALTY, EPS, TEMPERATURE = 0.01, 10.0, 1.0, 0.0


def _ints(text: str) -> list[int]:
    return [int(s) for s in text.split(",") if s.strip()]


def _pairs(text: str) -> list[tuple[int, int]]:
    out = []
    for s in text.split(","):
        if s.strip():
            e, k = s.split(":")
            out.append((int(e), int(k)))
    return out


class Problem:
    """The gait problem, its bounds, the preset and the compiled programs of every method."""

    def __init__(self, pop: int):
        from naogait_jax.gait.params import DEFAULT_CONFIG, PARAM_BOUNDS
        from naogait_jax.gait.problem import gait_problem
        from naogait_jax.optim.nsga2 import SEED_PRESET

        self.fn, self.fn_one = gait_problem(DEFAULT_CONFIG)
        self.dt = jnp.result_type(float)
        self.lower = jnp.asarray(PARAM_BOUNDS[0].to_array(), self.dt)
        self.upper = jnp.asarray(PARAM_BOUNDS[1].to_array(), self.dt)
        self.pop = pop
        self.config = dataclasses.replace(SEED_PRESET.config, hv_backend="none")
        self.lam = self.config.n_offspring(pop)
        self.lr = jnp.asarray(LEARNING_RATE, self.dt)
        self.penalty = jnp.asarray(PENALTY, self.dt)
        self.ref0 = jnp.zeros(3, self.dt)  # hybrid's in-loop hypervolume is off (use_hv=False)

    def keys(self, seed: int):
        return jax.random.split(jax.random.key(seed))  # (k_init, k_run), as ng.nsga2

    # --------------------------------------------------------------------- the programs

    def init_fn(self):
        from naogait_jax.optim.nsga2 import nsga2_init

        return lambda k: nsga2_init(k, self.fn, self.lower, self.upper, self.pop, self.config)

    def ga_fn(self, gens: int):
        from naogait_jax.optim.nsga2 import nsga2_run

        def run(state, key):
            return nsga2_run(state, key, self.fn, self.lower, self.upper, self.config, gens)[0]

        return run

    def refine_fn(self, steps: int):
        """NSGA-II state -> (refined, re-ranked state, (n_fn, n_grad) counted evaluations)."""
        from naogait_jax.optim.hybrid import refine_front

        def run(state, lower, upper, lr, penalty):
            new, m = refine_front(
                state,
                self.fn_one,
                lower,
                upper,
                lr,
                penalty,
                config=self.config,
                grad_steps=steps,
                n_refine=self.pop,
                eps=EPS,
                temperature=TEMPERATURE,
            )
            return new, (m["fn_evals"], m["grad_evals"])

        return run

    def hybrid_lower(self, state, key, every: int, steps: int, gens: int):
        """Lowered ``ng.hybrid`` loop of ``gens // every`` outer iterations (no remainder)."""
        from naogait_jax.optim.hybrid import _hybrid_loop

        return _hybrid_loop.lower(
            state,
            key,
            self.lower,
            self.upper,
            self.ref0,
            self.lr,
            self.penalty,
            fn_batch=self.fn,
            fn_one=self.fn_one,
            config=self.config,
            n_outer=gens // every,
            grad_every=every,
            rem=0,
            grad_steps=steps,
            n_refine=self.pop,
            optimizer=None,
            eps=EPS,
            temperature=TEMPERATURE,
            use_hv=False,
        )


def _compile_all(lowered: dict[str, object], threads: int) -> tuple[dict, dict, float]:
    """Compile lowered programs concurrently; returns (compiled, seconds each, wall seconds)."""

    def one(item):
        name, low = item
        t0 = time.perf_counter()
        c = low.compile()
        return name, c, time.perf_counter() - t0

    t0 = time.perf_counter()
    with ThreadPoolExecutor(max_workers=max(1, threads)) as ex:
        done = list(ex.map(one, lowered.items()))
    wall = time.perf_counter() - t0
    return {n: c for n, c, _ in done}, {n: s for n, _, s in done}, wall


def _timed(call, *args):
    t0 = time.perf_counter()
    out = jax.block_until_ready(call(*args))
    return out, time.perf_counter() - t0


def ratio_programs(p: Problem):
    """(X, forward, value_and_grad): vmapped calls of the gait problem over ``pop`` points."""

    def fwd(X):
        return jax.vmap(p.fn_one)(X)

    def loss(x):
        F, v = p.fn_one(x)
        return jnp.sum(F) + v

    def vg(X):
        return jax.vmap(jax.value_and_grad(loss))(X)

    rng = np.random.default_rng(0)
    X = jnp.asarray(
        rng.uniform(np.asarray(p.lower), np.asarray(p.upper), (p.pop, p.lower.shape[0])), p.dt
    )
    return X, fwd, vg


def grad_cost_ratio(p: Problem, X, compiled: dict, compile_s: dict, repeat: int) -> dict:
    """Time of the value_and_grad call / the forward call (medians), and XLA's flop ratio."""
    out = {}
    for name in ("forward", "value_and_grad"):
        c = compiled[name]
        t = measure(lambda i, c=c: c(X), warmup=2, repeat=repeat)
        out[name] = {"compile_s": compile_s[name], **t.as_dict(), "flops": xla_cost(c)["flops"]}
    out["batch"] = p.pop
    out["ratio"] = out["value_and_grad"]["median_s"] / out["forward"]["median_s"]
    out["flops_ratio"] = out["value_and_grad"]["flops"] / max(out["forward"]["flops"], 1.0)
    return out


def _hv(F, v, ref) -> float:
    from naogait_jax.optim.hypervolume import hypervolume_host

    return hypervolume_host(F, ref, v)


def _point(gens, seconds, n_fn, n_grad, state, ref_init) -> dict:
    """One measured point; ``_F``, ``_v``, ``_front`` (numpy) are dropped before writing."""
    F = np.asarray(state.F, np.float64)
    v = np.asarray(state.violation, np.float64)
    front = (np.asarray(state.rank) == 0) & (v <= 0)
    return {
        "generations": int(gens),
        "seconds": float(seconds),
        "n_evals_fn": int(n_fn),
        "n_evals_grad": int(n_grad),
        "n_evals": int(n_fn + n_grad),
        "hv_init_ref": _hv(F, v, ref_init),
        "feasible_fraction": float(np.mean(v <= 0)),
        "n_front": int(front.sum()),
        "_F": F,
        "_v": v,
        "_front": front,
    }


def final_ref_point(runs: list[dict]) -> np.ndarray:
    """``default_ref_point`` of the union of every method's final feasible first front."""
    from naogait_jax.optim.hypervolume import default_ref_point

    P = [
        pt["_F"][pt["_front"]] for run in runs for pts in run["methods"].values() for pt in pts[-1:]
    ]
    P = np.concatenate(P)
    return default_ref_point(P, np.zeros(len(P)))


def set_hypervolumes(runs: list[dict], ref: np.ndarray) -> None:
    for run in runs:
        for pts in run["methods"].values():
            for pt in pts:
                pt["hv"] = _hv(pt["_F"], pt["_v"], ref)


def _public(runs: list[dict]) -> list[dict]:
    return [
        {
            "seed": run["seed"],
            "methods": {
                m: [{k: v for k, v in pt.items() if not k.startswith("_")} for pt in pts]
                for m, pts in run["methods"].items()
            },
        }
        for run in runs
    ]


def run_seed(seed, p, prog, args, ref, hybrid_settings) -> dict:
    """Every method for one seed; returns {method: [points]} (``ref``: for ``hv_init_ref``)."""
    k_init, k_run = p.keys(seed)
    s0, t_init = _timed(prog["init"], k_init)
    out: dict[str, list] = {}

    # NSGA-II, with the refinement branches at the budgets.
    ga = out.setdefault("nsga2", [_point(0, t_init, p.pop, 0, s0, ref)])
    s, t = s0, t_init
    for c in range(args.ga_gens // args.chunk):
        s, dt = _timed(prog["ga"], s, k_run)
        t += dt
        g = (c + 1) * args.chunk
        n_fn = p.pop + p.lam * g
        ga.append(_point(g, t, n_fn, 0, s, ref))
        if g in args.budgets:
            for steps in args.refine_steps:
                (r, (rf, rg)), dt_r = _timed(
                    prog[f"refine{steps}"], s, p.lower, p.upper, p.lr, p.penalty
                )
                pt = _point(g, t + dt_r, n_fn + int(rf), int(rg), r, ref)
                pt["refine_seconds"] = dt_r
                out.setdefault(f"nsga2+refine({steps})", []).append(pt)

    # The hybrid: chained calls of its compiled loop.
    for every, steps in hybrid_settings:
        name = f"hybrid({every}:{steps})"
        call = prog[name]
        chunk = prog[f"{name}.chunk"]
        pts = out.setdefault(name, [_point(0, t_init, p.pop, 0, s0, ref)])
        s, t, n_fn, n_grad = s0, t_init, p.pop, 0
        for c in range(args.gens // chunk):
            (s, _, rm, _), dt = _timed(call, s, k_run, p.lower, p.upper, p.ref0, p.lr, p.penalty)
            t += dt
            n_fn += p.lam * chunk + int(np.sum(rm["fn_evals"]))
            n_grad += int(np.sum(rm["grad_evals"]))
            pts.append(_point((c + 1) * chunk, t, n_fn, n_grad, s, ref))
    return out


def check_equal(p: Problem, prog, args, hybrid_settings) -> dict:
    """Chained calls against ng.nsga2 / ng.hybrid (same key): bitwise the same final X?"""
    from naogait_jax.optim.hybrid import hybrid
    from naogait_jax.optim.nsga2 import nsga2

    key = jax.random.key(args.seeds_from)
    k_init, k_run = p.keys(args.seeds_from)
    res = {}
    s = prog["init"](k_init)
    for _ in range(2):
        s = prog["ga"](s, k_run)
    r = nsga2(
        p.fn, p.lower, p.upper, pop_size=p.pop, generations=2 * args.chunk, key=key,
        config=p.config,
    )  # fmt: skip
    res["nsga2"] = bool(np.array_equal(np.asarray(s.X), np.asarray(r.X)))
    every, steps = hybrid_settings[0]
    name = f"hybrid({every}:{steps})"
    chunk = prog[f"{name}.chunk"]
    s = prog["init"](k_init)
    for _ in range(2):
        s = prog[name](s, k_run, p.lower, p.upper, p.ref0, p.lr, p.penalty)[0]
    h = hybrid(
        p.fn, p.fn_one, p.lower, p.upper, pop_size=p.pop, generations=2 * chunk, key=key,
        grad_every=every, grad_steps=steps, nsga2_config=p.config,
    )  # fmt: skip
    res[name] = bool(np.allclose(np.asarray(s.X), np.asarray(h.X), rtol=0, atol=1e-6))
    print(f"chained calls equal the library calls: {res}", flush=True)
    return res


def _mean_std(x) -> tuple[float, float]:
    x = np.asarray([v for v in x if np.isfinite(v)], float)
    if len(x) == 0:
        return math.nan, math.nan
    return float(x.mean()), float(x.std(ddof=1)) if len(x) > 1 else 0.0


def summarise(record: dict) -> dict:
    """Per method and generation count: mean and spread over seeds (seconds, evaluations, HV).

    Paired with NSGA-II on the same seed (same initial population): ``gain_same_gens`` is the
    method's HV minus NSGA-II's after as many GA generations; ``gain_same_seconds``,
    ``gain_same_evals`` and ``gain_same_weighted`` minus NSGA-II's HV at the same wall time /
    evaluations / cost-weighted evaluations (linear in log-cost between NSGA-II's measured
    points; NaN beyond NSGA-II's largest budget, so such seeds are left out of the mean).
    """
    ratio = record["grad_cost"]["ratio"]
    summary: dict[str, list] = {}
    methods = sorted({m for run in record["runs"] for m in run["methods"]})

    def cost(q, key):
        if key == "weighted":
            return q["n_evals_fn"] + ratio * q["n_evals_grad"]
        return q[key]

    for m in methods:
        by_g: dict[int, list] = {}
        for run in record["runs"]:
            base = run["methods"]["nsga2"]
            hv_at_g = {q["generations"]: q["hv"] for q in base}
            for pt in run["methods"].get(m, []):
                q = dict(pt)
                q["gain_same_gens"] = pt["hv"] - hv_at_g.get(pt["generations"], math.nan)
                for key, name in (
                    ("seconds", "seconds"),
                    ("n_evals", "evals"),
                    ("weighted", "weighted"),
                ):
                    xb = np.log([cost(b, key) for b in base])
                    x = math.log(cost(pt, key))
                    hb = np.interp(x, xb, [b["hv"] for b in base], left=math.nan, right=math.nan)
                    q[f"gain_same_{name}"] = pt["hv"] - float(hb)
                by_g.setdefault(pt["generations"], []).append(q)
        rows = []
        for g in sorted(by_g):
            pts = by_g[g]
            hv = np.array([q["hv"] for q in pts])
            sec = np.array([q["seconds"] for q in pts])
            nf = np.array([q["n_evals_fn"] for q in pts], float)
            ng = np.array([q["n_evals_grad"] for q in pts], float)
            row = {
                "generations": g,
                "n_seeds": len(pts),
                "hv_mean": float(hv.mean()),
                "hv_std": float(hv.std(ddof=1)) if len(hv) > 1 else 0.0,
                "hv_min": float(hv.min()),
                "hv_max": float(hv.max()),
                "hv_init_ref_mean": float(np.mean([q["hv_init_ref"] for q in pts])),
                "seconds_median": float(np.median(sec)),
                "seconds_mean": float(sec.mean()),
                "n_evals_mean": float((nf + ng).mean()),
                "n_evals_weighted_mean": float((nf + ratio * ng).mean()),
                "n_front_mean": float(np.mean([q["n_front"] for q in pts])),
            }
            if m != "nsga2":
                for name in ("gens", "seconds", "evals", "weighted"):
                    vals = [q[f"gain_same_{name}"] for q in pts]
                    mu, sd = _mean_std(vals)
                    row[f"gain_same_{name}_mean"] = mu
                    row[f"gain_same_{name}_std"] = sd
                    row[f"gain_same_{name}_n"] = int(np.sum(np.isfinite(vals)))
            rows.append(row)
        summary[m] = rows
    return summary


def _style(method: str):
    if method == "nsga2":
        return {"color": "black", "marker": "o", "ls": "-"}
    if method.startswith("nsga2+refine"):
        return {"color": "tab:blue", "marker": "s", "ls": "--"}
    return {"color": None, "marker": "^", "ls": "-"}


def plot(record: dict, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    summary = record["summary"]
    ratio = record["grad_cost"]["ratio"]
    env = record["env"]
    fig, axes = plt.subplots(1, 3, figsize=(16, 5.2), sharey=True)
    xs = (
        ("n_evals_mean", "evaluations (a gradient = 1)"),
        ("n_evals_weighted_mean", f"cost-weighted evaluations (a gradient = {ratio:.2f})"),
        ("seconds_median", "wall time of the compiled work [s]"),
    )
    hybrid_colors = iter(["tab:red", "tab:orange", "tab:green", "tab:purple", "tab:brown"])
    refine_ls = iter(["--", ":", "-."])
    styles = {}
    order = lambda m: (m.startswith("hybrid"), m.startswith("nsga2+refine"), m)
    summary = {m: summary[m] for m in sorted(summary, key=order)}
    for m in summary:
        st = _style(m)
        if m.startswith("hybrid"):
            st["color"] = next(hybrid_colors, "tab:gray")
        elif m.startswith("nsga2+refine"):
            st["ls"] = next(refine_ls, "--")
        styles[m] = st
    for ax, (key, label) in zip(axes, xs, strict=True):
        for m, rows in summary.items():
            rows = [r for r in rows if r["generations"] > 0]  # the common start: left out
            x = np.array([r[key] for r in rows])
            y = np.array([r["hv_mean"] for r in rows])
            lo = np.array([r["hv_min"] for r in rows])
            hi = np.array([r["hv_max"] for r in rows])
            st = styles[m]
            ax.plot(x, y, label=m, color=st["color"], marker=st["marker"], ls=st["ls"], ms=4)
            ax.fill_between(x, lo, hi, color=st["color"], alpha=0.12, lw=0)
        ax.set_xscale("log")
        ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        ax.set_xlabel(label)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("hypervolume (mean; band: min-max over seeds)")
    axes[0].legend(fontsize=9, loc="lower right")
    n_seeds = len(record["runs"])
    where = env["device_kind"]
    if env["platform"] == "cpu":
        where = f"CPU: {env['cpu']}, {env['cpu_count']} cores"
    fig.suptitle(f"Gait problem, population {record['pop']}, {n_seeds} seeds, {where}", fontsize=12)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--seeds", type=int, default=3, help="number of seeds")
    ap.add_argument("--seeds-from", type=int, default=0, help="first seed")
    ap.add_argument("--pop", type=int, default=None, help="population (default: the preset's)")
    ap.add_argument("--gens", type=int, default=200, help="largest GA budget (generations)")
    ap.add_argument(
        "--ga-gens",
        type=int,
        default=None,
        help="NSGA-II alone runs on to this many generations (default --gens): the baseline at "
        "the other methods' cost",
    )
    ap.add_argument("--chunk", type=int, default=10, help="GA generations per compiled call")
    ap.add_argument(
        "--budgets",
        type=_ints,
        default=[10, 20, 50, 100, 200],
        help="budgets (generations) refined by nsga2+refine; multiples of --chunk",
    )
    ap.add_argument(
        "--refine-steps",
        type=_ints,
        default=[20, 100],
        help="nsga2+refine gradient steps (comma-separated; CLI default 100)",
    )
    ap.add_argument(
        "--hybrid",
        type=_pairs,
        default=[(10, 5), (25, 25)],
        help="hybrid settings grad_every:grad_steps (comma-separated)",
    )
    ap.add_argument(
        "--small",
        action="store_true",
        help="CPU smoke run: 2 seeds, 20 generations, 5-step refinements",
    )
    ap.add_argument("--repeat", type=int, default=10, help="timed calls of the cost ratio")
    ap.add_argument("--threads", type=int, default=8, help="concurrent compiles")
    ap.add_argument(
        "--time-limit",
        type=float,
        default=None,
        help="start no seed after this many seconds once --min-seeds are done",
    )
    ap.add_argument("--min-seeds", type=int, default=3, help="seeds run whatever the limit")
    ap.add_argument(
        "--check",
        action="store_true",
        help="also check chained calls against ng.nsga2 / ng.hybrid (compiles both)",
    )
    ap.add_argument("--name", default=None, help="record name (default optimisers_<platform>)")
    ap.add_argument("--figure", default=str(FIGURE), help="figure path ('' for none)")
    ap.add_argument("--plot-only", default=None, help="redraw the figure from a JSON record")
    args = ap.parse_args(argv)

    if args.plot_only:
        import json

        record = json.loads(Path(args.plot_only).read_text())
        print(f"wrote {plot(record, Path(args.figure))}")
        return 0
    if args.small:
        args.seeds, args.gens, args.chunk = min(args.seeds, 2), 20, 5
        args.budgets, args.refine_steps, args.hybrid = [10, 20], [5], [(5, 2)]
    t_start = time.perf_counter()
    env = print_environment()
    import moocore

    env["moocore"] = moocore.__version__
    from naogait_jax.optim.hypervolume import default_ref_point
    from naogait_jax.optim.nsga2 import SEED_PRESET

    pop = args.pop or SEED_PRESET.pop_size
    args.ga_gens = max(args.ga_gens or args.gens, args.gens)
    if args.ga_gens % args.chunk or args.gens % args.chunk:
        raise SystemExit("--gens and --ga-gens must be multiples of --chunk")
    if any(b % args.chunk or b > args.gens for b in args.budgets):
        raise SystemExit("--gens and every --budgets entry must be multiples of --chunk <= gens")
    p = Problem(pop)
    seeds = list(range(args.seeds_from, args.seeds_from + args.seeds))

    # Lower everything (Python, one at a time), compile concurrently.
    k_init, k_run = p.keys(seeds[0])
    lowered = {"init": xla_options.jit(p.init_fn()).lower(k_init)}
    s0 = jax.eval_shape(p.init_fn(), k_init)
    lowered["ga"] = xla_options.jit(p.ga_fn(args.chunk)).lower(s0, k_run)
    for steps in args.refine_steps:
        lowered[f"refine{steps}"] = xla_options.jit(p.refine_fn(steps)).lower(
            s0, p.lower, p.upper, p.lr, p.penalty
        )
    chunks = {}
    for every, steps in args.hybrid:
        name = f"hybrid({every}:{steps})"
        chunks[name] = math.lcm(every, args.chunk)
        if args.gens % chunks[name]:
            raise SystemExit(f"--gens must be a multiple of lcm(grad_every, chunk) for {name}")
        lowered[name] = p.hybrid_lower(s0, k_run, every, steps, chunks[name])
    X_ratio, fwd, vg = ratio_programs(p)
    lowered["forward"] = xla_options.jit(fwd).lower(X_ratio)
    lowered["value_and_grad"] = xla_options.jit(vg).lower(X_ratio)
    print(f"compiling {len(lowered)} programs ({', '.join(lowered)}) ...", flush=True)
    prog, compile_s, compile_wall = _compile_all(lowered, args.threads)
    for n, s in compile_s.items():
        print(f"  compile {n:22s} {s:7.1f} s", flush=True)
    print(f"  compile wall (concurrent) {compile_wall:7.1f} s", flush=True)
    for n, c in chunks.items():
        prog[f"{n}.chunk"] = c

    ratio = grad_cost_ratio(p, X_ratio, prog, compile_s, args.repeat)
    print(
        f"value_and_grad / forward over {pop} gaits: x{ratio['ratio']:.2f} in time "
        f"({ratio['forward']['median_s'] * 1e3:.2f} vs "
        f"{ratio['value_and_grad']['median_s'] * 1e3:.2f} ms), x{ratio['flops_ratio']:.2f} in "
        "XLA's flop count",
        flush=True,
    )

    # hv_init_ref: against default_ref_point of the first seed's initial population.
    s_ref = prog["init"](k_init)
    ref_init = default_ref_point(np.asarray(s_ref.F), np.asarray(s_ref.violation))
    print(f"initial-population reference point {ref_init}", flush=True)

    # Warm-up: every program once, untimed.
    t0 = time.perf_counter()
    s = jax.block_until_ready(prog["ga"](s_ref, k_run))
    for steps in args.refine_steps:
        jax.block_until_ready(prog[f"refine{steps}"](s, p.lower, p.upper, p.lr, p.penalty))
    for n in chunks:
        jax.block_until_ready(prog[n](s_ref, k_run, p.lower, p.upper, p.ref0, p.lr, p.penalty))
    warm_s = time.perf_counter() - t0

    record = {
        "env": env,
        "args": {k: v for k, v in vars(args).items() if k != "plot_only"},
        "pop": pop,
        "n_offspring": p.lam,
        "nsga2_config": dataclasses.asdict(p.config),
        "refine": {"learning_rate": LEARNING_RATE, "penalty": PENALTY, "eps": EPS},
        "ref_point": None,
        "ref_point_rule": "default_ref_point of the union of every method's final feasible "
        "first front over all seeds (worst + 10% of the range)",
        "ref_point_init": ref_init,
        "compile_s": compile_s,
        "compile_wall_s": compile_wall,
        "compile_threads": args.threads,
        "warmup_s": warm_s,
        "grad_cost": ratio,
        "hybrid_chunk": chunks,
        "runs": [],
    }
    if args.check:
        record["check"] = check_equal(p, prog, args, args.hybrid)
    name_out = args.name or f"optimisers_{env['platform']}"
    runs: list[dict] = []

    def save():
        ref = final_ref_point(runs)
        set_hypervolumes(runs, ref)
        record["ref_point"] = ref
        record["runs"] = _public(runs)
        record["summary"] = summarise(record)
        return write_record(name_out, record)

    for seed in seeds:
        late = args.time_limit is not None and time.perf_counter() - t_start > args.time_limit
        if late and len(runs) >= args.min_seeds:
            print(f"time limit reached: {len(runs)} of {len(seeds)} seeds", flush=True)
            break
        t0 = time.perf_counter()
        methods = run_seed(seed, p, prog, args, ref_init, args.hybrid)
        runs.append({"seed": seed, "methods": methods})
        line = " | ".join(
            f"{m} {pts[-1]['hv_init_ref']:.4g} ({pts[-1]['seconds']:.2f} s)"
            for m, pts in methods.items()
        )
        print(f"seed {seed} ({time.perf_counter() - t0:.1f} s), HV (initial ref): {line}")
        save()  # after every seed: a crash keeps the rest
    record["total_s"] = time.perf_counter() - t_start
    path = save()
    print(f"wrote {path}; reference point {record['ref_point']}")

    for m, rows in record["summary"].items():
        for r in rows:
            if r["generations"] in args.budgets:
                print(
                    f"{m:20s} G {r['generations']:4d}: HV {r['hv_mean']:.4g} ± {r['hv_std']:.2g}"
                    f"  evals {r['n_evals_mean']:8.0f} (weighted {r['n_evals_weighted_mean']:8.0f})"
                    f"  {r['seconds_median']:.3f} s",
                    flush=True,
                )
    if args.figure:
        try:
            print(f"wrote {plot(record, Path(args.figure))}")
        except ImportError:
            print("matplotlib missing: no figure (redraw with --plot-only)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
