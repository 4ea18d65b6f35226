"""Generic, vectorised NSGA-II (Deb et al. 2002) in JAX, with constrained domination.

The algorithm knows nothing of gaits: it minimises ``fn: X (N, d) -> (F (N, m), violation (N,))``
over the box ``[lower, upper]``; ``fn`` is a batch function (already vectorised over rows) and
must be jit-able. ``violation >= 0`` is the total constraint violation, 0 meaning feasible; rows
with NaN violation or non-finite objectives are treated as infeasible with violation ``+inf``.

One generation (``nsga2_step``), for population size ``N`` and offspring count ``lambda``:

1. ``lambda`` parents by crowded binary tournament (rank, then crowding distance), paired;
2. SBX crossover per pair (prob ``crossover_prob``, per gene ``crossover_prob_var``), then
   polynomial mutation per gene (prob ``mutation_prob``, default ``1/d``), pymoo semantics;
3. evaluate the ``lambda`` children;
4. (mu + lambda) survival: the ``N + lambda`` parents and children are ranked by constrained
   non-dominated sorting and crowding distance, and the best ``N`` survive.

Generation gap. ``offspring count lambda = round(generation_gap * N)`` (half rounded up, at least
1), and survival is always (mu + lambda) of ``N + lambda`` back to ``N``. So gap 1.0 is standard
NSGA-II (``2N -> N``); the thesis' gap 0.95 with ``N = 100`` breeds 95 children per generation
and keeps the best 100 of 195 (the best parents carry over, as in any elitist (mu + lambda)).

Randomness and resumability. Every generation uses ``jax.random.fold_in(key, g)`` where ``g`` is
the state's generation counter before the step, so running 100 generations in one scan gives
bitwise the same state as 4 chunks of 25 from saved states (:func:`nsga2_run`). Same key, same
result.

Hypervolume history (``NSGA2Config.hv_backend``). Exact, of the feasible non-dominated set of the
population after each generation, against a fixed reference point:

* ``"jax"``: computed inside the scan (:func:`naogait_jax.optim.hypervolume.hypervolume_jax`); 2
  or 3 objectives; the 3-D version is ``O(N**2)`` memory.
* ``"host"``: the scan records each generation's front (``(G, N, m)`` objectives plus a mask;
  ``G * N * m`` floats on the device) and moocore computes the volumes after the scan.
* ``"auto"`` (default): ``"jax"`` for 2 objectives and for 3 with ``N <= 1024``, else ``"host"``.
* ``"none"``: NaN.

Reference point. ``ref_point=None`` derives one from the *initial* population: the feasible
per-objective worst plus 10% of the range (``naogait_jax.optim.hypervolume.default_ref_point``).
For the test problems pass ``Problem.ref_point``. Either way it stays fixed for the whole run.

Limits. Sorting keeps a bit-packed ``(N + lambda)**2 / 8`` byte dominance matrix (50 MB at
``N = 10,000``, 5 GB at 100,000) and costs ``O((N + lambda)**2 * m)`` per generation plus one
pass over the matrix per front peeled; see :mod:`naogait_jax.optim.nsga2_ops`. A generation's
time on a GPU, from 100 to 100,000: BENCHMARKS.md, 'NSGA-II' (``benchmarks/bench_nsga2.py``; a
random start, with many fronts, is slower than after burn-in). ``pop_size >= 4`` (any
parity). The evaluation counter is int32.

The history holds generations 1..G (the state after each step), not the initial population.
"""

from __future__ import annotations

import contextlib
import functools
import math
import time
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from naogait_jax import sharding as shd
from naogait_jax import xla_options
from naogait_jax.optim import nsga2_steps as S
from naogait_jax.optim.hypervolume import (
    default_ref_point,
    hypervolume_history_host,
)
from naogait_jax.optim.types import (
    DEFAULT_PRESET,
    PRESETS,
    PYMOO_CONFIG,
    SEED_PRESET,
    BatchFn,
    NSGA2Config,
    NSGA2Result,
    NSGA2State,
    Preset,
)

_HV_BACKENDS = ("auto", "jax", "host", "none")


