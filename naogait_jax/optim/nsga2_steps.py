"""One NSGA-II generation as init / ask / tell functions (the evosax shape), traceable and
without jit of their own: :mod:`naogait_jax.optim.nsga2` compiles and drives them.

- ``init``: a uniform random population, scored, ranked and crowded (``init_population``,
  ``evaluate_rows``, ``init_sort``);
- ``ask``: the generation's children: crowded binary tournament, SBX crossover, polynomial
  mutation;
- ``tell``: (mu + lambda) survival of the population and its scored children, and the
  generation's metrics;
- ``step``: ask, evaluate, tell.

Every generation's randomness is ``fold_in(key, state.generation)``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from naogait_jax import sharding as shd
from naogait_jax.optim import nsga2_ops as ops
from naogait_jax.optim.hypervolume import hypervolume_jax
from naogait_jax.optim.types import BatchFn, NSGA2Config, NSGA2State

HV_JAX_MAX_POP_3D = 1024  # (N, N) temporaries of the 3-D JAX hypervolume: 4 MB at 1024


def float_dtype():
    return jnp.result_type(float)  # float32, or float64 under jax_enable_x64


def hv_mode(config: NSGA2Config, m: int, pop_size: int, have_ref: bool) -> str:
    if not have_ref or config.hv_backend == "none":
        return "none"
    if config.hv_backend == "jax":
        if m not in (2, 3):
            raise ValueError(f"hv_backend='jax' needs 2 or 3 objectives, got {m}")
        return "jax"
    if config.hv_backend == "host":
        return "host"
    return "jax" if m == 2 or (m == 3 and pop_size <= HV_JAX_MAX_POP_3D) else "host"


def evaluate_rows(fn: BatchFn, X: jax.Array, sharding=None) -> tuple[jax.Array, jax.Array]:
    # Barriers around fn keep XLA from fusing it with the variation before or the sort after:
    # fused, fn's reductions would be vectorised differently in each program, and a sharded
    # run would not round as a one-device run does.
    X = jax.lax.optimization_barrier(X)
    if sharding is None:
        F, v = fn(X)
    else:
        # Each device scores its own rows; a batch that does not divide is padded with copies
        # of its first row, which are cut off again here and never reach selection.
        Xp, n = shd.pad_rows(X, shd.n_shards(sharding))
        F, v = shd.map_rows(fn, sharding)(shd.constrain(Xp, sharding))
        F, v = F[:n], v[:n]
    F = jnp.asarray(F).astype(X.dtype)
    v = jnp.asarray(v).astype(X.dtype)
    F, v = jax.lax.optimization_barrier((F, v))
    return F, ops.sanitize_violation(F, v)


def init_population(key, lower, upper, pop_size, rows=None):
    """(rows or pop_size, d) uniform samples; rows > pop_size pads with copies of the first."""
    dt = float_dtype()
    lower, upper = jnp.asarray(lower, dt), jnp.asarray(upper, dt)
    X = jax.random.uniform(key, (pop_size, lower.shape[0]), dt, lower, upper)
    return X if rows is None else pad_to(X, rows)


def pad_to(X, rows: int):
    if rows == X.shape[0]:
        return X
    return jnp.concatenate([X, jnp.broadcast_to(X[:1], (rows - X.shape[0], X.shape[1]))])


def init_sort(X, F, v, pop_size, sort_unroll, sort_rows_per_pass, sharding=None):
    X, F, v = X[:pop_size], F[:pop_size], v[:pop_size]
    X, F, v = shd.replicate((X, F, v), sharding)  # sorted on every device, as in a step
    rank = ops.non_dominated_rank(F, v, unroll=sort_unroll, rows_per_pass=sort_rows_per_pass)
    crowd = ops.crowding_distance(F, rank)
    state = NSGA2State(X, F, v, rank, crowd, jnp.int32(0), jnp.int32(pop_size))
    return shd.constrain(state, sharding)


def init(key, fn, lower, upper, pop_size, sort_unroll, sort_rows_per_pass, sharding=None):
    X = init_population(key, lower, upper, pop_size)
    F, v = evaluate_rows(fn, X, sharding)
    return init_sort(X, F, v, pop_size, sort_unroll, sort_rows_per_pass, sharding)


def ask(key, state, lower, upper, config, rows=None):
    """The generation's lam children (rows or lam, d); rows > lam pads with copies of the first
    (scored, then cut off before survival)."""
    N, d = state.X.shape
    dt = state.X.dtype
    lower, upper = jnp.asarray(lower, dt), jnp.asarray(upper, dt)
    lam = config.n_offspring(N)
    n_pairs = -(-lam // 2)
    k_sel, k_cx, k_mut = jax.random.split(jax.random.fold_in(key, state.generation), 3)

    # Variation: tournament winners paired in order, two children per pair, surplus child cut.
    parents = ops.binary_tournament(k_sel, state.rank, state.crowding, 2 * n_pairs)
    P = state.X[parents].reshape(n_pairs, 2, d)
    C1, C2 = ops.sbx_crossover(
        k_cx,
        P[:, 0],
        P[:, 1],
        lower,
        upper,
        eta=config.eta_crossover,
        prob=config.crossover_prob,
        prob_var=config.crossover_prob_var,
        prob_bin=config.crossover_prob_bin,
    )
    children = jnp.stack([C1, C2], axis=1).reshape(2 * n_pairs, d)[:lam]
    pm = 1.0 / d if config.mutation_prob is None else config.mutation_prob
    children = ops.polynomial_mutation(
        k_mut, children, lower, upper, eta=config.eta_mutation, prob_var=pm
    )
    return children if rows is None else pad_to(children, rows)


def tell(state, children, Fc, vc, config, ref_point, sharding=None):
    """(mu + lambda) survival of the population and its scored children (the first lam rows of
    children, Fc, vc count), and the generation's metrics."""
    N = state.X.shape[0]
    m = state.F.shape[1]
    dt = state.X.dtype
    lam = config.n_offspring(N)
    X = jnp.concatenate([state.X, children[:lam]])
    F = jnp.concatenate([state.F, Fc[:lam]])
    v = jnp.concatenate([state.violation, vc[:lam]])
    # Sharded: the sort compares every row with every other, so every device takes all N + lam
    # rows ((N + lam)(d + m + 1) numbers, one all-gather) and sorts them itself; left to
    # partition the sort, XLA moves (N + lam)^2-sized blocks between devices instead.
    X, F, v = shd.replicate((X, F, v), sharding)
    rank = ops.non_dominated_rank(
        F, v, n_stop=N, unroll=config.sort_unroll, rows_per_pass=config.sort_rows_per_pass
    )
    crowd = ops.crowding_distance(F, rank)
    keep = ops.survival_order(rank, crowd)[:N]
    new = NSGA2State(
        X[keep],
        F[keep],
        v[keep],
        rank[keep],
        crowd[keep],
        state.generation + 1,
        state.n_evals + lam,
    )

    feasible = new.violation <= 0
    metrics = {
        "feasible_fraction": jnp.mean(feasible.astype(dt)),
        "best": jnp.min(jnp.where(feasible[:, None], new.F, jnp.inf), axis=0),
        "min_violation": jnp.min(new.violation),
        "n_evals": new.n_evals,
    }
    mode = hv_mode(config, m, N, ref_point is not None)
    if mode == "jax":
        metrics["hypervolume"] = hypervolume_jax(new.F, jnp.asarray(ref_point, dt), feasible)
    elif mode == "host":
        metrics["front_F"] = new.F
        metrics["front_mask"] = feasible & (new.rank == 0)
    # Sharded: the population stays spread over the devices for the next generation, and the
    # small metrics are gathered everywhere (any host can read them).
    return shd.constrain(new, sharding), shd.replicate(metrics, sharding)


def step(key, state, fn, lower, upper, config, ref_point, sharding=None):
    children = ask(key, state, lower, upper, config)
    Fc, vc = evaluate_rows(fn, children, sharding)
    return tell(state, children, Fc, vc, config, ref_point, sharding)
