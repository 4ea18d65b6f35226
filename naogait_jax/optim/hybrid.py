"""Hybrid NSGA-II + gradient refinement (problem-agnostic).

Every ``grad_every`` NSGA-II generations the current first front (its ``n_refine`` best-crowded
members) is polished by ``grad_steps`` steps of :func:`naogait_jax.optim.refine.refine`, written
back into the population in place of the originals, and the population is re-ranked (constrained
non-dominated sort and crowding distance, as NSGA-II's survival does). It runs on NSGA-II's
driver, :func:`~naogait_jax.optim.nsga2.nsga2_loop`: chunks of ``grad_every`` generations, each
followed by the refinement (:data:`refine_front_jit`, one compiled program); generations left over
(``generations % grad_every``) run at the end without refinement.

The GA generations use exactly NSGA-II's keys (``fold_in(run_key, generation)``), so with
``grad_steps=0`` the result equals :func:`naogait_jax.optim.nsga2.nsga2` with the same key bitwise.

Evaluation counting (``history`` / ``refine_history``): ``n_evals_fn`` counts forward
evaluations of one point (the GA's children, the initial population, and the two set
evaluations each refinement makes: its start and its final iterate); ``n_evals_grad`` counts
``value_and_grad`` calls of ``fn_one`` (one per refined member per step); ``n_evals`` adds the two,
i.e. **a gradient counts as one evaluation**. Reverse mode costs a multiple of a forward pass
(on the gait problem: BENCHMARKS.md, 'Optimisers on the gait problem', measured with
``benchmarks/bench_optimisers.py``), so weight ``n_evals_grad`` accordingly for a cost-fair
comparison. Only first-front members are counted: rows padded in to keep shapes static (when
the front is smaller than ``n_refine``) are refined but discarded and not counted.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from naogait_jax import xla_options
from naogait_jax.optim import nsga2_ops as ops
from naogait_jax.optim.hypervolume import default_ref_point, hypervolume_host
from naogait_jax.optim.nsga2 import (
    Chunk,
    NSGA2Config,
    NSGA2State,
    finalize_history,
    nsga2_init,
    nsga2_loop,
    nsga2_run,
)
from naogait_jax.optim.refine import refine
from naogait_jax.optim.types import BatchFn

OneFn = Callable[[jax.Array], tuple[jax.Array, jax.Array]]


class HybridResult(NamedTuple):
    """Outcome of :func:`hybrid` (fields as :class:`naogait_jax.optim.nsga2.NSGA2Result`, plus
    ``refine_history``).

    Attributes:
      X, F, violation, rank, crowding: final population (N, d), (N, m), (N,), (N,), (N,).
      pareto_mask: (N,) bool, feasible rank-0 rows. pareto_X, pareto_F: numpy, compacted.
      history: numpy, one entry per GA generation 1..G: NSGA-II's ``hypervolume``,
        ``feasible_fraction``, ``best (G, m)``, plus ``n_evals_fn``, ``n_evals_grad``,
        ``n_evals`` (cumulative, refinements before that generation included; see module doc).
        ``n_evals_ga`` is NSGA-II's own counter (GA rows only).
      refine_history: numpy, one entry per refinement: ``generation`` (GA generations done
        before it), ``n_refined`` (front members refined), ``hypervolume_before``,
        ``hypervolume_after`` (NaN where the JAX hypervolume does not apply), ``mean_improvement``
        (mean drop of the Tchebycheff value over refined members), ``n_evals_fn``,
        ``n_evals_grad``, ``n_evals`` (cumulative, after the refinement).
      state: final :class:`naogait_jax.optim.nsga2.NSGA2State` (its ``n_evals`` counts GA rows
        only).
      ref_point: (m,) numpy hypervolume reference point.
    """

    X: jax.Array
    F: jax.Array
    violation: jax.Array
    rank: jax.Array
    crowding: jax.Array
    pareto_mask: jax.Array
    pareto_X: np.ndarray
    pareto_F: np.ndarray
    history: dict[str, np.ndarray]
    refine_history: dict[str, np.ndarray]
    state: NSGA2State
    ref_point: np.ndarray


@functools.lru_cache(maxsize=64)
def one_from_batch(fn_batch: BatchFn) -> OneFn:
    """``fn_one(x (d,)) -> (F (m,), violation ())`` from a batch function (cached per function, so
    the jit cache keyed on it is reused)."""

    def fn_one(x):
        F, v = fn_batch(x[None])
        return F[0], v[0]

    return fn_one


def refine_front(
    state: NSGA2State,
    fn_one: OneFn,
    lower,
    upper,
    learning_rate,
    penalty,
    *,
    config: NSGA2Config,
    grad_steps: int,
    n_refine: int,
    optimizer=None,
    eps: float = 1.0,
    temperature: float = 0.0,
) -> tuple[NSGA2State, dict[str, jax.Array]]:
    """Refine the ``n_refine`` best-crowded first-front rows of an NSGA-II state and re-rank.

    The refined rows (:func:`naogait_jax.optim.refine.refine`, ``grad_steps`` steps) are written
    back in place of the originals; rows padded in to keep shapes static (a front smaller than
    ``n_refine``) are refined but dropped. Traceable (no jit of its own; shapes are static).

    Returns:
      ``(state, metrics)``; metrics: ``n_refined ()`` (front members refined),
      ``mean_improvement ()`` (mean drop of their Tchebycheff value), ``fn_evals ()`` and
      ``grad_evals ()`` (evaluations spent, counted as in the module doc).
    """
    dt = state.X.dtype
    order = ops.survival_order(state.rank, state.crowding)[:n_refine]
    in_front = state.rank[order] == 0
    res = refine(
        fn_one,
        state.X[order],
        lower=lower,
        upper=upper,
        steps=grad_steps,
        learning_rate=learning_rate,
        optimizer=optimizer,
        penalty=penalty,
        eps=eps,
        temperature=temperature,
    )
    # Write back front members only; padded rows (front smaller than n_refine) are dropped.
    X_new = jnp.where(in_front[:, None], res.X.astype(dt), state.X[order])
    F_new = jnp.where(in_front[:, None], res.F.astype(dt), state.F[order])
    v_new = jnp.where(in_front, res.violation.astype(dt), state.violation[order])
    X = state.X.at[order].set(X_new)
    F = state.F.at[order].set(F_new)
    v = ops.sanitize_violation(F, state.violation.at[order].set(v_new))
    rank = ops.non_dominated_rank(
        F, v, unroll=config.sort_unroll, rows_per_pass=config.sort_rows_per_pass
    )
    crowd = ops.crowding_distance(F, rank)
    new = state._replace(X=X, F=F, violation=v, rank=rank, crowding=crowd)

    n_front = jnp.sum(in_front, dtype=jnp.int32)
    gain = jnp.where(in_front, res.scalarisation_init - res.scalarisation, 0.0)
    gain = jnp.where(jnp.isfinite(gain), gain, 0.0)
    metrics = {
        "n_refined": n_front,
        "mean_improvement": jnp.sum(gain) / jnp.maximum(n_front, 1),
        "fn_evals": 2 * n_front,
        "grad_evals": grad_steps * n_front,
    }
    return new, metrics


refine_front_jit = xla_options.jit(
    refine_front,
    static_argnames=(
        "fn_one", "config", "grad_steps", "n_refine", "optimizer", "eps", "temperature"
    ),
)  # fmt: skip
"""`refine_front` compiled (the learning rate and penalty traced): the hybrid's refinement and
the command line's (`--algo hybrid`, `nsga2+refine`)."""


