"""Gradient refinement of a Pareto set with optax (problem-agnostic).

Every solution of a given set is polished by its own optax optimiser on a scalarisation that keeps
the solution's place on the front, with the whole set moved at once under ``jax.vmap`` and the step
loop inside ``jax.lax.scan``. The refiner knows nothing of gaits: it takes any differentiable

    fn_one: (d,) -> (F (m,), violation ())       # one point, F minimised, violation >= 0

Scalarisation (per solution ``j``, objectives normalised by the set's ideal/nadir):

    f~_i   = (F_i - ideal_i) / (nadir_i - ideal_i)                  # [0, 1] over the input set
    a_i    = w_ji * (f~_i + eps)                                      # distance to utopia ideal-eps
    g_j(x) = smax_i a_i + rho * sum_i a_i                             # augmented Tchebycheff

with the default weights ``w_ji ∝ 1 / (f~_ji(x0) + eps)`` (normalised to sum to one), so that all
``a_i`` are equal at the starting point: the solution sits on the ray from the utopian point
``ideal - eps`` through itself, and minimising ``g_j`` moves it along that ray towards the front,
not sideways to a neighbour's place. The ``rho`` term makes ``g`` strictly monotone (no weakly
dominated optima). ``smax`` is the exact max for ``temperature=0`` (default) or the smooth
``tau * logsumexp(a / tau)`` for ``temperature=tau > 0``.

The weights fix each solution's search direction in normalised objective space, ``-(f~ + eps)``:
a small ``eps`` aims every solution at the set's own utopian point (exact place-keeping for a set
already close to the front, but a set far from the front is drawn together towards its middle);
a large ``eps`` tends to the diagonal (equal improvement in every normalised objective). The
default ``eps = 1`` (utopian point one set-range below the ideal) kept the spread of a ZDT1 set
best and gave the highest hypervolume of 0.01, 0.1, 0.3 and 1 in our check (16 points spread
above ZDT1's front, d = 10, 100 Adam steps). Whatever ``eps``, a refined solution only moves to
a point whose own Tchebycheff value is lower.

Constraints: the optimiser minimises ``g + penalty * (v + v**2)`` (linear term: a gradient right at
the boundary; quadratic term: a strong pull from far outside). Independently of the penalty, a
best-so-far archive per solution accepts a point only if it is better under Deb's rules (feasible
beats infeasible; two feasible: smaller ``g``; two infeasible: smaller violation), so refinement
never makes a feasible solution infeasible nor increases its scalarisation.

Bounds: the optimiser works in ``x01 = (x - lower) / (upper - lower)`` (one learning rate fits all
dimensions) and projects onto ``[0, 1]^d`` after every update.

NaN-safety: a solution whose loss or gradient is non-finite skips that step (iterate and optimiser
state unchanged); a point where the gradient is undefined (``sqrt`` at 0, say) therefore stays
where it is. Non-finite objectives never enter the archive.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import optax

from naogait_jax import sharding as shd
from naogait_jax import xla_options

FnOne = Callable[[jax.Array], tuple[jax.Array, jax.Array]]


class RefineHistory(NamedTuple):
    """Per-step record of a refinement; every field is ``(steps,)``.

    ``mean_scalarisation`` and ``feasible_fraction`` describe the best-so-far archive after the
    step's evaluation (monotone: never increasing / never decreasing for feasible members);
    ``mean_loss`` is the mean penalised loss at the optimiser's current iterates (finite ones).
    """

    mean_scalarisation: jax.Array
    feasible_fraction: jax.Array
    mean_loss: jax.Array


class RefineResult(NamedTuple):
    """Outcome of :func:`refine`.

    Attributes:
      X: (n, d) refined decision vectors, original units, within ``[lower, upper]``.
      F: (n, m) their objectives.
      violation: (n,) their constraint violation (>= 0; 0 = feasible).
      history: :class:`RefineHistory`.
      scalarisation: (n,) final ``g`` of each solution (its own weights).
      scalarisation_init: (n,) ``g`` of the input solutions.
      weights: (n, m) the Tchebycheff weights used.
      n_fn_evals: () forward-only calls of ``fn_one`` (the initial and final set evaluations).
      n_grad_evals: () ``value_and_grad`` calls of ``fn_one`` (``n`` per step).
    """

    X: jax.Array
    F: jax.Array
    violation: jax.Array
    history: RefineHistory
    scalarisation: jax.Array
    scalarisation_init: jax.Array
    weights: jax.Array
    n_fn_evals: jax.Array
    n_grad_evals: jax.Array


def normalisation_bounds(F: jax.Array, violation: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Ideal and nadir of a set: (m,) min and max of ``F`` over feasible members (all if none).

    Non-finite rows are ignored. ``F: (n, m)``, ``violation: (n,)``.
    """
    finite = jnp.all(jnp.isfinite(F), axis=-1) & jnp.isfinite(violation)
    feasible = finite & (violation <= 0.0)
    use = jnp.where(jnp.any(feasible), feasible, finite)[:, None]
    ideal = jnp.min(jnp.where(use, F, jnp.inf), axis=0)
    nadir = jnp.max(jnp.where(use, F, -jnp.inf), axis=0)
    # Nothing finite at all: fall back to the unit box rather than inf/nan.
    ideal = jnp.where(jnp.isfinite(ideal), ideal, 0.0)
    nadir = jnp.where(jnp.isfinite(nadir), nadir, ideal + 1.0)
    return ideal, nadir


