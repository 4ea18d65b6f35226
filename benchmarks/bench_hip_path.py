"""Gaits scored per second with the two hip paths, side by side in one run: hip_path "seed"
(the thesis' quintic sway, its bounds) against "preview" (the pendulum's path from a ZMP
reference plus `preview_passes` multibody corrections, the fast bounds), float32.

    python benchmarks/bench_hip_path.py                   # 4096 gaits, passes 0 and 1
    [--batch N] [--passes 0 1 2] [--repeat 5] [--name NAME --out-dir DIR]

Each program is compiled ahead of time (its compile time reported apart), warmed up, then the
programs are called in turn, `--repeat` rounds, and the median of each is reported, so that all
see the same machine. Writes benchmarks/results/hip_path_<platform>.json.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import jax
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import aot_compile, print_environment, write_record  # noqa: E402

from naogait_jax.gait.objectives import _evaluate_batch  # noqa: E402
from naogait_jax.gait.params import DEFAULT_CONFIG, GaitParams, param_bounds  # noqa: E402


def _population(n: int, config, seed: int = 0) -> np.ndarray:
    lo, hi = (np.asarray(b.to_array()) for b in param_bounds(config))
    return np.random.default_rng(seed).uniform(lo, hi, size=(n, 6)).astype(np.float32)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=4096)
    ap.add_argument("--passes", type=int, nargs="+", default=[0, 1])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--name", default=None)
    ap.add_argument("--out-dir", default=None)
    args = ap.parse_args(argv)
    env = print_environment()
    configs = {"seed": DEFAULT_CONFIG}
    for k in args.passes:
        configs[f"preview_{k}"] = DEFAULT_CONFIG.replace(hip_path="preview", preview_passes=k)
    progs, inputs, compile_s, feasible = {}, {}, {}, {}
    for name, cfg in configs.items():
        x = _population(args.batch, cfg)
        fn = lambda x, cfg=cfg: _evaluate_batch.__wrapped__(GaitParams.from_array(x), cfg)
        progs[name], compile_s[name] = aot_compile(fn, x)
        inputs[name] = x
        ev = jax.block_until_ready(progs[name](x))  # warm-up
        v = np.asarray(ev.violation)
        feasible[name] = int(np.sum(v == 0))
        assert np.all(np.isfinite(np.asarray(ev.objectives))), name
        print(
            f"{name:>10}: compiled in {compile_s[name]:.1f} s, {feasible[name]} feasible",
            flush=True,
        )
    samples = {k: [] for k in progs}
    for _ in range(max(args.repeat, 3)):
        for k, prog in progs.items():
            t0 = time.perf_counter()
            jax.block_until_ready(prog(inputs[k]))
            samples[k].append(time.perf_counter() - t0)
    rate = {k: args.batch / float(np.median(v)) for k, v in samples.items()}
    for k in progs:
        print(
            f"{k:>10}: {rate[k]:10.0f} gaits/s (median of {len(samples[k])}), "
            f"{rate[k] / rate['seed']:.3f} x the seed path",
            flush=True,
        )
    record = {
        "environment": env,
        "batch": args.batch,
        "dtype": "float32",
        "compile_s": compile_s,
        "seconds": samples,
        "gaits_per_s": rate,
        "over_seed": {k: rate[k] / rate["seed"] for k in rate},
        "feasible": feasible,
    }
    name = args.name or f"hip_path_{env['platform']}"
    path = write_record(name, record, Path(args.out_dir) if args.out_dir else None)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
