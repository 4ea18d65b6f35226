"""Tests for naogait_jax.optim.es: evosax single-objective baselines."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from naogait_jax.optim.es import ES_ALGORITHMS, run_es

D = 5
LOWER = -2.0 * jnp.ones(D)
UPPER = 2.0 * jnp.ones(D)
A, B = 0.2, 0.6


def two_spheres(X):
    """(N, d) -> F (N, 2) squared distances to (A, ..., A) and (B, ..., B); unconstrained.

    With ideal 0, nadir 1 and weights (w, 1 - w) the weighted sum is minimised at
    x* = w A + (1 - w) B in every coordinate.
    """
    F = jnp.stack([jnp.sum((X - A) ** 2, -1), jnp.sum((X - B) ** 2, -1)], -1)
    return F, jnp.zeros(X.shape[0])


def fenced(X):
    """min (x0^2 + (x1 - 3)^2 + x2^2) s.t. x0 >= 0.5 in [-1, 1]^3, NaN objectives for x2 < -0.5.

    Optimum (0.5, 1, 0): the constraint is active in x0, the upper bound in x1.
    """
    F = (X[:, 0] ** 2 + (X[:, 1] - 3.0) ** 2 + X[:, 2] ** 2)[:, None]
    F = jnp.where((X[:, 2] < -0.5)[:, None], jnp.nan, F)
    return F, jnp.maximum(0.0, 0.5 - X[:, 0])


NORM = dict(ideal=jnp.zeros(2), nadir=jnp.ones(2))


@pytest.mark.parametrize("algorithm", ["cma_es", "simple_ga"])
def test_minimises_weighted_sum_to_known_optimum(algorithm):
    w = jnp.array([0.25, 0.75])
    res = run_es(
        two_spheres,
        LOWER,
        UPPER,
        algorithm=algorithm,
        pop_size=32,
        generations=100,
        key=jax.random.PRNGKey(0),
        weights=w,
        **NORM,
    )
    x_star = 0.25 * A + 0.75 * B
    np.testing.assert_allclose(res.best_x, x_star, atol=0.02)
    assert res.best_x.shape == (D,) and res.best_F.shape == (2,)
    assert float(res.best_violation) == 0.0
    h = res.history
    assert h.best_fitness.shape == (100,)
    assert np.all(np.diff(np.asarray(h.best_scalarisation)) <= 0.0)
    assert int(h.n_evals[-1]) == 32 * 101


def test_cma_es_constraint_bounds_and_nan():
    lo, up = -jnp.ones(3), jnp.ones(3)
    res = run_es(
        fenced, lo, up, algorithm="cma_es", pop_size=16, generations=80, key=jax.random.PRNGKey(1)
    )
    assert float(res.best_violation) == 0.0
    assert bool(jnp.all(jnp.isfinite(res.best_F)))
    np.testing.assert_allclose(res.best_x, jnp.array([0.5, 1.0, 0.0]), atol=0.03)
    assert bool(jnp.all((res.best_x >= lo) & (res.best_x <= up)))


def test_same_key_same_result_and_keys_differ():
    # Same static arguments as the CMA-ES optimum test: reuses its compiled program.
    kw = dict(algorithm="cma_es", pop_size=32, generations=100, weights=jnp.array([0.25, 0.75]))
    r1 = run_es(two_spheres, LOWER, UPPER, key=jax.random.PRNGKey(3), **kw, **NORM)
    r2 = run_es(two_spheres, LOWER, UPPER, key=jax.random.PRNGKey(3), **kw, **NORM)
    r3 = run_es(two_spheres, LOWER, UPPER, key=jax.random.PRNGKey(4), **kw, **NORM)
    np.testing.assert_array_equal(r1.best_x, r2.best_x)
    np.testing.assert_array_equal(r1.history.mean_fitness, r2.history.mean_fitness)
    assert not np.array_equal(r1.best_x, r3.best_x)


@pytest.mark.parametrize(
    "algorithm", [a for a in ES_ALGORITHMS if a not in ("cma_es", "simple_ga")]
)
@pytest.mark.slow
def test_other_algorithms_run_and_improve(algorithm):
    res = run_es(
        two_spheres,
        LOWER,
        UPPER,
        algorithm=algorithm,
        pop_size=16,
        generations=30,
        key=jax.random.PRNGKey(5),
        **NORM,
    )
    h = np.asarray(res.history.best_scalarisation)
    assert np.all(np.isfinite(h)) and h[-1] <= h[0]
    assert float(jnp.linalg.norm(res.best_x - 0.5 * (A + B))) < 0.5


def test_unknown_algorithm():
    with pytest.raises(ValueError, match="cma_es"):
        run_es(
            two_spheres,
            LOWER,
            UPPER,
            algorithm="nope",
            pop_size=8,
            generations=2,
            key=jax.random.PRNGKey(0),
        )
