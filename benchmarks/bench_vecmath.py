"""Nanoseconds an element: jnp's sin, cos, atan2, acos against `naogait_jax.gait.vecmath`'s, with
exp and a multiply-add for scale, and each one's largest error against float64 NumPy.

    python benchmarks/bench_vecmath.py [--size N] [--repeat R] [--name NAME --out-dir DIR]

float32, one array of --size elements (default 308,224 = 16 chunks of 64 gaits x 301 samples),
each function compiled on its own with the library's XLA options, on the default backend. Writes
benchmarks/results/vecmath_<platform>.json.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import aot_compile, measure, print_environment, write_record  # noqa: E402

from naogait_jax.gait import vecmath  # noqa: E402

# name -> (jnp's, vecmath's or None, float64 NumPy); each takes x and y in [-3, 3].
# vecmath's polynomials are called directly, so any backend times them (the library itself uses
# them for float32 on the CPU and the GPU).
FUNCTIONS = {
    "multiply_add": (lambda x, y: x * y + x, None, lambda x, y: x * y + x),
    "exp": (lambda x, y: jnp.exp(x), None, lambda x, y: np.exp(x)),
    "sin": (lambda x, y: jnp.sin(x), lambda x, y: vecmath._sincos32(x)[0], lambda x, y: np.sin(x)),
    "cos": (lambda x, y: jnp.cos(x), lambda x, y: vecmath._sincos32(x)[1], lambda x, y: np.cos(x)),
    "atan2": (jnp.arctan2, vecmath._atan2_32, np.arctan2),
    # acos takes u = x / 3 rounded to float32 on the host (in [-1, 1]), so the error measured
    # is the function's, not that of rounding its argument near +-1
    "acos": (
        lambda u, y: jnp.arccos(u),
        lambda u, y: vecmath._acos32(u),
        lambda u, y: np.arccos(u),
    ),
}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size", type=int, default=16 * 64 * 301)
    ap.add_argument("--repeat", type=int, default=15)
    ap.add_argument("--name", default=None, help="record name (default vecmath_<platform>)")
    ap.add_argument("--out-dir", default=None, help="default benchmarks/results")
    args = ap.parse_args(argv)
    if args.size < 1 or args.repeat < 1:
        ap.error("--size and --repeat must be >= 1")
    env = print_environment()
    rng = np.random.default_rng(0)
    x, y = (rng.uniform(-3.0, 3.0, args.size).astype(np.float32) for _ in range(2))
    rows = {}
    for name, (jnp_fn, vec_fn, exact_fn) in FUNCTIONS.items():
        first = (x / np.float32(3.0)).astype(np.float32) if name == "acos" else x
        exact = exact_fn(first.astype(np.float64), y.astype(np.float64))
        xd, yd = jnp.asarray(first), jnp.asarray(y)
        row = {}
        for which, fn in (("jnp", jnp_fn), ("vecmath", vec_fn)):
            if fn is None:
                continue
            compiled, compile_s = aot_compile(fn, xd, yd)
            t = measure(lambda i, c=compiled, a=xd, b=yd: c(a, b), warmup=2, repeat=args.repeat)
            err = np.max(np.abs(np.asarray(compiled(xd, yd), np.float64) - exact))
            row[which] = {
                "ns_per_element": 1e9 * t.median_s / args.size,
                "max_abs_error": float(err),
                "compile_s": compile_s,
                **t.as_dict(),
            }
        if "vecmath" in row:
            row["speedup"] = row["jnp"]["ns_per_element"] / row["vecmath"]["ns_per_element"]
        rows[name] = row
        print(
            f"{name:12s} jnp {row['jnp']['ns_per_element']:7.3f} ns/element"
            f" (error {row['jnp']['max_abs_error']:.1e})"
            + (
                f"   vecmath {row['vecmath']['ns_per_element']:7.3f} ns/element"
                f" (error {row['vecmath']['max_abs_error']:.1e}), x{row['speedup']:.1f}"
                if "vecmath" in row
                else ""
            ),
            flush=True,
        )
    record = {"env": env, "size": args.size, "functions": rows}
    name = args.name or f"vecmath_{env['platform']}"
    out_dir = Path(args.out_dir) if args.out_dir else None
    print(f"wrote {write_record(name, record, out_dir)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
