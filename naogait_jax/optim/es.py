"""Single-objective evolution-strategy baselines from evosax (problem-agnostic).

A multi-objective ``fn_batch: (N, d) -> (F (N, m), violation (N,))`` is reduced to one fitness,

    s(x)       = sum_i w_i * (F_i(x) - ideal_i) / (nadir_i - ideal_i)       # weighted sum, ~[0, 1]
    fitness(x) = s(x) + penalty * (v + v**2) + bound_penalty * |x01 - clip(x01)|^2

and minimised by one of evosax 0.3's algorithms (:data:`ES_ALGORITHMS`). The search runs in
normalised variables ``x01 = (x - lower) / (upper - lower)``; a sample outside ``[0, 1]^d`` is
evaluated at its projection and charged the squared distance to the box, so the strategy is told
the point it asked for (keeping CMA-ES's path statistics consistent) while only in-bounds points
are ever evaluated. The best point is kept by Deb's rules (feasible beats infeasible; two feasible:
smaller ``s``; two infeasible: smaller violation), independently of the penalty weight.

Ideal and nadir default to the min/max of ``F`` over the feasible members of an initial uniform
sample of ``pop_size`` points (all members if none is feasible); the same sample seeds the
population-based algorithms and its best point is the initial mean of the distribution-based ones.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import optax

from naogait_jax import xla_options
from naogait_jax.optim.refine import better, normalisation_bounds, penalty_term

FnBatch = Callable[[jax.Array], tuple[jax.Array, jax.Array]]

#: Names accepted by :func:`run_es`.
ES_ALGORITHMS: tuple[str, ...] = (
    "cma_es",
    "sep_cma_es",
    "snes",
    "open_es",
    "simple_ga",
    "differential_evolution",
    "pso",
)

_POPULATION_BASED = ("simple_ga", "differential_evolution", "pso")


class ESHistory(NamedTuple):
    """Per-generation record of :func:`run_es`; every field is ``(generations,)``.

    ``best_*`` describe the best-so-far point (Deb's rules); ``mean_fitness`` is the mean finite
    penalised fitness of the generation's samples; ``feasible_fraction`` is that generation's;
    ``n_evals`` is the cumulative number of ``fn`` evaluations, the initial sample included.
    """

    best_fitness: jax.Array
    best_scalarisation: jax.Array
    best_violation: jax.Array
    mean_fitness: jax.Array
    feasible_fraction: jax.Array
    n_evals: jax.Array


class ESResult(NamedTuple):
    """Outcome of :func:`run_es`.

    Attributes:
      best_x: (d,) best point, original units, within ``[lower, upper]``.
      best_F: (m,) its objectives.
      best_violation: () its violation (>= 0).
      best_scalarisation: () its weighted sum ``s``.
      history: :class:`ESHistory`.
      weights, ideal, nadir: (m,) the scalarisation used.
    """

    best_x: jax.Array
    best_F: jax.Array
    best_violation: jax.Array
    best_scalarisation: jax.Array
    history: ESHistory
    weights: jax.Array
    ideal: jax.Array
    nadir: jax.Array


def _make_strategy(algorithm: str, pop_size: int, d: int, std_init: float, generations: int):
    """Build an evosax strategy and its params for the search in ``[0, 1]^d``."""
    # Imported here: evosax computes with JAX at import time, which would start the backend
    # before a multi-host run's jax.distributed.initialize.
    from evosax import algorithms as ea

    solution = jnp.zeros((d,))
    # Mutation / perturbation scales without their own adaptation decay geometrically from
    # std_init to std_init / 100 over the run, so the baselines can converge to a point.
    decay = optax.exponential_decay(std_init, max(generations, 1), 0.01)
    if algorithm == "cma_es":
        es = ea.CMA_ES(pop_size, solution)
        params = es.default_params.replace(std_init=jnp.asarray(std_init))
    elif algorithm == "sep_cma_es":
        es = ea.Sep_CMA_ES(pop_size, solution)
        params = es.default_params.replace(std_init=jnp.asarray(std_init))
    elif algorithm == "snes":
        es = ea.SNES(pop_size, solution)
        params = es.default_params.replace(std_init=jnp.asarray(std_init))
    elif algorithm == "open_es":
        es = ea.Open_ES(pop_size, solution, optimizer=optax.adam(0.05), std_schedule=decay)
        params = es.default_params
    elif algorithm == "simple_ga":
        es = ea.SimpleGA(pop_size, solution, std_schedule=decay)
        # Uniform crossover between elites, as a GA (evosax's default 0 is mutation-only).
        params = es.default_params.replace(crossover_rate=0.5)
    elif algorithm == "differential_evolution":
        es = ea.DifferentialEvolution(pop_size, solution)
        params = es.default_params
    elif algorithm == "pso":
        es = ea.PSO(pop_size, solution)
        params = es.default_params
    else:  # pragma: no cover - guarded by run_es
        raise ValueError(algorithm)
    return es, params


class _Best(NamedTuple):
    x01: jax.Array  # (d,)
    F: jax.Array  # (m,)
    v: jax.Array  # ()
    s: jax.Array  # ()
    fit: jax.Array  # ()


@xla_options.jit(
    static_argnames=("fn_batch", "algorithm", "pop_size", "generations", "std_init"),
)
def _run_es(
    fn_batch: FnBatch,
    lower: jax.Array,
    upper: jax.Array,
    key: jax.Array,
    weights: jax.Array | None,
    ideal: jax.Array | None,
    nadir: jax.Array | None,
    penalty: jax.Array,
    bound_penalty: jax.Array,
    *,
    algorithm: str,
    pop_size: int,
    generations: int,
    std_init: float,
) -> ESResult:
    d = lower.shape[-1]
    width = upper - lower
    es, params = _make_strategy(algorithm, pop_size, d, std_init, generations)

    def evaluate(x01_raw):
        x01 = jnp.clip(x01_raw, 0.0, 1.0)
        F, v = fn_batch(lower + x01 * width)
        return x01, F, v

    key_sample, key_init, key_run = jax.random.split(key, 3)
    x0 = jax.random.uniform(key_sample, (pop_size, d), lower.dtype)
    _, F0, v0 = evaluate(x0)
    auto_ideal, auto_nadir = normalisation_bounds(F0, v0)
    ideal = auto_ideal if ideal is None else ideal
    nadir = auto_nadir if nadir is None else nadir
    span = nadir - ideal
    scale = jnp.where(span > 1e-12, span, 1.0)
    m = F0.shape[-1]
    w = jnp.full((m,), 1.0 / m, F0.dtype) if weights is None else weights / jnp.sum(weights)

    def fitness_of(x01_raw, x01, F, v):
        s = jnp.sum(w * (F - ideal) / scale, axis=-1)
        out = jnp.sum((x01_raw - x01) ** 2, axis=-1)
        fit = s + penalty_term(v, penalty) + bound_penalty * out
        # Failed evaluations rank last (evosax treats NaN as failed only in some places).
        return s, jnp.where(jnp.isfinite(fit) & jnp.isfinite(v), fit, jnp.inf)

    s0, fit0 = fitness_of(x0, x0, F0, v0)

    def update_best(best: _Best, x01, F, v, s, fit) -> _Best:
        # Best of the batch by Deb's rules, then against the archive.
        v_rank = jnp.where(jnp.isfinite(fit), v, jnp.inf)
        feas = v_rank <= 0.0
        key_rank = jnp.where(jnp.any(feas), jnp.where(feas, s, jnp.inf), v_rank)
        i = jnp.argmin(key_rank)
        ok = better(s[i], v_rank[i], best.s, best.v) & jnp.isfinite(fit[i])
        pick = lambda new, old: jnp.where(ok, new, old)
        return _Best(
            x01=pick(x01[i], best.x01),
            F=pick(F[i], best.F),
            v=pick(v[i], best.v),
            s=pick(s[i], best.s),
            fit=pick(fit[i], best.fit),
        )

    inf = jnp.asarray(jnp.inf, F0.dtype)
    best = _Best(x01=x0[0], F=F0[0], v=inf, s=inf, fit=inf)
    best = update_best(best, x0, F0, v0, s0, fit0)

    if algorithm in _POPULATION_BASED:
        state = es.init(key_init, x0, fit0, params)
    else:
        state = es.init(key_init, best.x01, params)

    def generation(carry, key_gen):
        state, best, n_evals = carry
        key_ask, key_tell = jax.random.split(key_gen)
        x_raw, state = es.ask(key_ask, state, params)
        x01, F, v = evaluate(x_raw)
        s, fit = fitness_of(x_raw, x01, F, v)
        state, _ = es.tell(key_tell, x_raw, fit, state, params)
        best = update_best(best, x01, F, v, s, fit)
        n_evals = n_evals + pop_size
        finite = jnp.isfinite(fit)
        metrics = ESHistory(
            best_fitness=best.fit,
            best_scalarisation=best.s,
            best_violation=best.v,
            mean_fitness=jnp.sum(jnp.where(finite, fit, 0.0)) / jnp.maximum(jnp.sum(finite), 1),
            feasible_fraction=jnp.mean((finite & (v <= 0.0)).astype(F.dtype)),
            n_evals=n_evals,
        )
        return (state, best, n_evals), metrics

    keys = jax.random.split(key_run, generations)
    init = (state, best, jnp.asarray(pop_size, jnp.int32))
    (_, best, _), history = jax.lax.scan(generation, init, keys)
    return ESResult(
        best_x=lower + best.x01 * width,
        best_F=best.F,
        best_violation=best.v,
        best_scalarisation=best.s,
        history=history,
        weights=w,
        ideal=ideal,
        nadir=nadir,
    )


def run_es(
    fn_batch: FnBatch,
    lower: jax.Array,
    upper: jax.Array,
    *,
    algorithm: str = "cma_es",
    pop_size: int,
    generations: int,
    key: jax.Array,
    weights: jax.Array | None = None,
    ideal: jax.Array | None = None,
    nadir: jax.Array | None = None,
    penalty: float = 100.0,
    bound_penalty: float = 1.0,
    std_init: float = 0.2,
) -> ESResult:
    """Minimise a weighted sum of normalised objectives with an evosax strategy.

    Args:
      fn_batch: ``(N, d) -> (F (N, m), violation (N,))``, F minimised, violation >= 0; hashable
        (a static jit argument).
      lower, upper: (d,) box bounds in the units of ``fn_batch``'s input.
      algorithm: one of :data:`ES_ALGORITHMS`.
      pop_size: samples per generation (``open_es`` needs it even, ``differential_evolution``
        at least 4).
      generations: number of ask/tell generations; ``fn`` is called ``pop_size * (generations +
        1)`` times in all (the initial sample included).
      key: PRNG key; the run is a pure function of it.
      weights: (m,) weights of the sum (normalised to sum 1); default equal.
      ideal, nadir: (m,) objective normalisation; default from the initial sample.
      penalty: weight of ``penalty * (v + v**2)`` in the fitness.
      bound_penalty: weight of the squared distance of a sample outside ``[0, 1]^d`` to the box.
      std_init: initial search scale in normalised units (fraction of each bound's width).

    Returns:
      :class:`ESResult`.

    Raises:
      ValueError: for an unknown ``algorithm``.
    """
    if algorithm not in ES_ALGORITHMS:
        raise ValueError(f"unknown algorithm {algorithm!r}; valid: {', '.join(ES_ALGORITHMS)}")
    dtype = jnp.result_type(float)
    lower = jnp.asarray(lower, dtype)
    upper = jnp.asarray(upper, dtype)
    return _run_es(
        fn_batch,
        lower,
        upper,
        key,
        None if weights is None else jnp.asarray(weights, dtype),
        None if ideal is None else jnp.asarray(ideal, dtype),
        None if nadir is None else jnp.asarray(nadir, dtype),
        jnp.asarray(penalty, dtype),
        jnp.asarray(bound_penalty, dtype),
        algorithm=algorithm,
        pop_size=int(pop_size),
        generations=int(generations),
        std_init=float(std_init),
    )
