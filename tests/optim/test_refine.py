"""Tests for naogait_jax.optim.refine: gradient refinement of a Pareto set."""

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from naogait_jax.optim.refine import better, refine, scalarise, tchebycheff_weights

D = 8
LOWER = jnp.zeros(D)
UPPER = jnp.ones(D)


def zdt1_one(x):
    """ZDT1 for one point: (d,) -> (F (2,), violation ()); front at x[1:] = 0 (g = 1)."""
    f1 = x[0]
    g = 1.0 + 9.0 * jnp.mean(x[1:])
    f2 = g * (1.0 - jnp.sqrt(f1 / g))
    return jnp.stack([f1, f2]), jnp.asarray(0.0)


def zdt1_g(X):
    return 1.0 + 9.0 * jnp.mean(X[:, 1:], axis=-1)


def near_front_set(key, n=16, spread=0.05):
    """Points spread along ZDT1's front (x0 in [0.1, 0.9]) a little above it (g > 1)."""
    x0 = jnp.linspace(0.1, 0.9, n)[:, None]
    rest = spread * (0.5 + jax.random.uniform(key, (n, D - 1)))
    return jnp.concatenate([x0, rest], axis=1)


def test_weights_put_solution_on_its_ray():
    f = jnp.array([[0.2, 0.7], [0.0, 1.0], [0.5, 0.5]])
    w = tchebycheff_weights(f, 0.1)
    np.testing.assert_allclose(w.sum(-1), 1.0, rtol=1e-6)
    a = w * (f + 0.1)
    # All Tchebycheff terms equal at the starting point: no objective is favoured.
    np.testing.assert_allclose(a[:, 0], a[:, 1], rtol=1e-6)


def test_scalarisation_strictly_monotone():
    w = jnp.array([0.5, 0.5])
    base = scalarise(jnp.array([0.3, 0.3]), w, eps=0.1, rho=1e-3, temperature=0.0)
    # Improving a non-maximal term still lowers g (the augmentation term).
    lower_one = scalarise(jnp.array([0.3, 0.2]), w, eps=0.1, rho=1e-3, temperature=0.0)
    assert lower_one < base
    smooth = scalarise(jnp.array([0.3, 0.2]), w, eps=0.1, rho=1e-3, temperature=0.01)
    assert jnp.isfinite(
        jax.grad(scalarise)(jnp.array([0.3, 0.3]), w, eps=0.1, rho=1e-3, temperature=0.01)
    ).all()
    assert smooth >= lower_one  # logsumexp bounds the max from above


def test_deb_rule():
    assert better(1.0, 0.0, 2.0, 0.0)
    assert not better(3.0, 0.0, 2.0, 0.0)
    assert not better(0.0, 0.1, 2.0, 0.0)  # never feasible -> infeasible
    assert better(5.0, 0.0, 2.0, 0.1)  # becoming feasible wins
    assert better(5.0, 0.05, 2.0, 0.1)  # less violation wins among infeasible
    assert not better(jnp.nan, 0.0, 2.0, 0.0)


@pytest.mark.slow
def test_refine_zdt1_improves_never_degrades_and_approaches_front():
    X = near_front_set(jax.random.PRNGKey(0))
    res = refine(zdt1_one, X, lower=LOWER, upper=UPPER, steps=100, learning_rate=1e-2)
    assert res.X.shape == X.shape and res.F.shape == (16, 2)
    # Never worse, and each solution strictly improved.
    assert bool(jnp.all(res.scalarisation <= res.scalarisation_init))
    assert bool(jnp.all(res.scalarisation < res.scalarisation_init - 1e-4))
    # Archive history monotone.
    h = np.asarray(res.history.mean_scalarisation)
    assert np.all(np.diff(h) <= 1e-7)
    assert h.shape == (100,)
    np.testing.assert_allclose(res.history.feasible_fraction, 1.0)
    # In bounds.
    assert bool(jnp.all((res.X >= LOWER) & (res.X <= UPPER)))
    # Towards the true front: g -> 1.
    g0, g1 = zdt1_g(X), zdt1_g(res.X)
    assert float(jnp.mean(g1 - 1.0)) < 0.1 * float(jnp.mean(g0 - 1.0))
    # Reported F matches X.
    np.testing.assert_allclose(res.F, jax.vmap(zdt1_one)(res.X)[0], rtol=1e-5, atol=1e-6)
    # Each solution keeps its place: order along f1 preserved, spread not collapsed.
    assert np.all(np.diff(np.asarray(res.F[:, 0])) >= 0.0)
    assert float(res.F[-1, 0] - res.F[0, 0]) > 0.5
    assert int(res.n_grad_evals) == 16 * 100 and int(res.n_fn_evals) == 32


