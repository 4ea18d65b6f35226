"""Benchmark: gaits per second against device count, and what each generation communicates.

For each device count n (``--devices 1,2,4``; simulated CPU devices via
``XLA_FLAGS=--xla_force_host_platform_device_count=n``, one child process per count, or the
real GPUs of a machine): ``ng.evaluate`` of a population sharded over n devices (gaits/s), and a
chunk of NSGA-II generations on the gait problem with the population sharded over n devices
(ms per generation). Compile time is reported apart; timed calls are warm.

Communication: the compiled generation program is read for its collectives (all-gather,
all-reduce, reduce-scatter, all-to-all, collective-permute), and the bytes each moves are summed
from their result shapes, split into those of the generation loop itself and those inside the
non-dominated sort's front-peeling loop (run once per front). From these, the expected
efficiency on real GPUs at a given interconnect bandwidth and collective latency is
``t1 / n / (t1 / n + bytes / bandwidth + collectives * latency)`` with ``t1`` the one-device
time per generation measured on a GPU (``--gpu-gen-ms``; default: this run's own).

On simulated CPU devices all devices share this machine's cores, so throughput cannot scale
past the core count: the figures show the overhead of sharding, not the speed-up of real devices.

Run:  python benchmarks/bench_sharding.py [--devices 1,2,4] [--pop 512] [--batch 1024]
Writes benchmarks/results/<--name, default sharding_<platform>>.json.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

HERE = Path(__file__).resolve()
ROOT = HERE.parent.parent
FLAG = "--xla_force_host_platform_device_count"
COLLECTIVES = ("all-gather", "all-reduce", "reduce-scatter", "all-to-all", "collective-permute")
_BYTES = {"f64": 8, "s64": 8, "u64": 8, "f32": 4, "s32": 4, "u32": 4, "pred": 1, "u8": 1, "s8": 1}


def collective_bytes(hlo: str) -> dict:
    """Sum the result bytes of every collective in compiled HLO text, per computation.

    Returns ``{"ops": [{"op", "bytes", "computation"}...], "total_bytes", "count"}``.
    """
    ops = []
    computation = ""
    op_re = re.compile(r"=\s*(.+?)\s+(" + "|".join(COLLECTIVES) + r")(-start)?\(")
    for line in hlo.splitlines():
        head = line.strip()
        if head.endswith("{") and "=" not in head.split("(")[0]:
            computation = head.split()[0] if not head.startswith("ENTRY") else "ENTRY"
            continue
        m = op_re.search(line)
        if not m:
            continue
        shapes = re.findall(r"(f64|s64|u64|f32|s32|u32|pred|u8|s8)\[([\d,]*)\]", m.group(1))
        nbytes = 0
        for dt, dims in shapes:
            n = 1
            for d in filter(None, dims.split(",")):
                n *= int(d)
            nbytes += n * _BYTES[dt]
        ops.append({"op": m.group(2), "bytes": nbytes, "computation": computation})
    return {"ops": ops, "total_bytes": sum(o["bytes"] for o in ops), "count": len(ops)}


def child(args) -> dict:
    import jax
    import jax.numpy as jnp
    from _timing import environment, measure

    import naogait_jax as ng
    from naogait_jax import sharding as shd
    from naogait_jax.gait.params import DEFAULT_CONFIG, bounds_arrays
    from naogait_jax.gait.problem import gait_problem
    from naogait_jax.optim.nsga2 import SEED_PRESET, nsga2_init, nsga2_run

    n = len(jax.devices()) if args.child == 0 else args.child
    devices = jax.devices()[:n]
    rec = {"n_devices": n, "environment": environment()}
    lo, hi = bounds_arrays()

    # evaluate, sharded
    X = jax.random.uniform(jax.random.key(0), (args.batch, 6), minval=lo, maxval=hi)
    p = ng.GaitParams.from_array(X)
    p = shd.shard_population(p, devices) if n > 1 else p
    import time

    t0 = time.perf_counter()
    jax.block_until_ready(ng.evaluate(p))
    rec["evaluate_compile_s"] = time.perf_counter() - t0
    t = measure(lambda i: ng.evaluate(p), warmup=1, repeat=args.repeat)
    rec["evaluate"] = {
        "batch": args.batch,
        "median_s": t.median_s,
        "gaits_per_s": args.batch / t.median_s,
    }

    # NSGA-II generations on the gait problem, sharded
    fn, _ = gait_problem(DEFAULT_CONFIG)
    cfg = SEED_PRESET.config
    key = jax.random.key(1)
    ref = jnp.asarray([1.0, 50.0, 100.0], jnp.float32)
    state = nsga2_init(key, fn, lo, hi, args.pop, cfg, devices if n > 1 else None)
    t0 = time.perf_counter()
    s1, _ = nsga2_run(state, key, fn, lo, hi, cfg, args.gens, ref)
    jax.block_until_ready(s1)
    rec["nsga2_compile_s"] = time.perf_counter() - t0
    t = measure(
        lambda i: nsga2_run(state, key, fn, lo, hi, cfg, args.gens, ref)[0], repeat=args.repeat
    )
    lam = cfg.n_offspring(args.pop)
    rec["nsga2"] = {
        "pop": args.pop,
        "offspring": lam,
        "generations": args.gens,
        "ms_per_generation": 1e3 * t.median_s / args.gens,
        "gaits_per_s": lam * args.gens / t.median_s,
    }
    if n > 1:
        nsga2_mod = sys.modules["naogait_jax.optim.nsga2"]
        hlo = (
            nsga2_mod._run_jit.lower(
                state, key, fn, lo, hi, cfg, args.gens, ref, shd.sharding_of(state.X)
            )
            .compile()
            .as_text()
        )
        cb = collective_bytes(hlo)
        by_comp: dict[str, dict] = {}
        for o in cb["ops"]:
            c = by_comp.setdefault(o["computation"], {"count": 0, "bytes": 0})
            c["count"] += 1
            c["bytes"] += o["bytes"]
        rec["collectives"] = {
            "total_bytes": cb["total_bytes"],
            "count": cb["count"],
            "by_computation": by_comp,
        }
    return rec


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--devices", default="1,2,4", help="device counts, comma-separated")
    ap.add_argument(
        "--pop", type=int, default=512, help="NSGA-II population (divisible by each count)"
    )
    ap.add_argument("--gens", type=int, default=5, help="generations per timed chunk")
    ap.add_argument("--batch", type=int, default=1024, help="evaluate batch")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--real", action="store_true", help="use the machine's real devices (GPUs)")
    ap.add_argument("--bandwidth-gbs", type=float, default=100.0, help="for the efficiency model")
    ap.add_argument("--latency-us", type=float, default=20.0, help="per collective, the model")
    ap.add_argument("--gpu-gen-ms", type=float, default=None, help="1-device ms/generation")
    ap.add_argument("--name", default=None)
    ap.add_argument("--child", type=int, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child is not None:
        print("RESULT " + json.dumps(child(args)), flush=True)
        return

    from _timing import print_environment, write_record

    counts = [int(c) for c in args.devices.split(",")]
    runs = []
    for n in counts:
        env = dict(os.environ)
        if not args.real:
            flags = [f for f in env.get("XLA_FLAGS", "").split() if FLAG not in f]
            env["XLA_FLAGS"] = " ".join([*flags, f"{FLAG}={n}"])
            env["JAX_PLATFORMS"] = "cpu"
        env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")])
        cmd = [sys.executable, str(HERE), "--child", str(n), "--pop", str(args.pop)]
        cmd += ["--gens", str(args.gens), "--batch", str(args.batch), "--repeat", str(args.repeat)]
        r = subprocess.run(cmd, env=env, capture_output=True, text=True)
        if r.returncode != 0:
            raise SystemExit(f"{n} devices failed:\n{r.stderr[-3000:]}")
        rec = json.loads(next(ln for ln in r.stdout.splitlines() if ln.startswith("RESULT "))[7:])
        runs.append(rec)
        ev, ga = rec["evaluate"], rec["nsga2"]
        comm = rec.get("collectives", {})
        print(
            f"{n} device(s): evaluate {ev['gaits_per_s']:8.0f} gaits/s | NSGA-II pop {ga['pop']}: "
            f"{ga['ms_per_generation']:8.1f} ms/gen ({ga['gaits_per_s']:.0f} gaits/s) | "
            f"collectives {comm.get('count', 0)}, {comm.get('total_bytes', 0) / 1e3:.1f} kB "
            f"| compile {rec['evaluate_compile_s']:.0f} + {rec['nsga2_compile_s']:.0f} s",
            flush=True,
        )
    env = print_environment(runs[0]["environment"])

    t1 = args.gpu_gen_ms if args.gpu_gen_ms is not None else runs[0]["nsga2"]["ms_per_generation"]
    model = []
    for rec in runs[1:]:
        n, comm = rec["n_devices"], rec["collectives"]
        t_comm = 1e3 * comm["total_bytes"] / (args.bandwidth_gbs * 1e9)
        t_lat = 1e-3 * args.latency_us * comm["count"]
        eff = (t1 / n) / (t1 / n + t_comm + t_lat)
        model.append(
            {"n_devices": n, "t1_ms": t1, "comm_ms": t_comm, "latency_ms": t_lat, "efficiency": eff}
        )
        print(
            f"expected on real devices, n={n}: {eff:.0%} efficiency (t1 {t1:.2f} ms/gen, "
            f"{comm['total_bytes'] / 1e3:.1f} kB at {args.bandwidth_gbs:g} GB/s, "
            f"{comm['count']} collectives at {args.latency_us:g} us, each counted once)"
        )
    name = args.name or f"sharding_{'real' if args.real else 'simulated'}_{env['platform']}"
    path = write_record(
        name,
        {"environment": env, "args": vars(args), "runs": runs, "efficiency_model": model},
    )
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