def _scale(ideal: jax.Array, nadir: jax.Array) -> jax.Array:
    span = nadir - ideal
    # A degenerate objective (one point, or all equal) keeps its raw units.
    return jnp.where(span > 1e-12, span, 1.0)


def tchebycheff_weights(f_norm: jax.Array, eps: float) -> jax.Array:
    """Weights that put each solution on its own ray from the utopian point.

    ``f_norm: (..., m)`` normalised objectives -> ``(..., m)`` weights summing to 1, ``w_i ∝
    1 / (f_norm_i + eps)`` (f_norm clipped at 0 so the weights stay positive).
    """
    inv = 1.0 / (jnp.maximum(f_norm, 0.0) + eps)
    return inv / jnp.sum(inv, axis=-1, keepdims=True)


def scalarise(
    f_norm: jax.Array, w: jax.Array, *, eps: float, rho: float, temperature: float
) -> jax.Array:
    """Augmented (optionally smoothed) weighted Tchebycheff ``g`` of ``f_norm: (m,)`` -> ()."""
    a = w * (f_norm + eps)
    if temperature > 0.0:
        smax = temperature * jax.nn.logsumexp(a / temperature)
    else:
        smax = jnp.max(a)
    return smax + rho * jnp.sum(a)


def penalty_term(violation: jax.Array, penalty: float | jax.Array) -> jax.Array:
    """Penalty ``penalty * (v + v**2)`` on a violation ``v >= 0`` (same shape)."""
    v = jnp.maximum(violation, 0.0)
    return penalty * (v + v * v)


def better(g_new, v_new, g_old, v_old, tol: float = 0.0) -> jax.Array:
    """Deb's rule: is (g_new, v_new) better than (g_old, v_old)? Non-finite is never better."""
    finite = jnp.isfinite(g_new) & jnp.isfinite(v_new)
    feas_new = v_new <= tol
    feas_old = v_old <= tol
    both_feas = feas_new & feas_old & (g_new < g_old)
    gains_feas = feas_new & ~feas_old
    both_infeas = ~feas_new & ~feas_old & (v_new < v_old)
    return finite & (both_feas | gains_feas | both_infeas)


class _Carry(NamedTuple):
    x01: jax.Array  # (n, d) optimiser iterates
    opt_state: optax.OptState  # per-solution (leading n)
    best_x01: jax.Array  # (n, d)
    best_F: jax.Array  # (n, m)
    best_v: jax.Array  # (n,)
    best_g: jax.Array  # (n,)