def test_refine_custom_optimizer_and_smooth_max():
    X = near_front_set(jax.random.PRNGKey(1), n=8)
    res = refine(
        zdt1_one, X, lower=LOWER, upper=UPPER, steps=60, optimizer=optax.sgd(0.02), temperature=0.01
    )
    assert bool(jnp.all(res.scalarisation <= res.scalarisation_init))
    assert float(jnp.mean(zdt1_g(res.X))) < float(jnp.mean(zdt1_g(X)))


def ring_one(x):
    """min (x0, x1) s.t. |x| >= 1 in [0, 2]^2: front is the quarter unit circle."""
    return x, jnp.maximum(0.0, 1.0 - jnp.sum(x * x))


def test_feasibility_kept_on_constrained_problem():
    ang = jnp.linspace(0.2, 1.4, 8)
    feas = 1.4 * jnp.stack([jnp.cos(ang), jnp.sin(ang)], axis=1)
    infeas = jnp.array([[0.5, 0.5], [0.3, 0.6]])
    X = jnp.concatenate([feas, infeas])
    lo, up = jnp.zeros(2), 2.0 * jnp.ones(2)
    v0 = jax.vmap(ring_one)(X)[1]
    res = refine(ring_one, X, lower=lo, upper=up, steps=150, learning_rate=1e-2, penalty=10.0)
    # Feasible members stay feasible and move to the circle.
    assert bool(jnp.all(res.violation[:8] == 0.0))
    r = jnp.linalg.norm(res.X[:8], axis=1)
    assert bool(jnp.all(r >= 1.0 - 1e-6)) and float(jnp.max(r)) < 1.1
    # Infeasible members never get more violated, and here they reach feasibility.
    assert bool(jnp.all(res.violation[8:] <= v0[8:]))
    assert bool(jnp.all(res.violation[8:] == 0.0))
    np.testing.assert_allclose(res.violation, jax.vmap(ring_one)(res.X)[1], atol=1e-6)


def nan_grad_one(x):
    """sqrt(x1) has an infinite gradient at x1 = 0; F is NaN where x0 > 0.95."""
    f1 = x[0]
    f2 = 1.0 - x[0] + jnp.sqrt(x[1]) + jnp.sum(x[2:] ** 2)
    F = jnp.stack([f1, f2])
    return jnp.where(x[0] > 0.95, jnp.nan, F), jnp.asarray(0.0)


def test_nan_gradient_skips_update():
    X = jnp.array(
        [
            [0.3, 0.0, 0.5, 0.5],  # non-finite gradient: must stay put
            [0.5, 0.2, 0.5, 0.5],  # regular
            [0.97, 0.2, 0.5, 0.5],  # NaN objectives
        ]
    )
    lo, up = jnp.zeros(4), jnp.ones(4)
    res = refine(nan_grad_one, X, lower=lo, upper=up, steps=40)
    np.testing.assert_array_equal(res.X[0], X[0])
    np.testing.assert_array_equal(res.X[2], X[2])
    assert bool(jnp.all(jnp.isfinite(res.F[:2])))
    assert float(res.scalarisation[1]) < float(res.scalarisation_init[1])
    assert bool(jnp.all(jnp.isfinite(res.history.mean_loss)))


def test_jitted_once():
    traces = []

    def counted(x):
        traces.append(1)
        return zdt1_one(x)

    X = near_front_set(jax.random.PRNGKey(2), n=8)
    refine(counted, X, lower=LOWER, upper=UPPER, steps=10)
    n_after_first = len(traces)
    assert n_after_first > 0
    # New data and a new learning rate: same compiled program.
    refine(counted, X * 0.9, lower=LOWER, upper=UPPER, steps=10, learning_rate=3e-2)
    assert len(traces) == n_after_first
    refine(
        counted,
        X,
        lower=LOWER,
        upper=UPPER,
        steps=10,
        ideal=jnp.zeros(2),
        nadir=jnp.ones(2),
        penalty=5.0,
    )
    n_after_second = len(traces)
    refine(
        counted,
        X * 0.8,
        lower=LOWER,
        upper=UPPER,
        steps=10,
        ideal=jnp.ones(2) * 0.1,
        nadir=jnp.ones(2) * 2.0,
    )
    assert len(traces) == n_after_second
    refine(counted, X * 0.7, lower=LOWER, upper=UPPER, steps=10)
    assert len(traces) == n_after_second


def test_explicit_weights_and_normalisation():
    X = near_front_set(jax.random.PRNGKey(3), n=4)
    res = refine(
        zdt1_one,
        X,
        lower=LOWER,
        upper=UPPER,
        steps=20,
        weights=jnp.array([1.0, 3.0]),
        ideal=jnp.zeros(2),
        nadir=jnp.array([1.0, 2.0]),
    )
    np.testing.assert_allclose(res.weights, jnp.broadcast_to(jnp.array([0.25, 0.75]), (4, 2)))
    assert bool(jnp.all(res.scalarisation <= res.scalarisation_init))
