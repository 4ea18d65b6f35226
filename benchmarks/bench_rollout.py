"""Benchmark: physics steps per second of the NAO model, native MuJoCo vs MJX, by batch size.

Work: the simulation model of `naogait_jax.sim.layout` (the sensors its metrics read included),
from a
crouched standing pose, every batch member with its own phase of a lateral sway command (hip
and ankle roll, +-4 deg at 1.25 Hz), so both soles stay in contact and the Newton solver works
as in a walk. `--nstep` physics steps per rollout (default 500 = 1 s at 2 ms).

- native: `mujoco.rollout.Rollout(nthread=--threads)` (C, float64); the call is timed;
- mjx: `jit(vmap(scan(mjx.step)))` compiled ahead of time (compile time reported apart), run on
  JAX's default device (on a GPU machine also on the CPU with --mjx-cpu); `--impl jax warp`
  times MJX's own JAX implementation and its MuJoCo Warp one (needs warp-lang) side by side;
  on a GPU `--warp-graph-mode WARP_STAGED WARP` times Warp with the library's CUDA-graph mode
  and with MJX's default (`sim.mjx_model` says why they differ).

steps/s = batch x nstep / median wall time. Run:
  python benchmarks/bench_rollout.py [--max-batch 64] [--nstep 500] [--threads 2]
      [--iterations N --ls-iterations M --tolerance TOL]   (solver settings other than the
      model file's) [--impl jax warp] [--warp-graph-mode WARP_STAGED WARP]
      [--unroll 4 --xla-graph-min-size 1]   (MJX's own testspeed's settings)
      [--work]   (XLA's flops of a step, the solver's loops unrolled)
      [--simulate N]   (sim.simulate end to end; Warp in each --warp-graph-mode)
Writes benchmarks/results/<--name, default rollout_<platform>>.json.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from _timing import aot_compile, measure, print_environment, write_record, xla_cost  # noqa: E402

from naogait_jax.sim import model as nm  # noqa: E402
from naogait_jax.sim.layout import sim_model  # noqa: E402
from naogait_jax.sim.mjx import WARP_GRAPH_MODES  # noqa: E402

BATCHES = (1, 4, 16, 64, 256, 1024, 4096, 8192)
SLOW_CALL_S = 30.0  # a warm call slower than this is timed once only


def workload(m: mujoco.MjModel, batch: int, nstep: int) -> tuple[np.ndarray, np.ndarray]:
    """(qpos0 (nq,), ctrl (batch, nstep, nu)): crouch, then a lateral sway with per-member phase."""
    q = nm.crouch_pose(0.3)
    qpos0 = nm.qpos_from_joint_angles(m, q, (0.0, 0.0, nm.crouch_torso_height(0.3) - 2e-4))
    t = np.arange(nstep) * m.opt.timestep
    phase = np.linspace(0.0, 2 * np.pi, batch, endpoint=False)
    sway = np.radians(4.0) * np.sin(2 * np.pi * 1.25 * t[None, :] + phase[:, None])
    ctrl = np.broadcast_to(q, (batch, nstep, 12)).copy()
    for k in (1, 7):  # HipRoll: sway the pelvis; AnkleRoll opposite keeps the feet flat
        ctrl[..., k] += sway
        ctrl[..., k + 4] -= sway
    u = np.zeros((batch, nstep, m.nu))
    u[..., nm.actuator_indices(m)] = ctrl
    return qpos0, u


def bench_native(m, batch: int, nstep: int, threads: int, repeat: int) -> dict:
    from mujoco import rollout

    qpos0, ctrl = workload(m, batch, nstep)
    d = mujoco.MjData(m)
    d.qpos[:] = qpos0
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    s0 = np.zeros(mujoco.mj_stateSize(m, spec))
    mujoco.mj_getState(m, d, s0, spec)
    state0 = np.tile(s0, (batch, 1))
    datas = [mujoco.MjData(m) for _ in range(max(threads, 1))]
    with rollout.Rollout(nthread=threads if threads > 1 else 0) as pool:
        call = lambda i: pool.rollout(m, datas, state0, ctrl)[0][:, -1, 3]
        t = measure(call, warmup=1, repeat=repeat)
    return {"batch": batch, "steps_per_s": batch * nstep / t.median_s, **t.as_dict()}


def bench_mjx(
    m,
    batch: int,
    nstep: int,
    repeat: int,
    device,
    impl: str = "jax",
    graph_mode: str | None = None,
    unroll: int = 1,
    graph_min_size: int | None = None,
) -> dict:
    from mujoco import mjx

    from naogait_jax.sim.mjx import mjx_data, mjx_model

    qpos0, ctrl = workload(m, batch, nstep)
    with jax.default_device(device):
        mx = mjx_model(m, impl, graph_mode, device)

        def one(u):
            d = mjx_data(m, mx, batch).replace(qpos=jnp.asarray(qpos0, jnp.float32))

            def step(d, uu):
                return mjx.step(mx, d.replace(ctrl=uu)), None

            d, _ = jax.lax.scan(step, d, u, unroll=unroll)
            return d.qpos[2]

        u = jax.device_put(jnp.asarray(ctrl, jnp.float32), device)
        options = (
            None if graph_min_size is None else {"xla_gpu_graph_min_graph_size": graph_min_size}
        )
        compiled, compile_s = aot_compile(
            jax.vmap(one), u, library_options=False, compiler_options=options
        )
        t0 = time.perf_counter()
        jax.block_until_ready(compiled(u))
        first = time.perf_counter() - t0
        rep = 1 if first > SLOW_CALL_S else repeat
        t = measure(lambda i: compiled(u), warmup=0, repeat=rep)
    return {
        "batch": batch,
        "impl": impl,
        "graph_mode": graph_mode,
        "unroll": unroll,
        "xla_gpu_graph_min_graph_size": graph_min_size,
        "steps_per_s": batch * nstep / t.median_s,
        "compile_s": compile_s,
        "device": str(device.device_kind),
        **t.as_dict(),
    }


def bench_simulate(
    n: int,
    on_gpu: bool,
    impls: list[str],
    graph_modes: list[str],
    controllers: tuple[str, ...] = ("feedforward",),
) -> list[dict]:
    """Wall time of sim.simulate() for n random in-bounds gaits (10 steady steps) with MJX on a GPU
    (each of `impls`: "jax" is backend "mjx", "warp" backend "warp" in each of `graph_modes`),
    native on a CPU, under each of `controllers`: the first call (plan and MJX compilation
    included) and a second, warm one. Each Warp graph mode's metrics are compared with the
    first one's (they run the same kernels).
    """
    from bench_solver import compare

    from naogait_jax.gait.params import PARAM_BOUNDS, GaitParams
    from naogait_jax.sim.rollout import simulate

    lo, hi = (np.asarray(b, float) for b in PARAM_BOUNDS)
    x = lo + (hi - lo) * np.random.default_rng(0).random((n, 6))
    p = GaitParams(*x.T)
    out = []
    runs = [("native", None)]
    if on_gpu:
        runs = [
            (backend, mode)
            for backend in ({"jax": "mjx"}.get(i, i) for i in impls)
            for mode in (graph_modes if backend == "warp" else [None])
        ]
    runs = [(b, mode, c) for b, mode in runs for c in controllers]
    first_warp = first_mode = None
    for backend, mode, controller in runs:
        times = []
        for _ in range(2):
            t0 = time.perf_counter()
            m = simulate(p, backend=backend, warp_graph_mode=mode, controller=controller)
            times.append(time.perf_counter() - t0)
        r = {
            "backend": backend,
            "controller": controller,
            "warp_graph_mode": mode,
            "n_gaits": n,
            "first_s": times[0],
            "warm_s": times[1],
            "gaits_per_s": n / times[1],
            "fell": int(m.fell.sum()),
        }
        against = ""
        if backend == "warp":
            if first_warp is None:
                first_warp, first_mode = m, mode
            else:
                c = r[f"against_{first_mode}"] = compare(m, first_warp)
                against = (
                    f"; against {first_mode}: fall verdict differs in "
                    f"{c['fall_verdict_differs']}, largest differences "
                    f"{c['forward_speed']['max_abs']:.2g} m/s, {c['cop_rmse']['max_abs']:.2g} m, "
                    f"{c['energy']['max_abs']:.2g} J"
                )
        out.append(r)
        print(
            f"simulate {backend:6s} {mode or '':12s} {controller} {n} gaits: first "
            f"{times[0]:.1f} s, warm "
            f"{times[1]:.1f} s ({r['gaits_per_s']:.1f} gaits/s; {r['fell']} fell){against}"
        )
    return out


# --- the work of one MJX step (--work) ----------------------------------------------------------
# XLA's count of a program counts each loop body once, so the Newton solver's loops are unrolled
# for the count: its line search (a scan whose steps all run under vmap, where a cond computes
# both branches) and its while loop, for a fixed number of iterations.
def _unrolled_search(cond_fun, body_fun, init_val, max_iter):
    """mjx solver's _while_loop_scan as straight-line code: max_iter steps, done ones frozen."""
    val, go = init_val, cond_fun(init_val)
    for _ in range(max_iter):
        nxt = body_fun(val)
        val = jax.tree.map(lambda a, b, go=go: jnp.where(go, a, b), nxt, val)
        go = go & cond_fun(nxt)
    return val