@xla_options.jit(
    static_argnames=(
        "fn_one",
        "steps",
        "optimizer",
        "eps",
        "rho",
        "temperature",
        "feasibility_tol",
        "sharding",
    ),
)
def _refine(
    fn_one: FnOne,
    X: jax.Array,
    lower: jax.Array,
    upper: jax.Array,
    learning_rate: jax.Array,
    weights: jax.Array | None,
    ideal: jax.Array | None,
    nadir: jax.Array | None,
    penalty: jax.Array,
    *,
    steps: int,
    optimizer: optax.GradientTransformation | None,
    eps: float,
    rho: float,
    temperature: float,
    feasibility_tol: float,
    sharding=None,
) -> RefineResult:
    n = X.shape[0]
    X = shd.constrain(X, sharding)
    lower = jnp.broadcast_to(jnp.asarray(lower, X.dtype), X.shape[-1:])
    upper = jnp.broadcast_to(jnp.asarray(upper, X.dtype), X.shape[-1:])
    width = upper - lower

    def to_x(x01):
        return lower + x01 * width

    x01_0 = jnp.clip((X - lower) / width, 0.0, 1.0)
    F0, v0 = jax.vmap(fn_one)(to_x(x01_0))
    auto_ideal, auto_nadir = normalisation_bounds(F0, v0)
    ideal = auto_ideal if ideal is None else jnp.asarray(ideal, F0.dtype)
    nadir = auto_nadir if nadir is None else jnp.asarray(nadir, F0.dtype)
    scale = _scale(ideal, nadir)

    def normalise(F):
        return (F - ideal) / scale

    if weights is None:
        w = tchebycheff_weights(normalise(F0), eps)
    else:
        w = jnp.broadcast_to(jnp.asarray(weights, F0.dtype), F0.shape)
        w = w / jnp.sum(w, axis=-1, keepdims=True)

    scal = partial(scalarise, eps=eps, rho=rho, temperature=temperature)
    g0 = jax.vmap(scal)(normalise(F0), w)
    # The default optimiser is built here from a traced learning rate, so changing the rate (or
    # calling again) does not recompile; a user optimiser is a static argument.
    opt = optax.adam(learning_rate) if optimizer is None else optimizer

    def loss_one(x01, w_j):
        F, v = fn_one(to_x(x01))
        g = scal(normalise(F), w_j)
        return g + penalty_term(v, penalty), (F, v, g)

    vg = jax.vmap(jax.value_and_grad(loss_one, has_aux=True))

    def accept(carry: _Carry, x01, F, v, g) -> _Carry:
        ok = better(g, v, carry.best_g, carry.best_v, feasibility_tol)
        return carry._replace(
            best_x01=jnp.where(ok[:, None], x01, carry.best_x01),
            best_F=jnp.where(ok[:, None], F, carry.best_F),
            best_v=jnp.where(ok, v, carry.best_v),
            best_g=jnp.where(ok, g, carry.best_g),
        )

    def step(carry: _Carry, _):
        (loss, (F, v, g)), grad = vg(carry.x01, w)
        carry = accept(carry, carry.x01, F, v, g)
        updates, new_state = jax.vmap(opt.update)(grad, carry.opt_state, carry.x01)
        new_x01 = jnp.clip(optax.apply_updates(carry.x01, updates), 0.0, 1.0)
        # NaN-safety: a solution with a non-finite loss or gradient keeps its iterate and state.
        ok = jnp.isfinite(loss) & jnp.all(jnp.isfinite(grad), axis=-1)
        ok &= jnp.all(jnp.isfinite(new_x01), axis=-1)

        def keep(new, old):
            mask = ok.reshape((n,) + (1,) * (new.ndim - 1))
            return jnp.where(mask, new, old)

        carry = carry._replace(
            x01=keep(new_x01, carry.x01),
            opt_state=jax.tree.map(keep, new_state, carry.opt_state),
        )
        carry = shd.constrain(carry, sharding)  # sharded sets stay spread over the devices
        feasible = carry.best_v <= feasibility_tol
        metrics = RefineHistory(
            mean_scalarisation=jnp.mean(carry.best_g),
            feasible_fraction=jnp.mean(feasible.astype(X.dtype)),
            mean_loss=jnp.sum(jnp.where(jnp.isfinite(loss), loss, 0.0))
            / jnp.maximum(jnp.sum(jnp.isfinite(loss)), 1),
        )
        return carry, metrics

    # Non-finite starting points can be replaced by any finite candidate.
    g0_arch = jnp.where(jnp.isfinite(g0), g0, jnp.inf)
    v0_arch = jnp.where(jnp.isfinite(v0) & jnp.isfinite(g0), v0, jnp.inf)
    carry = _Carry(
        x01=x01_0,
        opt_state=jax.vmap(opt.init)(x01_0),
        best_x01=x01_0,
        best_F=F0,
        best_v=v0_arch,
        best_g=g0_arch,
    )
    carry, history = jax.lax.scan(step, carry, None, length=steps)
    # The last update's iterate has not been evaluated yet.
    F_last, v_last = jax.vmap(fn_one)(to_x(carry.x01))
    g_last = jax.vmap(scal)(normalise(F_last), w)
    carry = accept(carry, carry.x01, F_last, v_last, g_last)
    # Archive entries that never became finite keep their original (non-finite) values.
    best_v = jnp.where(jnp.isfinite(carry.best_g), carry.best_v, v0)
    res = RefineResult(
        X=to_x(carry.best_x01),
        F=carry.best_F,
        violation=best_v,
        history=history,
        scalarisation=jnp.where(jnp.isfinite(carry.best_g), carry.best_g, g0),
        scalarisation_init=g0,
        weights=w,
        n_fn_evals=jnp.asarray(2 * n, jnp.int32),
        n_grad_evals=jnp.asarray(steps * n, jnp.int32),
    )
    per_point = ("X", "F", "violation", "scalarisation", "scalarisation_init", "weights")
    return res._replace(**{k: shd.constrain(getattr(res, k), sharding) for k in per_point})


