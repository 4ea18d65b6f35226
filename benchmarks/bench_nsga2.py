"""Benchmark: our JAX NSGA-II against pymoo's, then time per generation against population size.

Part 1, same budget for both (pop 100, 200 generations = 20,100 evaluations; pymoo is run to
that evaluation count) on ZDT1 (30 variables) and DTLZ2 (3 objectives, 12 variables): warm wall
time of a whole run (ours: init + jit-compiled scan including the in-scan hypervolume history,
compile time reported apart; pymoo: ``minimize`` with its default NSGA-II), final hypervolume
(moocore, the problem's reference point) averaged over the timed seeds, and the ratios.

Part 2, time per generation for pop 100 .. ``--max-pop`` (default 10,000; on a GPU use up to
100,000), with the hypervolume history off (``hv_backend="none"``): the pure algorithm. Two
figures per size: generations 1..G from a random start (many fronts: the costly phase of the
sort) and G generations after ``--burn-in`` generations (a converged population, few fronts).

Part 3 (``--work-of RECORD``): the work of one generation at each size of a part-2 record (a
GPU's, say), counted by XLA at the same shapes for this machine's default device: flops, bytes
accessed, and the bit-packed domination relation's traffic, with the sort's fronts as the
record's run peeled them after burn-in; and the fraction of the record's device's peak that its
measured time per generation reaches. Flops do not depend on the device; bytes do (fusion).

Run:  python benchmarks/bench_nsga2.py [--max-pop 2000] [--skip-pymoo]
      python benchmarks/bench_nsga2.py --work-of benchmarks/results/nsga2_gpu.json
Writes benchmarks/results/<--name, default nsga2_<platform>>.json (part 3:
<record>_work_<platform>.json).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from _timing import aot_compile, measure, print_environment, write_record, xla_cost  # noqa: E402

from naogait_jax.optim.hypervolume import hypervolume_host  # noqa: E402
from naogait_jax.optim.nsga2 import PYMOO_CONFIG, NSGA2Config, nsga2_init, nsga2_run  # noqa: E402
from naogait_jax.optim.nsga2_steps import step as nsga2_step_fn  # noqa: E402
from naogait_jax.optim.problems import get_problem  # noqa: E402

POP_SIZES = (100, 300, 1000, 3000, 10000, 30000, 100000)
SLOW_CALL_S = 20.0  # a warm call slower than this is timed once only
# Datasheet peaks (float32 without tensor cores, FMA as 2 flops; memory bandwidth) of the cards
# the GPU records come from.
PEAKS = {
    "NVIDIA H100 80GB HBM3": {"flops": 67e12, "bytes_per_s": 3.35e12},
    "NVIDIA H200": {"flops": 67e12, "bytes_per_s": 4.8e12},
}


def _pymoo_run(name: str, n_var: int, pop: int, gens: int, seed: int):
    from pymoo.algorithms.moo.nsga2 import NSGA2
    from pymoo.optimize import minimize
    from pymoo.problems import get_problem as pymoo_problem

    kw = {"n_var": n_var, "n_obj": 3} if name == "dtlz2" else {"n_var": n_var}
    res = minimize(
        pymoo_problem(name, **kw),
        NSGA2(pop_size=pop),
        ("n_eval", pop * (gens + 1)),
        seed=seed,
        verbose=False,
    )
    return res.algorithm.pop


def compare_with_pymoo(name: str, pop: int, gens: int, repeat: int, pymoo_repeat: int, skip: bool):
    p = get_problem(name)
    cfg = PYMOO_CONFIG  # pymoo's operators: the same algorithm as the one it is timed against
    dt = jnp.result_type(float)
    lo, up, ref = (jnp.asarray(a, dt) for a in (p.lower, p.upper, p.ref_point))

    def run(key, lo, up, ref):
        k_init, k_run = jax.random.split(key)
        s = nsga2_init(k_init, p.fn, lo, up, pop, cfg)
        return nsga2_run(s, k_run, p.fn, lo, up, cfg, gens, ref)

    compiled, compile_s = aot_compile(run, jax.random.key(0), lo, up, ref)
    finals = {}

    def ours(i):
        out = compiled(jax.random.key(i), lo, up, ref)
        finals[i] = out[0]
        return out

    t_ours = measure(ours, warmup=1, repeat=repeat)
    hv_ours = [
        hypervolume_host(np.asarray(s.F), p.ref_point, np.asarray(s.violation))
        for i, s in finals.items()
        if i >= 1
    ]
    rec = {
        "problem": name,
        "n_var": len(p.lower),
        "pop_size": pop,
        "generations": gens,
        "evaluations": pop * (gens + 1),
        "ours": {
            "compile_s": compile_s,
            **t_ours.as_dict(),
            "hv_mean": float(np.mean(hv_ours)),
            "hv": hv_ours,
        },
    }
    line = (
        f"{name:6s} ours: compile {compile_s:6.2f} s, run {t_ours.median_s * 1e3:8.1f} ms, "
        f"HV {np.mean(hv_ours):.4f}"
    )
    if not skip:
        pops = {}

        def theirs(i):
            pops[i] = _pymoo_run(name, len(p.lower), pop, gens, seed=i)

        t_py = measure(theirs, warmup=1, repeat=pymoo_repeat)
        hv_py = [
            hypervolume_host(q.get("F"), p.ref_point, q.get("CV")[:, 0])
            for i, q in pops.items()
            if i >= 1
        ]
        rec["pymoo"] = {**t_py.as_dict(), "hv_mean": float(np.mean(hv_py)), "hv": hv_py}
        rec["speedup_vs_pymoo"] = t_py.median_s / t_ours.median_s
        rec["hv_ratio_ours_over_pymoo"] = float(np.mean(hv_ours) / np.mean(hv_py))
        line += (
            f" | pymoo: run {t_py.median_s * 1e3:8.1f} ms, HV {np.mean(hv_py):.4f}"
            f" | speed x{rec['speedup_vs_pymoo']:.1f},"
            f" HV ratio {rec['hv_ratio_ours_over_pymoo']:.4f}"
        )
    print(line, flush=True)
    return rec


def time_per_generation(name: str, pop: int, gens: int, burn_in: int, repeat: int):
    p = get_problem(name)
    cfg = dataclasses.replace(PYMOO_CONFIG, hv_backend="none")  # the operators of its records
    dt = jnp.result_type(float)
    lo, up = jnp.asarray(p.lower, dt), jnp.asarray(p.upper, dt)
    key = jax.random.key(0)
    s0 = nsga2_init(key, p.fn, lo, up, pop, cfg)

    def run(state, key):
        return nsga2_run(state, key, p.fn, lo, up, cfg, gens)[0]

    compiled, compile_s = aot_compile(run, s0, key)
    mem = compiled.memory_analysis()
    temp_mb = None if mem is None else mem.temp_size_in_bytes / 1e6

    t0 = time.perf_counter()
    jax.block_until_ready(compiled(s0, key))
    first = time.perf_counter() - t0
    rep = 1 if first > SLOW_CALL_S else repeat
    t_start = measure(lambda i: compiled(s0, key), warmup=0, repeat=rep)
    s = s0
    for _ in range(-(-burn_in // gens)):
        s = compiled(s, key)
    t_late = measure(lambda i: compiled(s, key), warmup=1, repeat=rep)
    rec = {
        "problem": name,
        "pop_size": pop,
        "generations_timed": gens,
        "burn_in": -(-burn_in // gens) * gens,
        "compile_s": compile_s,
        "temp_mb": temp_mb,
        "from_start": t_start.as_dict(),
        "after_burn_in": t_late.as_dict(),
        "ms_per_gen_from_start": t_start.median_s / gens * 1e3,
        "ms_per_gen_after_burn_in": t_late.median_s / gens * 1e3,
        "fronts_rank_max_after_burn_in": int(np.asarray(s.rank).max()),
    }
    temp = "?" if temp_mb is None else f"{temp_mb:8.1f}"
    print(
        f"{name:6s} pop {pop:6d}: {rec['ms_per_gen_from_start']:9.3f} ms/gen from start, "
        f"{rec['ms_per_gen_after_burn_in']:9.3f} ms/gen after {rec['burn_in']} gens "
        f"(compile {compile_s:5.1f} s, temp {temp} MB)",
        flush=True,
    )
    return rec


def generation_work(name: str, pop: int, fronts: int) -> dict:
    """Flops and bytes of one generation at pop (hv off) whose sort peels `fronts` fronts.

    XLA counts the sort's while loop once, so the generation is compiled with one front peeled a
    loop iteration (the count with one peel) and with two (the difference: one peel); the
    generation then costs the first plus (peels - 1) peels, peels being the fronts rounded up to
    the library's sort_unroll (surplus peels of a loop iteration run too)."""
    p = get_problem(name)
    dt = jnp.result_type(float)
    lo, up = jnp.asarray(p.lower, dt), jnp.asarray(p.upper, dt)
    key = jax.random.key(0)
    state = jax.eval_shape(lambda k: nsga2_init(k, p.fn, lo, up, pop, NSGA2Config()), key)
    cost = {}
    for unroll in (1, 2):
        cfg = NSGA2Config(hv_backend="none", sort_unroll=unroll)
        step = lambda k, s, cfg=cfg: nsga2_step_fn(k, s, p.fn, lo, up, cfg, None)
        # the optimised program for this machine's default device
        cost[unroll] = xla_cost(jax.jit(step).lower(key, state).compile())
    unroll = NSGA2Config().sort_unroll
    peels = -(-fronts // unroll) * unroll
    rows = pop + NSGA2Config().n_offspring(pop)
    out = {"problem": name, "pop_size": pop, "rows_sorted": rows, "fronts": fronts, "peels": peels}
    for k in ("flops", "bytes"):
        peel = cost[2][k] - cost[1][k]
        out[f"{k}_per_peel"] = peel
        out[k] = cost[1][k] + (peels - 1) * peel
    # The bit-packed domination relation, written once, read once to count and once a peel: the
    # traffic the sort cannot avoid (the rest of a generation is O(rows) numbers).
    out["relation_bytes"] = -(-rows // 32) * 4 * rows * (2 + peels)
    return out


def work_of(path: str) -> Path:
    """Part 3 for a part-2 record: each row's generation work and its fraction of the peak."""
    env = print_environment()
    src = json.loads(Path(path).read_text())
    kind = src["env"]["device_kind"]
    peak = PEAKS.get(kind)
    print(f"work of the generations in {path} ({kind}; peak {peak or 'not known'})")
    rows = []
    for r in src["scaling"]:
        w = generation_work(r["problem"], r["pop_size"], r["fronts_rank_max_after_burn_in"] + 1)
        t = r["ms_per_gen_after_burn_in"] * 1e-3
        w["ms_per_gen_after_burn_in"] = r["ms_per_gen_after_burn_in"]
        for k in ("flops", "bytes", "relation_bytes"):
            w[f"{k}_per_s"] = w[k] / t
        if peak:
            w["fraction_of_peak_flops"] = w["flops_per_s"] / peak["flops"]
            for k in ("bytes", "relation_bytes"):
                w[f"fraction_of_peak_bandwidth_{k}"] = w[f"{k}_per_s"] / peak["bytes_per_s"]
        rows.append(w)
        frac = (
            f" = {w['fraction_of_peak_flops']:.1%} / "
            f"{w['fraction_of_peak_bandwidth_bytes']:.1%} / "
            f"{w['fraction_of_peak_bandwidth_relation_bytes']:.1%} of the peaks"
            if peak
            else ""
        )
        print(
            f"{w['problem']:6s} pop {w['pop_size']:6d}: {w['fronts']:3d} fronts, "
            f"{w['flops'] / 1e9:8.3f} GFLOP, {w['bytes'] / 1e9:7.3f} GB accessed, relation "
            f"{w['relation_bytes'] / 1e9:7.3f} GB; at {w['ms_per_gen_after_burn_in']:.3f} ms: "
            f"{w['flops_per_s'] / 1e12:.2f} TFLOP/s, {w['bytes_per_s'] / 1e9:.0f} / "
            f"{w['relation_bytes_per_s'] / 1e9:.0f} GB/s{frac}",
            flush=True,
        )
    record = {"env": env, "source": str(path), "source_env": src["env"], "peak": peak}
    record["work"] = rows
    return write_record(f"{Path(path).stem}_work_{env['platform']}", record)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--max-pop", type=int, default=10000, help="largest population (GPU: 100000)")
    ap.add_argument("--pops", type=int, nargs="*", help="explicit population sizes for part 2")
    ap.add_argument("--gens", type=int, default=20, help="generations per timed call, part 2")
    ap.add_argument("--burn-in", type=int, default=60, help="generations before the late timing")
    ap.add_argument("--repeat", type=int, default=5, help="timed repeats of our runs")
    ap.add_argument("--pymoo-repeat", type=int, default=3, help="timed repeats of pymoo runs")
    ap.add_argument("--skip-pymoo", action="store_true", help="part 1 without pymoo")
    ap.add_argument("--skip-compare", action="store_true", help="skip part 1")
    ap.add_argument("--problems", default="zdt1,dtlz2", help="comma-separated, both parts")
    ap.add_argument("--name", default=None, help="record name (default nsga2_<platform>)")
    ap.add_argument("--work-of", metavar="RECORD", help="part 3 only, for this part-2 record")
    args = ap.parse_args(argv)
    if args.work_of:
        if not Path(args.work_of).is_file():
            ap.error(f"--work-of: no such record {args.work_of}")
        print(f"\nwrote {work_of(args.work_of)}")
        return

    env = print_environment()
    try:
        import moocore

        env["moocore"] = moocore.__version__
    except ImportError:  # the final hypervolumes of part 1 need it
        print("moocore missing: skipping part 1")
        args.skip_compare = True
    try:
        import pymoo

        env["pymoo"] = pymoo.__version__
    except ImportError:
        args.skip_pymoo = True
    problems = [s.strip() for s in args.problems.split(",") if s.strip()]
    record = {"env": env, "args": vars(args), "compare": [], "scaling": []}

    if not args.skip_compare:
        print("\n== same budget as pymoo: pop 100, 200 generations ==")
        for name in problems:
            record["compare"].append(
                compare_with_pymoo(name, 100, 200, args.repeat, args.pymoo_repeat, args.skip_pymoo)
            )

    pops = args.pops or [n for n in POP_SIZES if n <= args.max_pop]
    print(f"\n== time per generation (hv off), {args.gens} generations per call ==")
    for name in problems:
        for pop in pops:
            record["scaling"].append(
                time_per_generation(name, pop, args.gens, args.burn_in, args.repeat)
            )
            name_out = args.name or f"nsga2_{env['platform']}"
            path = write_record(name_out, record)  # after every size: a crash keeps the rest
    print(f"\nwrote {path}")


if __name__ == "__main__":
    main()