def step_flops(m: mujoco.MjModel, newton_iterations: int) -> float:
    """XLA's flop count of one MJX (JAX implementation) step of one gait, its solver running
    newton_iterations Newton iterations of m.opt.ls_iterations line-search steps each
    (the count of the program before optimisation, lowered for the CPU)."""
    from unittest import mock

    from mujoco import mjx
    from mujoco.mjx._src import solver

    from naogait_jax.sim.mjx import mjx_data, mjx_model

    def fixed(cond_fun, body_fun, init_val):
        for _ in range(newton_iterations):
            init_val = body_fun(init_val)
        return init_val

    cpu = jax.devices("cpu")[0]
    with jax.default_device(cpu):
        mx = mjx_model(m, "jax", device=cpu)
        d = mjx_data(m, mx, 1)
        with (
            mock.patch.object(solver, "_while_loop_scan", _unrolled_search),
            mock.patch.object(solver.jax.lax, "while_loop", fixed),
        ):
            # a fresh function: jit's trace cache would hand back the first count
            return xla_cost(jax.jit(lambda mx, d: mjx.step(mx, d)).lower(mx, d))["flops"]


def bench_work(m: mujoco.MjModel) -> dict:
    """Flops of one step of one gait: a Newton iteration's (its line-search steps all run, as
    under vmap) and the rest's, and the step's with all m.opt.iterations iterations run. Under
    vmap the solver's loop runs until the batch's slowest member is done, so a batch's step
    costs the rest plus (its largest iteration count) x a Newton iteration's."""
    f1, f2 = step_flops(m, 1), step_flops(m, 2)
    per_iteration = f2 - f1
    rest = f1 - per_iteration
    return {
        "flops_per_newton_iteration": per_iteration,
        "flops_outside_solver_loop": rest,
        "flops_at_max_iterations": rest + m.opt.iterations * per_iteration,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    on_gpu = jax.default_backend() != "cpu"
    ap.add_argument("--max-batch", type=int, default=8192 if on_gpu else 64)
    ap.add_argument("--max-batch-native", type=int, default=None, help="default: --max-batch")
    ap.add_argument("--max-batch-mjx-cpu", type=int, default=16, help="MJX on the CPU")
    ap.add_argument("--nstep", type=int, default=500)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--skip-native", action="store_true")
    ap.add_argument("--skip-mjx", action="store_true")
    ap.add_argument("--mjx-cpu", action="store_true", help="on a GPU machine, also MJX on CPU")
    ap.add_argument("--batches", type=int, nargs="+", default=None, help="sizes to time")
    ap.add_argument(
        "--simulate",
        type=int,
        default=0,
        metavar="N",
        help="also time sim.simulate() end to end (plan + rollout + metrics) for N random gaits",
    )
    ap.add_argument("--iterations", type=int, default=None, help="Newton iterations (model's: 8)")
    ap.add_argument("--ls-iterations", type=int, default=None, help="line search (model's: 4)")
    ap.add_argument("--tolerance", type=float, default=None, help="solver tolerance")
    ap.add_argument(
        "--impl",
        nargs="+",
        choices=("jax", "warp"),
        default=["jax"],
        help="MJX's implementations to time (warp: MuJoCo Warp, needs warp-lang)",
    )
    ap.add_argument(
        "--warp-graph-mode",
        nargs="+",
        choices=WARP_GRAPH_MODES,
        default=[WARP_GRAPH_MODES[0]],
        help="with --impl warp on a GPU: how Warp launches the step's kernels (the library's: "
        "WARP_STAGED; MJX's own default: WARP)",
    )
    ap.add_argument("--unroll", type=int, default=1, help="unroll of the scan over steps")
    ap.add_argument(
        "--xla-graph-min-size",
        type=int,
        default=None,
        help="XLA's xla_gpu_graph_min_graph_size for the rollout (1: its command buffers "
        "capture the loop body)",
    )
    ap.add_argument(
        "--work",
        action="store_true",
        help="also count the work of one MJX step (XLA's flops, the solver's loops unrolled)",
    )
    ap.add_argument(
        "--controller",
        nargs="+",
        default=["feedforward"],
        choices=("feedforward", "position", "feedforward+balance"),
        help="with --simulate: the controllers to time (sim.simulate's controller=)",
    )
    ap.add_argument("--name", default=None)
    ap.add_argument("--out-dir", default=None, help="default benchmarks/results")
    args = ap.parse_args(argv)
    if args.unroll < 1:
        ap.error("--unroll must be >= 1")
    if "warp" in args.impl:
        from naogait_jax.sim.mjx import warp_available

        if not warp_available():
            ap.error("--impl warp needs warp-lang (pip install 'naogait_jax[warp]')")
    name = args.name or f"rollout_{jax.default_backend()}"
    out_dir = Path(args.out_dir) if args.out_dir else None

    env = print_environment()
    env["mujoco"] = mujoco.__version__
    if "warp" in args.impl:
        import warp

        env["warp"] = warp.__version__
    m = sim_model(
        iterations=args.iterations, ls_iterations=args.ls_iterations, tolerance=args.tolerance
    )
    print(
        f"model: nq {m.nq} nv {m.nv} nu {m.nu} nsensordata {m.nsensordata}; timestep "
        f"{m.opt.timestep} s, Newton {m.opt.iterations} it / {m.opt.ls_iterations} ls, "
        f"tolerance {m.opt.tolerance:g}; "
        f"nstep {args.nstep}"
    )
    record: dict = {"env": env, "args": vars(args), "native": [], "mjx": [], "mjx_cpu": []}
    sizes = lambda top: [b for b in (args.batches or BATCHES) if b <= top] or [1]

    def variants(dev) -> list[tuple[str, str | None]]:
        """(impl, Warp graph mode) pairs to time on dev; graph modes apply to Warp on a GPU."""
        modes = args.warp_graph_mode if dev.platform != "cpu" else [None]
        return [(i, g) for i in args.impl for g in (modes if i == "warp" else [None])]

    if not args.skip_native:
        for b in sizes(args.max_batch_native or args.max_batch):
            r = bench_native(m, b, args.nstep, args.threads, args.repeat)
            record["native"].append(r)
            print(f"native  {args.threads} thr  batch {b:5d}: {r['steps_per_s']:12,.0f} steps/s")
    if not args.skip_mjx:
        runs = [("mjx", jax.devices()[0], args.max_batch)]
        if on_gpu and args.mjx_cpu:
            runs.append(("mjx_cpu", jax.devices("cpu")[0], args.max_batch_mjx_cpu))
        elif not on_gpu:
            runs = [("mjx_cpu", jax.devices("cpu")[0], args.max_batch_mjx_cpu)]
        for key, dev, top in runs:
            for b in sizes(top):
                for impl, mode in variants(dev):
                    r = bench_mjx(
                        m,
                        b,
                        args.nstep,
                        args.repeat,
                        dev,
                        impl,
                        mode,
                        args.unroll,
                        args.xla_graph_min_size,
                    )
                    record[key].append(r)
                    print(
                        f"{key:8s} {impl:4s} {mode or '':14s} {dev.platform:4s}  batch {b:5d}: "
                        f"{r['steps_per_s']:12,.0f} steps/s  (compile {r['compile_s']:.1f} s)"
                    )
                    write_record(name, record, out_dir)
    if args.work:
        w = record["work"] = bench_work(m)
        write_record(name, record, out_dir)
        print(
            f"work: {w['flops_outside_solver_loop']:,.0f} flops a step outside the solver's loop, "
            f"{w['flops_per_newton_iteration']:,.0f} a Newton iteration "
            f"({m.opt.ls_iterations} line-search steps), "
            f"{w['flops_at_max_iterations']:,.0f} with all {m.opt.iterations} iterations"
        )
    if args.simulate:
        record["simulate"] = bench_simulate(
            args.simulate, on_gpu, args.impl, args.warp_graph_mode, tuple(args.controller)
        )
        write_record(name, record, out_dir)
    path = write_record(name, record, out_dir)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
