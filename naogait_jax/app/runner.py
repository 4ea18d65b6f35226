"""The run loop: NSGA-II (and its refinement variants) in checkpointed chunks, and the
evosax baselines.

NSGA-II generations run on the optimisers' one driver, ``nsga2_loop``, ``chunk`` at a time
(``separate_fn=True``: variation, the gait evaluation and survival are three compiled programs,
and the evaluation's is the initial population's, so the costly gait pipeline compiles once);
its callback records each chunk and checkpoints the state atomically every
``checkpoint_every`` generations (:mod:`naogait_jax.app.record`), its guard defers Ctrl-C to
the chunk's end. ``hybrid`` refines the first front after every chunk of ``grad_every``
generations (the driver's after-chunk hook); ``nsga2+refine`` refines the final front once;
``--robust K`` swaps in the gait problem with the robustness constraint.
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import numpy as np

from naogait_jax.app.devices import place_state
from naogait_jax.app.record import (
    TIMINGS,
    RunRecord,
    append_row,
    interrupts_deferred,
    save_checkpoint,
    timed,
)
from naogait_jax.app.settings import PROG, HybridSettings, RunSettings, UsageError
from naogait_jax.gait.problem import gait_problem


def _refine_front(state, problem_one, lower, upper, rs, pop_size: int, nsga2_config):
    """One refinement of ``state``'s first front with RefineSettings or HybridSettings ``rs``
    (``steps`` or ``grad_steps`` gradient steps); returns (state, metrics)."""
    import jax.numpy as jnp

    from naogait_jax import sharding as shd
    from naogait_jax.optim.hybrid import refine_front_jit

    steps = rs.grad_steps if isinstance(rs, HybridSettings) else rs.steps
    sharding = shd.sharding_of(state.X)
    dt = state.X.dtype
    new, metrics = refine_front_jit(
        state,
        problem_one,
        lower,
        upper,
        jnp.asarray(rs.learning_rate, dt),
        jnp.asarray(rs.penalty, dt),
        config=nsga2_config,
        grad_steps=int(steps),
        n_refine=int(rs.n_refine or pop_size),
        eps=float(rs.eps),
        temperature=float(rs.temperature),
    )
    if sharding is not None:  # XLA may hand a gathered population back: spread it again
        new = place_state(new, list(sharding.mesh.devices.flat))
    return new, metrics


# ----------------------------------------------------------------------------- the run loop


def _choose_chunk(remaining: int, limit: int) -> int:
    """Largest chunk <= limit dividing ``remaining``: every call has one length (one compile)."""
    for c in range(max(1, min(limit, remaining)), 0, -1):
        if remaining % c == 0:
            return c
    return 1


def _fmt_best(best: np.ndarray) -> str:
    S, E, Fv = (float(v) for v in best)
    if not math.isfinite(S):
        return "no feasible gait"
    return f"S={S * 1e3:.4g}mm E={E:.4g}J Fv={Fv:.4g}s/m"


class _Progress:
    """tqdm bar over generations (stderr), or nothing when quiet."""

    def __init__(self, total: int, initial: int, desc: str, quiet: bool):
        self.bar = None
        if not quiet:
            from tqdm import tqdm

            self.bar = tqdm(
                total=total,
                initial=initial,
                desc=desc,
                unit="gen",
                file=sys.stderr,
                dynamic_ncols=True,
            )

    def update(self, n: int, evals_per_s: float, hv: float, feas: float, best, extra="") -> None:
        if self.bar is None:
            return
        self.bar.set_postfix_str(
            f"{evals_per_s:.0f} eval/s hv={hv:.4g} feasible={feas:.0%}{extra} {_fmt_best(best)}",
            refresh=False,
        )
        self.bar.update(n)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _init_record(
    settings: RunSettings, fn, lower, upper, k_init, t0: float, devices=None
) -> RunRecord:
    from naogait_jax.gait.objectives import reference_point
    from naogait_jax.optim.hypervolume import hypervolume_host
    from naogait_jax.optim.nsga2 import nsga2_init
    from naogait_jax.sharding import to_host

    state = nsga2_init(
        k_init, fn, lower, upper, settings.pop_size, settings.nsga2, devices, separate_fn=True
    )
    F, v = to_host((state.F, state.violation))
    ref = (
        np.asarray(settings.ref_point, np.float64)
        if settings.ref_point is not None
        else reference_point(settings.gait)  # fixed by the problem: runs compare
    )
    rec = RunRecord(state=state, ref_point=ref)
    feas = v <= 0
    best = np.where(feas[:, None], F, np.inf).min(axis=0)
    append_row(
        rec.history,
        generation=0,
        n_evals=int(state.n_evals),
        hypervolume=hypervolume_host(F, ref, violation=v),
        feasible_fraction=float(feas.mean()),
        best=best,
        elapsed_s=time.perf_counter() - t0,
        min_violation=float(np.min(v)),
    )
    return rec


def _record_refinement(rec: RunRecord, before, metrics) -> None:
    from naogait_jax.optim.hypervolume import hypervolume_host
    from naogait_jax.sharding import to_host

    after = rec.state
    m = {k: int(v) if k != "mean_improvement" else float(v) for k, v in metrics.items()}
    rec.extra_evals += m["fn_evals"] + m["grad_evals"]
    hv = lambda s: hypervolume_host(to_host(s.F), rec.ref_point, violation=to_host(s.violation))
    append_row(
        rec.refine_history,
        generation=int(after.generation),
        n_refined=m["n_refined"],
        hypervolume_before=hv(before),
        hypervolume_after=hv(after),
        mean_improvement=m["mean_improvement"],
        n_evals_fn=m["fn_evals"],
        n_evals_grad=m["grad_evals"],
    )


def run_ga(
    settings: RunSettings,
    out: Path,
    rec: RunRecord | None,
    quiet: bool,
    stop_after: int | None,
    devices: list | None = None,
) -> RunRecord:
    """NSGA-II (and its refinement variants) in checkpointed chunks; returns the record.

    devices: spread the population over these devices (None or one: not sharded).
    Raises KeyboardInterrupt with ``rec`` attached (``exc.record``) so the caller can write the
    last finished chunk's results.
    """
    import jax

    from naogait_jax.gait.params import search_bounds
    from naogait_jax.optim.nsga2 import Chunk, nsga2_loop
    from naogait_jax.sharding import to_host

    if devices is not None and len(devices) < 2:
        devices = None

    fn, fn_one = gait_problem(settings.gait)
    robust = None
    if settings.robust.n_rollouts:  # the robustness constraint (validated: --algo nsga2 only)
        from naogait_jax.sim.robustness import robust_problem

        r = settings.robust
        robust = robust_problem(settings.gait, r.n_rollouts, r.min_robustness, r.steady_steps,
                                settings.seed)  # fmt: skip
        fn = robust.fn
    lower, upper = search_bounds(settings.gait, jax.numpy.result_type(float))
    k_init, k_run = jax.random.split(jax.random.key(settings.seed))
    G = settings.generations
    base = 0.0 if rec is None else rec.elapsed  # wall time of earlier sessions [s]
    t0 = time.perf_counter()
    elapsed = lambda: base + time.perf_counter() - t0
    bar = None
    try:
        if rec is None:
            if settings.algo == "hybrid":
                chunk = settings.hybrid.grad_every
            else:
                chunk = _choose_chunk(G, min(settings.chunk, settings.checkpoint_every))
            if not quiet:
                print(
                    f"[{PROG}] compiling the gait evaluation (cached for later runs) ...",
                    file=sys.stderr,
                    flush=True,
                )
            with timed("init_s"):
                rec = _init_record(settings, fn, lower, upper, k_init, t0, devices)
            rec.chunk = chunk
            rec.elapsed = elapsed()
            save_checkpoint(out, settings, rec)
        else:
            rec.state = place_state(rec.state, devices)
        rec.n_devices = 1 if devices is None else len(devices)
        if settings.algo != "hybrid" and (G - rec.generation) % rec.chunk:
            rec.chunk = _choose_chunk(G - rec.generation, rec.chunk)  # --gens was extended
        if rec.generation < G:
            rec.refined = False  # --gens extended a refined run: refine again at the end
        bar = _Progress(G, rec.generation, settings.algo, quiet)
        last_ckpt = rec.generation
        hy = settings.hybrid

        def refine_chunk(state, n: int):  # --algo hybrid: after every whole chunk
            if settings.algo != "hybrid" or n != hy.grad_every or hy.grad_steps <= 0:
                return state, None
            return _refine_front(state, fn_one, lower, upper, hy, settings.pop_size, settings.nsga2)

        def commit(c: Chunk) -> bool:
            """Record a finished chunk; True stops the run (--stop-after)."""
            nonlocal last_ckpt
            hist, n = c.history, len(c.history["n_evals"])
            g0, evals0 = rec.generation, int(rec.state.n_evals)
            t_end = time.perf_counter()
            t_chunk = t_end - c.seconds
            # The chunk is complete: commit it as a whole (even a second signal waits for it).
            with interrupts_deferred():
                TIMINGS["generations_s"] = TIMINGS.get("generations_s", 0.0) + c.seconds
                rec.state = c.state
                for i in range(n):
                    append_row(
                        rec.history,
                        generation=g0 + i + 1,
                        n_evals=int(hist["n_evals"][i]) + rec.extra_evals,
                        hypervolume=float(hist["hypervolume"][i]),
                        feasible_fraction=float(hist["feasible_fraction"][i]),
                        best=np.asarray(hist["best"][i], np.float64),
                        elapsed_s=base + (t_chunk - t0) + c.seconds * (i + 1) / n,
                        min_violation=float(hist["min_violation"][i]),
                    )
                if c.extra is not None:  # counted from the next generation, as hybrid()
                    _record_refinement(rec, c.before, c.extra)
                rec.elapsed = elapsed()
                if rec.generation - last_ckpt >= settings.checkpoint_every or rec.generation == G:
                    save_checkpoint(out, settings, rec)
                    last_ckpt = rec.generation
            evals = int(hist["n_evals"][-1]) - evals0
            extra = ""
            if robust is not None and len(robust.last.get("robustness", ())):
                extra = f" robustness={np.median(robust.last['robustness']):.2f}"  # median
            bar.update(n, evals / max(c.seconds, 1e-9), float(hist["hypervolume"][-1]),
                       float(hist["feasible_fraction"][-1]), hist["best"][-1], extra)  # fmt: skip
            return stop_after is not None and stop_after <= rec.generation < G

        # A signal during a chunk is held until the chunk is committed, then ends the run at
        # this safe point (a second one ends it at once). Raised from inside the chunk's many
        # compiled calls instead, an interrupt could be lost in JAX's dispatch.
        nsga2_loop(
            rec.state, k_run, fn, lower, upper, settings.nsga2, G - rec.generation,
            rec.ref_point, chunk=rec.chunk, separate_fn=True, after_chunk=refine_chunk,
            callback=commit, guard=lambda: interrupts_deferred(second_interrupts=True),
        )  # fmt: skip
        if rec.generation < G:  # --stop-after
            save_checkpoint(out, settings, rec)
            rec.status = "stopped"
            return rec
        bar.close()
        bar = None
        if settings.algo == "nsga2+refine" and not rec.refined and settings.refine.steps > 0:
            if not quiet:
                print(
                    f"[{PROG}] refining the Pareto set ({settings.refine.steps} gradient "
                    "steps) ...",
                    file=sys.stderr,
                    flush=True,
                )
            before = rec.state
            with timed("refine_s"):
                state, metrics = _refine_front(
                    rec.state, fn_one, lower, upper, settings.refine, settings.pop_size,
                    settings.nsga2,
                )  # fmt: skip
                jax.block_until_ready(state)
            with interrupts_deferred():
                rec.state = state
                _record_refinement(rec, before, metrics)
                rec.refined = True
                rec.elapsed = elapsed()
                save_checkpoint(out, settings, rec)
        rec.status = "complete"
        if jax.process_count() > 1:  # the report reads the population on the host
            rec.state = type(rec.state)(*to_host(tuple(rec.state)))
        return rec
    except KeyboardInterrupt as e:
        if rec is not None:
            rec.status = "interrupted"
            if rec.state is not None:
                save_checkpoint(out, settings, rec)
        e.record = rec  # type: ignore[attr-defined]
        raise
    finally:
        if bar is not None:
            bar.close()


def run_es_baseline(settings: RunSettings, quiet: bool) -> RunRecord:
    """One evosax baseline run (not chunked: evosax's loop is one compiled call)."""
    import jax

    from naogait_jax.gait.params import search_bounds
    from naogait_jax.optim.es import run_es

    fn, _ = gait_problem(settings.gait)
    lower, upper = search_bounds(settings.gait, jax.numpy.result_type(float))
    if not quiet:
        print(
            f"[{PROG}] running {settings.algo} ({settings.generations} generations in one "
            "compiled call; no progress bar) ...",
            file=sys.stderr,
            flush=True,
        )
    t0 = time.perf_counter()
    try:
        res = run_es(
            fn,
            lower,
            upper,
            algorithm=settings.algo,
            pop_size=settings.pop_size,
            generations=settings.generations,
            key=jax.random.key(settings.seed),
            penalty=settings.es.penalty,
            bound_penalty=settings.es.bound_penalty,
            std_init=settings.es.std_init,
        )
        jax.block_until_ready(res)
    except ValueError as e:
        raise UsageError(f"{settings.algo}: {e}") from None
    wall = time.perf_counter() - t0
    h = jax.tree.map(np.asarray, res.history)
    G = len(h.n_evals)
    best = np.full((G, 3), np.nan)
    if G:
        best[-1] = np.asarray(res.best_F, np.float64)
    rec = RunRecord(
        ref_point=None if settings.ref_point is None else np.asarray(settings.ref_point, np.float64)
    )
    rec.history = {
        "generation": list(range(1, G + 1)),
        "n_evals": list(h.n_evals),
        "hypervolume": [math.nan] * G,
        "feasible_fraction": list(h.feasible_fraction),
        "best": list(best),
        "elapsed_s": [wall * (i + 1) / G for i in range(G)],
        "best_fitness": list(h.best_fitness),
        "best_scalarisation": list(h.best_scalarisation),
        "best_violation": list(h.best_violation),
        "min_violation": list(h.best_violation),  # best so far (no population min in evosax)
        "mean_fitness": list(h.mean_fitness),
    }
    rec.es_result = res
    rec.elapsed = wall
    rec.status = "complete"
    return rec