# ----------------------------------------------------------------------------- validation


def _concrete(x: Any) -> np.ndarray | None:
    """``x`` as a float64 numpy array, or None if it is traced (inside the caller's jit)."""
    try:
        return np.asarray(x, np.float64)
    except (jax.errors.TracerArrayConversionError, jax.errors.ConcretizationTypeError):
        return None


def _check_bounds(lower: Any, upper: Any) -> int:
    lo_shape, up_shape = jnp.shape(lower), jnp.shape(upper)
    if len(lo_shape) != 1 or lo_shape != up_shape or lo_shape[0] < 1:
        raise ValueError(f"lower and upper must be (d,) with d >= 1, got {lo_shape}, {up_shape}")
    lo, up = _concrete(lower), _concrete(upper)
    if lo is not None and up is not None:
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(up))):
            raise ValueError("lower and upper must be finite")
        if np.any(lo >= up):
            bad = np.flatnonzero(lo >= up).tolist()
            raise ValueError(f"need lower < upper in every variable; violated at indices {bad}")
    return lo_shape[0]


def check_config(config: NSGA2Config, pop_size: int | None = None) -> None:
    if not isinstance(config, NSGA2Config):
        raise ValueError(f"config must be an NSGA2Config, got {type(config).__name__}")
    for name in ("crossover_prob", "crossover_prob_var", "crossover_prob_bin"):
        if not 0.0 <= getattr(config, name) <= 1.0:
            raise ValueError(f"config.{name} must be in [0, 1], got {getattr(config, name)}")
    if config.mutation_prob is not None and not 0.0 <= config.mutation_prob <= 1.0:
        raise ValueError(
            f"config.mutation_prob must be in [0, 1] or None, got {config.mutation_prob}"
        )
    if config.eta_crossover < 0 or config.eta_mutation < 0:
        raise ValueError("config.eta_crossover and config.eta_mutation must be >= 0")
    if not (config.generation_gap > 0 and math.isfinite(config.generation_gap)):
        raise ValueError(f"config.generation_gap must be > 0, got {config.generation_gap}")
    if config.hv_backend not in _HV_BACKENDS:
        raise ValueError(
            f"config.hv_backend must be one of {_HV_BACKENDS}, got {config.hv_backend!r}"
        )
    if not (isinstance(config.sort_unroll, int) and config.sort_unroll >= 1):
        raise ValueError(f"config.sort_unroll must be an int >= 1, got {config.sort_unroll}")
    rpp = config.sort_rows_per_pass
    if rpp is not None and not (isinstance(rpp, int) and rpp >= 32):
        raise ValueError(f"config.sort_rows_per_pass must be None or an int >= 32, got {rpp}")


def _check_pop_size(pop_size: Any) -> int:
    if isinstance(pop_size, bool) or not isinstance(pop_size, int | np.integer):
        raise ValueError(f"pop_size must be an int, got {pop_size!r}")
    if pop_size < 4:
        raise ValueError(f"pop_size must be >= 4, got {pop_size}")
    return int(pop_size)


@functools.lru_cache(maxsize=256)
def _fn_n_obj(fn: BatchFn, n: int, d: int, dtype: str, separate: bool = False) -> int:
    """Check ``fn``'s output shapes on an (n, d) batch with ``jax.eval_shape`` (cached, so a
    repeated call does not trace ``fn`` again); returns the number of objectives.

    separate: trace it as ``_evaluate_jit`` (``separate_fn``'s program) does, whose call then
    finds the trace in jit's cache: a gait pipeline, slow to trace, is traced once, not twice.
    """
    sds = jax.ShapeDtypeStruct((n, d), jnp.dtype(dtype))
    try:
        out = _evaluate_jit.eval_shape(fn, sds, None) if separate else jax.eval_shape(fn, sds)
    except Exception as e:  # any tracing failure means fn cannot be used here
        raise ValueError(
            f"fn failed on an ({n}, {d}) {dtype} batch: {type(e).__name__}: {e}"
        ) from e
    if not (isinstance(out, tuple | list) and len(out) == 2):
        raise ValueError(f"fn must return (F (N, m), violation (N,)), got {out}")
    F, v = out
    if len(F.shape) != 2 or F.shape[0] != n or F.shape[1] < 1:
        raise ValueError(f"fn's F must have shape ({n}, m) with m >= 1, got {F.shape}")
    if tuple(v.shape) != (n,):
        raise ValueError(f"fn's violation must have shape ({n},), got {v.shape}")
    for name, a in (("F", F), ("violation", v)):
        if not (jnp.issubdtype(a.dtype, jnp.floating) or jnp.issubdtype(a.dtype, jnp.integer)):
            raise ValueError(f"fn's {name} must be real, got dtype {a.dtype}")
    return int(F.shape[1])


