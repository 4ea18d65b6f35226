"""Gaits scored per second: `ng.evaluate` (jit + vmap) against a per-gait Python loop and the
NumPy reference, side by side in one run, for batch sizes from 1 up to --max-batch.

    python benchmarks/bench_evaluate.py                      # CPU: batches 1 .. 4096
    python benchmarks/bench_evaluate.py --max-batch 65536    # on a GPU (--threads 9: compile
                                                             # all sizes at once)
    [--batches 1024 65536] [--chain-unroll full|N]  [--name NAME --out-dir DIR]
    [--xla-defaults] [--versus-xla-math] [--try-option xla_OPTION=VALUE ...]
    [--try-options-together] [--host-devices 2]

Also counts the work of one gait evaluation (XLA's FLOP count of the program before
optimisation, the joint loop unrolled) and reports the achieved FLOP rate. --xla-defaults and
--versus-xla-math and --try-option time other compilations of each batch (XLA's defaults; jnp's
sin, cos, atan2 and acos instead of vecmath's; the library's options plus one more) against the
library's program, calls interleaved, and compare their scores. --host-devices N makes the
CPU N XLA devices and also times each batch sharded over them (`ng.evaluate` of a population
from `naogait_jax.sharding.shard_population`), calls interleaved with the one-device program.
Writes benchmarks/results/evaluate_<platform>.json (after every batch size).
"""

from __future__ import annotations

import argparse
import contextlib
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import aot_compile, measure, print_environment, write_record, xla_cost  # noqa: E402

from naogait_jax import xla_options
from naogait_jax.contrib import fused  # noqa: E402
from naogait_jax.gait import vecmath
from naogait_jax.gait.objectives import _evaluate_batch, _evaluate_sharded, evaluate_one  # noqa: E402
from naogait_jax.gait.params import DEFAULT_CONFIG, PARAM_BOUNDS, GaitParams  # noqa: E402
from naogait_jax.reference import gait as reference


def _population(n: int, seed: int = 0) -> np.ndarray:
    lo, hi = (np.asarray(b.to_array()) for b in PARAM_BOUNDS)
    return np.random.default_rng(seed).uniform(lo, hi, size=(n, 6)).astype(np.float32)


def _batch_fn(x):
    ev = _evaluate_batch.__wrapped__(GaitParams.from_array(x), DEFAULT_CONFIG)
    return ev.objectives, ev.violation


@contextlib.contextmanager
def _traced_with(chain_unroll=None, vecmath_on=None, kernel=None):
    """Set module switches that are read at trace time for a block (None: leave as is), with
    JAX's caches cleared on entry and exit so that no trace of the other setting is reused.
    kernel: False for XLA's program instead of the GPU's fused kernel, or (block, warps) for
    the kernel with that many gaits and warps a block."""
    from naogait_jax.gait import kinematics

    saved = (kinematics._CHAIN_UNROLL, vecmath._ENABLED)
    saved_kernel = fused.enabled(), fused.BLOCK, fused.NUM_WARPS, fused.MIN_BATCH
    if chain_unroll is not None:
        kinematics._CHAIN_UNROLL = chain_unroll
    if vecmath_on is not None:
        vecmath._ENABLED = vecmath_on
    if kernel is False:
        fused.enable(False)
    elif kernel is not None:  # at every batch size, also below the library's MIN_BATCH
        fused.enable()
        fused.MIN_BATCH = 1
        fused.BLOCK, fused.NUM_WARPS = kernel
    jax.clear_caches()
    try:
        yield
    finally:
        kinematics._CHAIN_UNROLL, vecmath._ENABLED = saved
        fused.enable(saved_kernel[0])
        fused.BLOCK, fused.NUM_WARPS, fused.MIN_BATCH = saved_kernel[1:]
        jax.clear_caches()