def hybrid(
    fn_batch: BatchFn,
    fn_one: OneFn | None,
    lower: jax.Array,
    upper: jax.Array,
    *,
    pop_size: int,
    generations: int,
    key: jax.Array,
    grad_every: int = 10,
    grad_steps: int = 5,
    n_refine: int | None = None,
    nsga2_config: NSGA2Config | None = None,
    learning_rate: float = 1e-2,
    optimizer: optax.GradientTransformation | None = None,
    penalty: float = 10.0,
    eps: float = 1.0,
    temperature: float = 0.0,
    ref_point: jax.Array | None = None,
) -> HybridResult:
    """NSGA-II with periodic gradient refinement of the first front.

    Args:
      fn_batch: ``X (N, d) -> (F (N, m), violation (N,))`` for the GA; hashable, jit-able.
      fn_one: ``x (d,) -> (F (m,), violation ())``, differentiable, the same problem for the
        refinement; None derives it from ``fn_batch`` (which must then be differentiable).
      lower, upper: (d,) finite box bounds, ``lower < upper``.
      pop_size: N >= 4. generations: GA generations G >= 0. key: PRNG key (split into init and
        run keys exactly as :func:`naogait_jax.optim.nsga2.nsga2`).
      grad_every: GA generations between refinements (>= 1).
      grad_steps: gradient steps per refinement (0: plain NSGA-II).
      n_refine: refine at most this many first-front members, the best-crowded first (extremes
        always included); None: the whole first front (up to N).
      nsga2_config: :class:`naogait_jax.optim.nsga2.NSGA2Config`; None: its defaults.
      learning_rate, optimizer, penalty, eps, temperature: passed to
        :func:`naogait_jax.optim.refine.refine` (a fresh optimiser state at every refinement).
      ref_point: (m,) hypervolume reference point; None: from the initial population, as NSGA-II.

    Returns:
      :class:`HybridResult`.
    """
    if not (isinstance(grad_every, int) and grad_every >= 1):
        raise ValueError(f"grad_every must be an int >= 1, got {grad_every!r}")
    if not (isinstance(grad_steps, int) and grad_steps >= 0):
        raise ValueError(f"grad_steps must be an int >= 0, got {grad_steps!r}")
    if not (isinstance(generations, int) and generations >= 0):
        raise ValueError(f"generations must be an int >= 0, got {generations!r}")
    n_refine = pop_size if n_refine is None else int(n_refine)
    if not 1 <= n_refine <= pop_size:
        raise ValueError(f"n_refine must be in [1, pop_size], got {n_refine}")
    if fn_one is None:
        fn_one = one_from_batch(fn_batch)
    if nsga2_config is None:
        nsga2_config = NSGA2Config()

    k_init, k_run = jax.random.split(key)
    state = nsga2_init(k_init, fn_batch, lower, upper, pop_size, nsga2_config)
    dt = state.X.dtype
    m = state.F.shape[1]
    if ref_point is None:
        ref_np = default_ref_point(np.asarray(state.F), np.asarray(state.violation))
    else:
        ref_np = np.asarray(ref_point, np.float64)
        if ref_np.shape != (m,) or not np.all(np.isfinite(ref_np)):
            raise ValueError(f"ref_point must be a finite ({m},) vector, got {ref_np}")
    lo, up = jnp.asarray(lower, dt), jnp.asarray(upper, dt)
    lr, pen = jnp.asarray(learning_rate, dt), jnp.asarray(penalty, dt)
    hv = lambda s: hypervolume_host(np.asarray(s.F), ref_np, violation=np.asarray(s.violation))

    def refine_chunk(s: NSGA2State, n: int):
        if n < grad_every:  # the generations left over run without refinement
            return s, None
        if grad_steps == 0:  # plain NSGA-II (bitwise): nothing is re-evaluated or re-ranked
            zero = {"n_refined": 0, "mean_improvement": 0.0, "fn_evals": 0, "grad_evals": 0}
            return s, zero
        return refine_front_jit(
            s, fn_one, lo, up, lr, pen, config=nsga2_config, grad_steps=grad_steps,
            n_refine=n_refine, optimizer=optimizer, eps=float(eps),
            temperature=float(temperature),
        )  # fmt: skip

    pieces, rm = [], []

    def record(c: Chunk) -> None:
        pieces.append(c.history)
        if c.extra is not None:
            row = {k: np.asarray(v) for k, v in c.extra.items()}
            row.update(generation=int(c.state.generation), hypervolume_before=hv(c.before),
                       hypervolume_after=hv(c.state))  # fmt: skip
            rm.append(row)

    if generations == 0:
        pieces.append(finalize_history(nsga2_run(state, k_run, fn_batch, lo, up, nsga2_config,
                                                 0, ref_np)[1], ref_np))  # fmt: skip
    state = nsga2_loop(state, k_run, fn_batch, lo, up, nsga2_config, generations, ref_np,
                       chunk=grad_every, after_chunk=refine_chunk, callback=record)  # fmt: skip
    history = {k: np.concatenate([p[k] for p in pieces]) for k in pieces[0]}
    history["n_evals_ga"] = history.pop("n_evals")
    n_outer = len(rm)
    rm_col = lambda k, dtype: np.asarray([r[k] for r in rm], dtype)

    # Cumulative refinement counts, attributed to the GA generations after each refinement.
    rf = np.cumsum(rm_col("fn_evals", np.int64))
    rg = np.cumsum(rm_col("grad_evals", np.int64))
    block = np.arange(generations) // grad_every  # refinements done before generation g: block
    before_fn = np.concatenate([[0], rf])[np.minimum(block, n_outer)]
    before_grad = np.concatenate([[0], rg])[np.minimum(block, n_outer)]
    history["n_evals_fn"] = history["n_evals_ga"].astype(np.int64) + before_fn
    history["n_evals_grad"] = before_grad
    history["n_evals"] = history["n_evals_fn"] + history["n_evals_grad"]

    ga_at_refine = pop_size + nsga2_config.n_offspring(pop_size) * grad_every * (
        np.arange(n_outer) + 1
    )
    refine_history = {
        "generation": rm_col("generation", np.int32),
        "n_refined": rm_col("n_refined", np.int32),
        "hypervolume_before": rm_col("hypervolume_before", np.float64),
        "hypervolume_after": rm_col("hypervolume_after", np.float64),
        "mean_improvement": rm_col("mean_improvement", np.float64),
        "n_evals_fn": ga_at_refine + rf,
        "n_evals_grad": rg,
    }
    refine_history["n_evals"] = refine_history["n_evals_fn"] + refine_history["n_evals_grad"]

    mask = (state.violation <= 0) & (state.rank == 0)
    mask_np = np.asarray(mask)
    return HybridResult(
        X=state.X,
        F=state.F,
        violation=state.violation,
        rank=state.rank,
        crowding=state.crowding,
        pareto_mask=mask,
        pareto_X=np.asarray(state.X)[mask_np],
        pareto_F=np.asarray(state.F)[mask_np],
        history=history,
        refine_history=refine_history,
        state=state,
        ref_point=ref_np,
    )