def _check_fn(
    fn: BatchFn, pop_size: int, d: int, config: NSGA2Config, n_dev: int = 1, separate: bool = False
) -> int:
    """Check ``fn`` on the batches it will see (a device's share when sharded over ``n_dev``:
    the same shapes as the run traces, so a jitted ``fn``'s traces are reused); returns m.
    separate: the run scores with ``separate_fn``, so ``fn`` sees (max(N, lam), d) alone."""
    if not callable(fn):
        raise ValueError(f"fn must be callable, got {type(fn).__name__}")
    dt = jnp.dtype(S.float_dtype()).name
    try:
        hash(fn)
    except TypeError as e:
        raise ValueError("fn must be hashable (it is a static argument of jax.jit)") from e
    if separate and n_dev == 1:
        return _fn_n_obj(fn, _eval_rows(pop_size, config), d, dt, True)
    n = pop_size // n_dev
    m = _fn_n_obj(fn, n, d, dt)
    lam = -(-config.n_offspring(pop_size) // n_dev)  # padded to whole rows per device
    if lam != n and _fn_n_obj(fn, lam, d, dt) != m:
        raise ValueError("fn returns a different number of objectives for another batch size")
    return m


# ----------------------------------------------------------------------------- algorithm


# Only the sort settings of the config matter for the initial population: configs differing in
# anything else share one compiled init.
_init_jit = xla_options.jit(
    S.init,
    static_argnames=("fn", "pop_size", "sort_unroll", "sort_rows_per_pass", "sharding"),
)
_step_jit = xla_options.jit(S.step, static_argnames=("fn", "config", "sharding"))


# fn as a program of its own (``separate_fn``): one compile of fn at (rows, d) serves the
# initial population and every generation's children, both padded to rows = max(N, lam).
# On the CPU, NSGA-II's own programs there compile lighter: they work on a few hundred numbers,
# so compiling is most of their cost. XLA's MLIR fusion emitters and LLVM's optimisation are
# what takes the time. At population 100 on 2 cores: the two that run once compile without
# either in 0.06 and 0.23 s instead of 0.77 and 0.73 s; the variation at LLVM's level 1 in 1.3 s
# instead of 3.0 (0.63 against 0.34 ms a call). It keeps the emitters: without them its powers
# and logarithms would round otherwise than in nsga2_run's fused program, which must give the
# same run bit for bit (test_separate_fn_equals_scan_bitwise). The survival keeps XLA's
# defaults: its sort, quadratic in the population, is the one hot part here (3x slower at
# level 0, 13% at level 1).
_CPU_RUN_ONCE = {
    "xla_backend_optimization_level": 0,
    "xla_llvm_disable_expensive_passes": True,
    "xla_cpu_use_fusion_emitters": False,
}
_CPU_LIGHT = {"xla_backend_optimization_level": 1}
_evaluate_jit = xla_options.jit(S.evaluate_rows, static_argnames=("fn", "sharding"))
_init_population_jit = xla_options.jit(
    S.init_population, static_argnames=("pop_size", "rows"), cpu_compiler_options=_CPU_RUN_ONCE
)
_init_sort_jit = xla_options.jit(
    S.init_sort,
    static_argnames=("pop_size", "sort_unroll", "sort_rows_per_pass", "sharding"),
    cpu_compiler_options=_CPU_RUN_ONCE,
)
_variation_jit = xla_options.jit(
    S.ask, static_argnames=("config", "rows"), cpu_compiler_options=_CPU_LIGHT
)
_survival_jit = xla_options.jit(S.tell, static_argnames=("config", "sharding"))


def _eval_rows(pop_size: int, config: NSGA2Config) -> int:
    return max(pop_size, config.n_offspring(pop_size))


def _run_separate(state, key, fn, lower, upper, config, generations, ref_point, sharding):
    # A Python loop over generations (three compiled calls each, about 0.1 ms of dispatch):
    # the price of not compiling fn into every chunk length's program.
    rows = _eval_rows(state.X.shape[0], config)
    history = []
    for _ in range(generations):
        children = _variation_jit(key, state, lower, upper, config, rows)
        Fc, vc = _evaluate_jit(fn, children, sharding)
        state, metrics = _survival_jit(state, children, Fc, vc, config, ref_point, sharding)
        history.append(metrics)
    if not history:  # what the scan returns for zero generations (shapes only: no compile)
        d, dt = state.X.shape[1], state.X.dtype
        scored = [jax.ShapeDtypeStruct(s, dt) for s in ((rows, d), (rows, state.F.shape[1]))]
        scored.append(jax.ShapeDtypeStruct((rows,), dt))
        survive = lambda *a: S.tell(*a, config, ref_point, sharding)
        shapes = jax.eval_shape(survive, state, *scored)[1]
        return state, jax.tree.map(lambda a: jnp.zeros((0, *a.shape), a.dtype), shapes)
    # Stacked on the host: eager jnp.stack compiles a program for each kind of metric (0.4 s of
    # a cold main job, after the evaluation's compile); the metrics are a few numbers each.
    host = jax.device_get(history)
    return state, jax.tree.map(lambda *xs: jax.device_put(np.stack(xs)), *host)


@xla_options.jit(static_argnames=("fn", "config", "generations", "sharding"))
def _run_jit(state, key, fn, lower, upper, config, generations, ref_point, sharding=None):
    def body(s, _):
        return S.step(key, s, fn, lower, upper, config, ref_point, sharding)

    return jax.lax.scan(body, state, None, length=generations)


def nsga2_init(
    key: jax.Array,
    fn: BatchFn,
    lower: jax.Array,
    upper: jax.Array,
    pop_size: int,
    config: NSGA2Config = NSGA2Config(),
    devices: shd.DevicesLike = None,
    separate_fn: bool = False,
) -> NSGA2State:
    """Uniform random initial population in ``[lower, upper]``, evaluated, ranked and crowded.

    Args:
      key: PRNG key. fn: batch function. lower, upper: (d,) finite bounds, lower < upper.
      pop_size: N >= 4. config: static settings.
      devices: None (one device) or the devices to spread the population over (a count, a list,
        a Mesh; see :mod:`naogait_jax.sharding`); ``pop_size`` must divide by their number.
      separate_fn: score with ``fn`` compiled as a program of its own, the one that
        ``nsga2_run(..., separate_fn=True)`` calls (see there).
    Returns:
      :class:`NSGA2State` with ``generation = 0`` and ``n_evals = pop_size`` (sharded along the
      population axis when ``devices`` names more than one device).
    Raises:
      ValueError: on bad bounds, pop size, config, devices or ``fn`` output shapes.
    """
    pop_size = _check_pop_size(pop_size)
    check_config(config)
    d = _check_bounds(lower, upper)
    sharding = _sharding_for(devices, pop_size)
    _check_fn(fn, pop_size, d, config, shd.n_shards(sharding), separate_fn)
    if separate_fn:
        rows = _eval_rows(pop_size, config)
        X = _init_population_jit(key, lower, upper, pop_size, rows)
        F, v = _evaluate_jit(fn, X, sharding)
        args = (pop_size, config.sort_unroll, config.sort_rows_per_pass, sharding)
        return _init_sort_jit(X, F, v, *args)
    args = (pop_size, config.sort_unroll, config.sort_rows_per_pass, sharding)
    return _init_jit(key, fn, lower, upper, *args)


def _sharding_for(devices: shd.DevicesLike, pop_size: int):
    """The population sharding for ``devices`` (None for one device); checks divisibility."""
    if devices is None:
        return None
    sharding = shd.population_sharding(devices)
    if shd.n_shards(sharding) == 1:
        return None
    shd.check_divisible(pop_size, shd.n_shards(sharding))
    return sharding


def nsga2_step(
    key: jax.Array,
    state: NSGA2State,
    fn: BatchFn,
    lower: jax.Array,
    upper: jax.Array,
    config: NSGA2Config = NSGA2Config(),
    ref_point: jax.Array | None = None,
) -> tuple[NSGA2State, dict[str, jax.Array]]:
    """One NSGA-II generation (jit-compiled; also usable inside the caller's jit).

    ``key`` is the run key: the generation's key is ``fold_in(key, state.generation)``.

    Returns:
      ``(new_state, metrics)``; metrics: ``feasible_fraction ()``, ``best (m,)``,
      ``min_violation ()``, ``n_evals ()``, and with ``ref_point`` either ``hypervolume ()``
      (JAX backend) or ``front_F (N, m)`` / ``front_mask (N,)`` (host backend; see
      :func:`finalize_history`).
    """
    check_config(config)
    d = _check_bounds(lower, upper)
    if state.X.shape[1] != d:
        raise ValueError(f"state has d = {state.X.shape[1]} variables, bounds have {d}")
    sharding = shd.sharding_of(state.X)
    _check_fn(fn, state.X.shape[0], d, config, shd.n_shards(sharding))
    return _step_jit(key, state, fn, lower, upper, config, ref_point, sharding)


def nsga2_run(
    state: NSGA2State,
    key: jax.Array,
    fn: BatchFn,
    lower: jax.Array,
    upper: jax.Array,
    config: NSGA2Config = NSGA2Config(),
    generations: int = 1,
    ref_point: jax.Array | None = None,
    separate_fn: bool = False,
) -> tuple[NSGA2State, dict[str, jax.Array]]:
    """``generations`` NSGA-II steps from ``state`` in one jit-compiled ``lax.scan``.

    ``separate_fn=True`` instead compiles ``fn`` as a program of its own, at the shape
    ``nsga2_init(..., separate_fn=True)`` uses too, and runs the generations as a host loop of
    three compiled calls (variation, ``fn``, survival). For an ``fn`` that takes long to compile
    (the gait problem) this compiles it once in all instead of once more for every chunk
    length; the loop adds a little dispatch a generation (measured: benchmarks/HISTORY.md, 'The
    main job'). Same results.

    Chunks compose bitwise: ``run(run(s, k, ..., 25), k, ..., 75)`` equals ``run(s, k, ..., 100)``
    (same ``key`` for every chunk). Compiled once per (fn, config, generations, shapes, dtypes).
    A state sharded over several devices (from ``nsga2_init(..., devices=...)`` or
    :func:`naogait_jax.sharding.shard_population`) stays sharded through every generation: each
    device scores its share of the children, and the sort sees the whole population.

    Returns:
      ``(state, metrics)`` with every metric of :func:`nsga2_step` stacked along a leading
      axis of length ``generations``. Pass the metrics to :func:`finalize_history` for numpy
      arrays with the hypervolume filled in.
    """
    if isinstance(generations, bool) or not isinstance(generations, int) or generations < 0:
        raise ValueError(f"generations must be an int >= 0, got {generations!r}")
    check_config(config)
    d = _check_bounds(lower, upper)
    if state.X.shape[1] != d:
        raise ValueError(f"state has d = {state.X.shape[1]} variables, bounds have {d}")
    n_dev = shd.n_shards(shd.sharding_of(state.X))
    _check_fn(fn, state.X.shape[0], d, config, n_dev, separate_fn)
    dt = S.float_dtype()
    if ref_point is not None:
        ref_point = jnp.asarray(ref_point, dt)
        if ref_point.shape != state.F.shape[1:]:
            raise ValueError(
                f"ref_point must have shape {state.F.shape[1:]}, got {ref_point.shape}"
            )
    run = _run_separate if separate_fn else _run_jit
    lower, upper = jnp.asarray(lower, dt), jnp.asarray(upper, dt)
    return run(
        state, key, fn, lower, upper, config, generations, ref_point, shd.sharding_of(state.X)
    )


def finalize_history(
    metrics: dict[str, jax.Array], ref_point: np.ndarray | None
) -> dict[str, np.ndarray]:
    """Stacked scan metrics -> numpy history with ``hypervolume (G,)`` always present.

    Host-backend fronts (``front_F``, ``front_mask``) are turned into exact hypervolumes with
    moocore and dropped; without a reference point the hypervolume is NaN.
    """
    metrics = shd.to_host(metrics)
    out = {k: np.asarray(v) for k, v in metrics.items() if k not in ("front_F", "front_mask")}
    G = out["n_evals"].shape[0]
    if "front_F" in metrics:
        out["hypervolume"] = hypervolume_history_host(
            np.asarray(metrics["front_F"]), np.asarray(metrics["front_mask"]), ref_point
        )
    elif "hypervolume" not in out:
        out["hypervolume"] = np.full(G, np.nan)
    return out


class Chunk(NamedTuple):
    """What :func:`nsga2_loop` hands its callback after each chunk of generations."""

    state: NSGA2State  # after the chunk (and ``after_chunk``'s change of it)
    history: dict[str, np.ndarray]  # the chunk's generations (:func:`finalize_history`)
    extra: Any  # what ``after_chunk`` returned beside the state (None without one)
    before: NSGA2State  # after the chunk's generations, before ``after_chunk``
    seconds: float  # wall time of the chunk, ``after_chunk`` included [s]


def nsga2_loop(
    state: NSGA2State,
    key: jax.Array,
    fn: BatchFn,
    lower: jax.Array,
    upper: jax.Array,
    config: NSGA2Config,
    generations: int,
    ref_point: np.ndarray | None,
    *,
    chunk: int,
    separate_fn: bool = False,
    after_chunk: Callable[[NSGA2State, int], tuple[NSGA2State, Any]] | None = None,
    callback: Callable[[Chunk], bool | None] | None = None,
    guard: Callable[[], contextlib.AbstractContextManager] = contextlib.nullcontext,
) -> NSGA2State:
    """The NSGA-II driver: ``generations`` more generations from ``state``, ``chunk`` at a time.

    Every chunk is one :func:`nsga2_run` (``separate_fn`` as there), then, if given,
    ``after_chunk(state, n)`` (n: the chunk's generations) may change the state (the hybrid's
    refinement of the first front) and return ``(state, extra)``; then ``callback(Chunk)``
    (progress, history, checkpoints) may return True to stop. Each chunk runs inside
    ``guard()`` (the command line defers Ctrl-C there, so that a chunk is committed whole).
    ``nsga2``, ``hybrid`` and the command line's run all run on it; chunking does not change
    the numbers. Returns the final state.
    """
    if not (isinstance(chunk, int) and chunk >= 1):
        raise ValueError(f"chunk must be an int >= 1, got {chunk!r}")
    done = 0
    while done < generations:
        with guard():
            n = min(chunk, generations - done)
            t0 = time.perf_counter()
            new, metrics = nsga2_run(
                state, key, fn, lower, upper, config, n, ref_point, separate_fn
            )
            history = finalize_history(metrics, ref_point)  # waits for the chunk
            before, extra = new, None
            if after_chunk is not None:
                new, extra = after_chunk(new, n)
            jax.block_until_ready(new)
            state, done = new, done + n
            c = Chunk(state, history, extra, before, time.perf_counter() - t0)
            stop = callback is not None and callback(c)
        if stop:
            break
    return state


def nsga2(
    fn: BatchFn,
    lower: jax.Array,
    upper: jax.Array,
    *,
    pop_size: int,
    generations: int,
    key: jax.Array,
    config: NSGA2Config = NSGA2Config(),
    ref_point: jax.Array | None = None,
    callback: Callable[[NSGA2State, dict[str, np.ndarray]], bool | None] | None = None,
    callback_every: int = 10,
    devices: shd.DevicesLike = None,
) -> NSGA2Result:
    """Run NSGA-II for ``generations`` generations.

    Args:
      fn: batch function ``X (N, d) -> (F (N, m), violation (N,))``, jit-able. Pass the same
        function object again to reuse the compiled program (a fresh lambda recompiles).
      lower, upper: (d,) finite box bounds with ``lower < upper``.
      pop_size: N >= 4. generations: G >= 0. key: PRNG key (split into init and run keys).
      config: :class:`NSGA2Config` (or ``SEED_PRESET.config``).
      ref_point: (m,) hypervolume reference point; None derives it from the initial population
        (see module doc).
      callback: called on the host as ``callback(state, history_chunk)`` after every
        ``callback_every`` generations; returning True stops the run early. Chunking does not
        change the results (see :func:`nsga2_run`).
      devices: None (one device), or the devices to spread the population over (a count, a
        list of devices, a Mesh: :mod:`naogait_jax.sharding`); ``pop_size`` must divide by
        their number. The numbers equal a one-device run's up to the rounding of ``fn`` on a
        different batch size; the final population comes back sharded.
    Returns:
      :class:`NSGA2Result`.
    Raises:
      ValueError: on bad input, before anything is compiled.
    """
    pop_size = _check_pop_size(pop_size)
    if isinstance(generations, bool) or not isinstance(generations, int) or generations < 0:
        raise ValueError(f"generations must be an int >= 0, got {generations!r}")
    check_config(config)
    d = _check_bounds(lower, upper)
    m = _check_fn(fn, pop_size, d, config, shd.n_shards(_sharding_for(devices, pop_size)))
    if ref_point is not None:
        ref_np = np.asarray(ref_point, np.float64)
        if ref_np.shape != (m,) or not np.all(np.isfinite(ref_np)):
            raise ValueError(f"ref_point must be a finite ({m},) vector, got {ref_np}")
    if callback is not None and (not isinstance(callback_every, int) or callback_every < 1):
        raise ValueError(f"callback_every must be an int >= 1, got {callback_every!r}")

    k_init, k_run = jax.random.split(key)
    state = nsga2_init(k_init, fn, lower, upper, pop_size, config, devices)
    if ref_point is None:
        F0, v0 = shd.to_host((state.F, state.violation))
        ref_np = default_ref_point(F0, v0)

    # Without a callback the whole run is one chunk, one compiled scan.
    chunk = max(generations, 1) if callback is None else callback_every
    pieces: list[dict[str, np.ndarray]] = []
    if generations == 0:  # an empty history of the right keys and shapes
        pieces.append(finalize_history(nsga2_run(state, k_run, fn, lower, upper, config, 0,
                                                 ref_np)[1], ref_np))  # fmt: skip

    def record(c: Chunk) -> bool | None:
        pieces.append(c.history)
        return callback is not None and callback(c.state, c.history)

    state = nsga2_loop(
        state, k_run, fn, lower, upper, config, generations, ref_np, chunk=chunk, callback=record
    )
    history = {k: np.concatenate([p[k] for p in pieces]) for k in pieces[0]}

    mask = (state.violation <= 0) & (state.rank == 0)
    X_np, F_np, mask_np = shd.to_host((state.X, state.F, mask))
    return NSGA2Result(
        X=state.X,
        F=state.F,
        violation=state.violation,
        rank=state.rank,
        crowding=state.crowding,
        pareto_mask=mask,
        pareto_X=X_np[mask_np],
        pareto_F=F_np[mask_np],
        history=history,
        state=state,
        ref_point=ref_np,
    )


__all__ = [
    "DEFAULT_PRESET",
    "PRESETS",
    "PYMOO_CONFIG",
    "SEED_PRESET",
    "BatchFn",
    "Chunk",
    "NSGA2Config",
    "NSGA2Result",
    "NSGA2State",
    "Preset",
    "finalize_history",
    "nsga2",
    "nsga2_init",
    "nsga2_loop",
    "nsga2_run",
    "nsga2_step",
]