def refine(
    fn_one: FnOne,
    X: jax.Array,
    *,
    lower: jax.Array,
    upper: jax.Array,
    steps: int = 100,
    learning_rate: float = 1e-2,
    optimizer: optax.GradientTransformation | None = None,
    weights: jax.Array | None = None,
    ideal: jax.Array | None = None,
    nadir: jax.Array | None = None,
    penalty: float = 10.0,
    rho: float = 1e-3,
    temperature: float = 0.0,
    eps: float = 1.0,
    feasibility_tol: float = 0.0,
) -> RefineResult:
    """Refine a set of solutions by gradient steps that keep each one's place on the front.

    Args:
      fn_one: ``(d,) -> (F (m,), violation ())`` for one point, differentiable; must be a hashable
        callable (a module-level function or one kept alive: it is a static jit argument).
      X: (n, d) starting solutions in original units (clipped into the bounds).
      lower, upper: (d,) box bounds, same units as ``X``.
      steps: number of gradient steps (static).
      learning_rate: Adam step in normalised variables ``x01`` (fraction of each bound's width);
        traced, changing it does not recompile. Ignored when ``optimizer`` is given.
      optimizer: any ``optax.GradientTransformation`` (static: reuse the same object to avoid
        recompiling); default ``optax.adam(learning_rate)``.
      weights: (m,) or (n, m) Tchebycheff weights (normalised to sum 1); default per solution
        ``∝ 1 / (f~(x0) + eps)``, see the module docstring.
      ideal, nadir: (m,) normalisation of the objectives; default min/max of ``F(X)`` over the
        feasible members of ``X`` (all members if none is feasible).
      penalty: weight of ``penalty * (v + v**2)`` added to the loss (traced).
      rho: augmentation weight of the Tchebycheff sum term (static).
      temperature: 0 for the exact max, ``> 0`` for ``tau * logsumexp(a / tau)`` (static).
      eps: utopian offset below the ideal, in normalised objective units (static); sets the
        search direction, see the module docstring.
      feasibility_tol: a violation ``<= feasibility_tol`` counts as feasible (static).

    Returns:
      :class:`RefineResult`; ``X`` is the best point seen per solution, never worse than the input.
      A set sharded over several devices (:func:`naogait_jax.sharding.shard_population`) is
      refined where it lies and comes back sharded alike (only the normalisation bounds and the
      history's means are reduced over devices).
    """
    sharding = shd.sharding_of(X)
    X = jnp.asarray(X)
    return _refine(
        fn_one,
        X,
        jnp.asarray(lower, X.dtype),
        jnp.asarray(upper, X.dtype),
        jnp.asarray(learning_rate, X.dtype),
        None if weights is None else jnp.asarray(weights, X.dtype),
        None if ideal is None else jnp.asarray(ideal, X.dtype),
        None if nadir is None else jnp.asarray(nadir, X.dtype),
        jnp.asarray(penalty, X.dtype),
        steps=int(steps),
        optimizer=optimizer,
        eps=float(eps),
        rho=float(rho),
        temperature=float(temperature),
        feasibility_tol=float(feasibility_tol),
        sharding=sharding,
    )