def _work_per_gait() -> dict:
    """The arithmetic one gait needs: XLA's count for the program before optimisation, with the
    joint loop unrolled. (The compiled program's own count is no measure of the work: it counts
    a loop body once, so the joint loop and the CPU's lax.map of chunks hide most of the work,
    and fusions that recompute their producers inflate it.)"""
    # jnp's sin, cos, atan2, acos: one transcendental each, as the algorithm needs (vecmath's
    # polynomials spend about 1.1 MFLOP a gait more on them; counting those would flatter it).
    with _traced_with(chain_unroll=True, vecmath_on=False, kernel=False):
        # Lowered for the CPU: some GPU backends count nothing before optimisation.
        x = jax.device_put(_population(1), jax.devices("cpu")[0])
        cost = xla_cost(jax.jit(_batch_fn).lower(x))
    return {"flops": cost["flops"], "transcendentals": cost["transcendentals"]}


def _option_value(text: str):
    """An XLA option's value from the command line: true/false, an integer, else the string."""
    low = text.lower()
    if low in ("true", "false"):
        return low == "true"
    try:
        return int(text)
    except ValueError:
        return text


def _parse_option(text: str) -> tuple[str, dict]:
    key, sep, value = text.partition("=")
    if not sep or not key.startswith("xla_"):
        raise argparse.ArgumentTypeError(f"expected xla_OPTION=VALUE, got {text!r}")
    return text, {key: _option_value(value)}


def _rates_in_turn(calls: dict, n: int, repeat: int) -> dict:
    """Gaits/s of each of `calls` (name -> a call scoring n gaits), called in turn, at least 3
    rounds, so that all see the same machine (a shared one drifts by tens of percent)."""
    samples = {k: [] for k in calls}
    for _ in range(max(repeat, 3)):
        for k, f in calls.items():
            t0 = time.perf_counter()
            jax.block_until_ready(f())
            samples[k].append(time.perf_counter() - t0)
    return {k: n / float(np.median(v)) for k, v in samples.items()}


def _versus(compiled, x, repeat: int, variants: dict, threads: int = 1) -> dict:
    """The library's program against the same batch compiled otherwise, calls interleaved so that
    all see the same machine (a shared one drifts by tens of percent).

    variants: name -> (library_options, extra compiler options, vecmath, kernel): "defaults" =
    (False, {}, True, None) is XLA's defaults; vecmath False traces with jnp's sin, cos, atan2
    and acos instead of `naogait_jax.gait.vecmath`'s; kernel False traces XLA's program instead of
    the GPU's fused kernel, (block, warps) the kernel so shaped, None the library's choice.
    Returns name -> speed-up and how far its scores differ, or {"error": ...} for a variant
    that did not build.
    """

    def build(item):
        lib, extra = item[:2]
        return aot_compile(_batch_fn, x, library_options=lib, compiler_options=extra)

    def build_traced_apart(item):  # a module switch is read at trace time: one at a time
        with _traced_with(vecmath_on=item[2], kernel=item[3]):
            return build(item)

    def tried(make, name, item):
        # A variant that does not build (a kernel this jax cannot trace, an option this XLA
        # lacks) is recorded with its error; the others are still timed.
        try:
            return make(item)
        except Exception as e:
            print(f"              {name}: not built: {type(e).__name__}: {e}", flush=True)
            return None, f"{type(e).__name__}: {e}"

    apart = lambda v: not v[2] or v[3] is not None
    built = {k: tried(build_traced_apart, k, v) for k, v in variants.items() if apart(v)}
    same_trace = {k: v for k, v in variants.items() if not apart(v)}
    with ThreadPoolExecutor(max_workers=max(threads, 1)) as ex:
        made = ex.map(lambda kv: tried(build, *kv), same_trace.items())
        built.update(zip(same_trace, made, strict=True))
    failed = {k: {"error": err} for k, (c, err) in built.items() if c is None}
    built = {k: built[k] for k in variants if k not in failed}
    progs = {"library": compiled, **{k: c for k, (c, _) in built.items()}}
    outs = {k: [np.asarray(a) for a in jax.block_until_ready(c(x))] for k, c in progs.items()}
    rate = _rates_in_turn({k: lambda c=c: c(x) for k, c in progs.items()}, x.shape[0], repeat)
    a, va = outs["library"]
    result = dict(failed)
    for k in built:
        b, vb = outs[k]
        rel = np.max(np.abs(a - b) / np.maximum(np.abs(b), 1e-6), axis=1)
        feasible = (va == 0) & (vb == 0)
        result[k] = {
            "compile_s": built[k][1],
            "library_gaits_per_s": rate["library"],
            "variant_gaits_per_s": rate[k],
            "library_over_variant": rate["library"] / rate[k],
            # e.g. the sums' order changes: float32 rounding, amplified in infeasible
            # (unreachable) gaits
            "max_rel_diff_objectives": float(rel.max()),
            "max_rel_diff_objectives_feasible": (
                float(rel[feasible].max()) if feasible.any() else None
            ),
            "feasible_both": int(feasible.sum()),
            "feasible_differs": int(((va == 0) != (vb == 0)).sum()),
            # relative above 1, absolute below
            "max_diff_violation": float(np.max(np.abs(va - vb) / np.maximum(np.abs(vb), 1.0))),
        }
    return result


def _sharded_versus(compiled, x, repeat: int) -> dict:
    """The batch sharded over all devices (each scores its rows) against the one-device program,
    calls interleaved; scores compared."""
    from naogait_jax import sharding as shd

    params = shd.shard_population(GaitParams.from_array(x))
    sharding = shd.sharding_of(params)
    t0 = time.perf_counter()
    sharded = _evaluate_sharded.lower(params, DEFAULT_CONFIG, sharding).compile()
    compile_s = time.perf_counter() - t0
    progs = {"one": lambda: compiled(x), "sharded": lambda: sharded(params)}
    a, _ = jax.block_until_ready(progs["one"]())
    b = jax.block_until_ready(progs["sharded"]()).objectives
    rate = _rates_in_turn(progs, x.shape[0], repeat)
    a, b = np.asarray(a), np.asarray(b)
    return {
        "devices": jax.device_count(),
        "compile_s": compile_s,
        "one_device_gaits_per_s": rate["one"],
        "sharded_gaits_per_s": rate["sharded"],
        "sharded_over_one": rate["sharded"] / rate["one"],
        "max_rel_diff_objectives": float(np.max(np.abs(a - b) / np.maximum(np.abs(b), 1e-6))),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--max-batch", type=int, default=4096)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--ref-gaits", type=int, default=20, help="gaits timed for the reference")
    ap.add_argument("--loop-gaits", type=int, default=20, help="gaits timed in the Python loop")
    ap.add_argument("--threads", type=int, default=1, help="compile the batch sizes concurrently")
    ap.add_argument("--batches", type=int, nargs="+", default=None, help="sizes to time")
    ap.add_argument(
        "--chain-unroll",
        default=None,
        help="the joint loop's lax.scan unroll: 'full' or a count (default: the library's, rolled)",
    )
    ap.add_argument(
        "--xla-defaults",
        action="store_true",
        help="also time each batch compiled with XLA's default options instead of the library's"
        " (naogait_jax.xla_options), calls interleaved with the library's program",
    )
    ap.add_argument(
        "--versus-xla-math",
        action="store_true",
        help="also time each batch traced with jnp's sin, cos, atan2 and acos (XLA's own"
        " routines) instead of naogait_jax.gait.vecmath's, calls interleaved",
    )
    ap.add_argument(
        "--vecmath-platforms",
        default=None,
        help="comma-separated backends whose float32 sin, cos, atan2, acos come from"
        " naogait_jax.gait.vecmath (default: the library's, cpu)",
    )
    ap.add_argument(
        "--versus-xla-program",
        action="store_true",
        help="with --fused-kernel, also time each batch as XLA's program instead, calls "
        "interleaved",
    )
    ap.add_argument(
        "--fused-kernel",
        action="store_true",
        help="time ng.evaluate with the opt-in GPU kernel enabled (naogait_jax.contrib.fused."
        "enable(): NVIDIA GPUs, float32, from fused.MIN_BATCH gaits)",
    )
    ap.add_argument(
        "--try-kernel",
        action="append",
        default=[],
        metavar="BLOCK/WARPS",
        help="on a GPU, also time the fused kernel (naogait_jax.contrib.fused, switched on) with"
        " BLOCK gaits and WARPS warps a block (repeatable), calls interleaved",
    )
    ap.add_argument(
        "--try-option",
        type=_parse_option,
        action="append",
        default=[],
        metavar="xla_OPTION=VALUE",
        help="also time each batch compiled with this XLA option added to the library's, calls"
        " interleaved (repeatable: one program per option; 'A=1,B=2' is not split, give"
        " --try-options-together for a set)",
    )
    ap.add_argument(
        "--try-options-together",
        action="store_true",
        help="compile the --try-option options as one set instead of one program each",
    )
    ap.add_argument(
        "--host-devices",
        type=int,
        default=1,
        help="make the CPU this many XLA devices and also time each batch sharded over them",
    )
    ap.add_argument("--name", default=None, help="record name (default evaluate_<platform>)")
    ap.add_argument("--out-dir", default=None, help="default benchmarks/results")
    args = ap.parse_args(argv)
    if args.host_devices < 1:
        ap.error(f"--host-devices must be >= 1, got {args.host_devices}")
    if args.host_devices > 1:  # before JAX starts its CPU backend (print_environment does)
        from naogait_jax.app.devices import split_host

        split_host(args.host_devices)
    from naogait_jax.gait import kinematics

    if args.chain_unroll is not None:
        if args.chain_unroll == "full":
            kinematics._CHAIN_UNROLL = True
        elif args.chain_unroll.isdigit() and int(args.chain_unroll) >= 1:
            kinematics._CHAIN_UNROLL = int(args.chain_unroll)
        else:
            ap.error(f"--chain-unroll must be 'full' or a count >= 1, got {args.chain_unroll!r}")
    variants = {"defaults": (False, {}, True, None)} if args.xla_defaults else {}
    if args.versus_xla_math:
        variants["xla_math"] = (True, {}, False, None)
    if args.versus_xla_program:
        variants["xla_program"] = (True, {}, True, False)
    for text in args.try_kernel:
        block, _, warps = text.partition("/")
        if not (block.isdigit() and warps.isdigit()):
            ap.error(f"--try-kernel needs BLOCK/WARPS, got {text!r}")
        variants[f"kernel_{block}_{warps}"] = (True, {}, True, (int(block), int(warps)))
    if args.try_option and args.try_options_together:
        together = {k: v for _, o in args.try_option for k, v in o.items()}
        variants[",".join(n for n, _ in args.try_option)] = (True, together, True, None)
    else:
        variants.update({n: (True, o, True, None) for n, o in args.try_option})
    if args.fused_kernel:
        fused.enable()
    if args.vecmath_platforms is not None:
        vecmath._PLATFORMS = tuple(p for p in args.vecmath_platforms.split(",") if p)
    env = print_environment()
    rows = []

    # The NumPy reference: one gait at a time, vectorised over its time samples.
    xs = _population(args.ref_gaits, seed=1).astype(np.float64)
    reference.evaluate_one(xs[0])
    t0 = time.perf_counter()
    for x in xs:
        reference.evaluate_one(x)
    ref_s = (time.perf_counter() - t0) / len(xs)
    print(f"numpy reference: {1.0 / ref_s:10.1f} gaits/s  ({1e3 * ref_s:.2f} ms/gait)")

    # The same JAX function called once per gait from Python (jitted for one gait).
    one = xla_options.jit(
        lambda r: evaluate_one(GaitParams.from_array(r), DEFAULT_CONFIG).objectives
    )
    xl = _population(args.loop_gaits, seed=2)
    jax.block_until_ready(one(xl[0]))
    t0 = time.perf_counter()
    for x in xl:
        jax.block_until_ready(one(x))
    loop_s = (time.perf_counter() - t0) / len(xl)
    print(f"jax, python loop: {1.0 / loop_s:9.1f} gaits/s  ({1e3 * loop_s:.2f} ms/gait)")

    work = _work_per_gait()
    print(
        f"work per gait: {work['flops'] / 1e6:.2f} MFLOP and {work['transcendentals'] / 1e3:.0f}k"
        " transcendentals (XLA's count before optimisation)"
    )

    sizes = args.batches or (1, 4, 16, 64, 256, 1024, 4096, 16384, 65536)
    sizes = [b for b in sizes if b <= args.max_batch]
    record = {
        "env": env,
        "config": DEFAULT_CONFIG.to_dict(),
        "chain_unroll": kinematics._chain_unroll(),
        "vecmath_platforms": list(vecmath._PLATFORMS),
        "fused_kernel": (
            {"block": fused.BLOCK, "num_warps": fused.NUM_WARPS, "min_batch": fused.MIN_BATCH}
            if fused.available(jnp.float32, max(sizes, default=0))
            else None
        ),
        "work_per_gait": work,
        "reference_s_per_gait": ref_s,
        "python_loop_s_per_gait": loop_s,
        "batches": rows,
    }
    out_dir = Path(args.out_dir) if args.out_dir else None
    xs = {b: jnp.asarray(_population(b)) for b in sizes}
    if args.threads > 1:  # compile every size at once (compile times overlap, reported each)
        with ThreadPoolExecutor(max_workers=args.threads) as ex:
            done = dict(
                zip(sizes, ex.map(lambda b: aot_compile(_batch_fn, xs[b]), sizes), strict=True)
            )
        record["compile_threads"] = args.threads
    for batch in sizes:
        x = xs[batch]
        compiled, compile_s = done[batch] if args.threads > 1 else aot_compile(_batch_fn, x)
        t = measure(lambda i, x=x, c=compiled: c(x), warmup=1, repeat=args.repeat)
        rate = batch / t.median_s
        cost = xla_cost(compiled)
        row = {
            "batch": batch,
            "compile_s": compile_s,
            **t.as_dict(),
            "gaits_per_s": rate,
            "gflops_per_s": work["flops"] * rate / 1e9,
            # the compiled program's own counts (see _work_per_gait for what they miss)
            "xla_flops_per_gait": cost["flops"] / batch,
            "xla_bytes_per_gait": cost["bytes"] / batch,
            "vs_reference": rate * ref_s,
            "vs_python_loop": rate * loop_s,
        }
        if args.host_devices > 1:
            if jax.device_count() < 2 or batch % jax.device_count():
                print(f"              (not sharded: {jax.device_count()} devices, batch {batch})")
            else:
                d = row["sharded"] = _sharded_versus(compiled, x, args.repeat)
                print(
                    f"              sharded over {d['devices']} devices:"
                    f" {d['sharded_gaits_per_s']:10.1f} gaits/s against one device's"
                    f" {d['one_device_gaits_per_s']:10.1f} (interleaved;"
                    f" x{d['sharded_over_one']:.3f},"
                    f" {work['flops'] * d['sharded_gaits_per_s'] / 1e9:.2f} GFLOP/s;"
                    f" objectives differ by {d['max_rel_diff_objectives']:.1e} relative)",
                    flush=True,
                )
        if variants:
            versus = _versus(compiled, x, args.repeat, variants, args.threads)
            if args.xla_defaults:
                d = row["xla_defaults"] = versus.pop("defaults")
                if "error" not in d:
                    d["defaults_gaits_per_s"] = d.pop("variant_gaits_per_s")
                    d["speedup"] = d.pop("library_over_variant")
            if versus:
                row["options"] = versus
        rows.append(row)
        print(
            f"batch {batch:6d}: {rate:12.1f} gaits/s  x{row['vs_reference']:7.1f} reference"
            f"  x{row['vs_python_loop']:7.1f} loop  {row['gflops_per_s']:7.2f} GFLOP/s"
            f"  (compile {compile_s:.1f} s)",
            flush=True,
        )
        for k, d in row.get("options", {}).items():
            if "error" in d:
                continue  # said when it failed
            print(
                f"              {k}: {d['variant_gaits_per_s']:10.1f} gaits/s against"
                f" {d['library_gaits_per_s']:10.1f} (interleaved;"
                f" x{1 / d['library_over_variant']:.3f},"
                f" objectives differ by {d['max_rel_diff_objectives']:.1e} relative)",
                flush=True,
            )
        if args.xla_defaults and "error" not in row["xla_defaults"]:
            d = row["xla_defaults"]
            print(
                f"              library's options {d['library_gaits_per_s']:10.1f}, XLA's defaults"
                f" {d['defaults_gaits_per_s']:10.1f} gaits/s (interleaved; x{d['speedup']:.2f},"
                f" objectives differ by {d['max_rel_diff_objectives']:.1e} relative)",
                flush=True,
            )
        name = args.name or f"evaluate_{env['platform']}"
        path = write_record(name, record, out_dir)  # a crash keeps the rest
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
