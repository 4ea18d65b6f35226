"""Tests for naogait_jax.optim.hybrid: NSGA-II interleaved with gradient refinement."""

import jax
import jax.numpy as jnp
import moocore
import numpy as np
import pytest

from naogait_jax.optim.hybrid import hybrid
from naogait_jax.optim.nsga2 import NSGA2Config, nsga2

D = 12
LOWER = np.zeros(D)
UPPER = np.ones(D)
REF = np.array([1.1, 11.0])
POP, GENS, EVERY = 24, 35, 10  # 3 refinements plus 5 trailing GA generations
N_REFINE = 16


def zdt1_batch(X):
    """ZDT1, (N, d) -> (F (N, 2), violation (N,)); front at x[1:] = 0."""
    f1 = X[:, 0]
    g = 1.0 + 9.0 * jnp.mean(X[:, 1:], axis=1)
    return jnp.stack([f1, g * (1.0 - jnp.sqrt(f1 / g))], axis=1), jnp.zeros(X.shape[0])


def zdt1_one(x):
    F, v = zdt1_batch(x[None])
    return F[0], v[0]


def hv(F):
    F = np.asarray(F, np.float64)
    F = F[np.all(F < REF, axis=1)]
    return moocore.hypervolume(F, ref=REF) if len(F) else 0.0


@pytest.fixture(scope="module")
def plain():
    return nsga2(
        zdt1_batch,
        LOWER,
        UPPER,
        pop_size=POP,
        generations=GENS,
        key=jax.random.PRNGKey(0),
        ref_point=REF,
    )


@pytest.fixture(scope="module")
def hyb():
    return hybrid(
        zdt1_batch,
        zdt1_one,
        LOWER,
        UPPER,
        pop_size=POP,
        generations=GENS,
        key=jax.random.PRNGKey(0),
        grad_every=EVERY,
        grad_steps=5,
        n_refine=N_REFINE,
        ref_point=REF,
    )


@pytest.mark.slow
def test_hybrid_runs_and_beats_plain_nsga2(hyb, plain):
    assert hyb.X.shape == (POP, D) and hyb.F.shape == (POP, 2)
    assert bool(jnp.all((hyb.X >= LOWER) & (hyb.X <= UPPER)))
    h = hyb.history
    assert h["hypervolume"].shape == (GENS,)
    assert h["hypervolume"][-1] > h["hypervolume"][0]
    # Same generations: refinement only helps on ZDT1.
    assert hv(hyb.F) >= hv(plain.F)
    np.testing.assert_allclose(h["hypervolume"][-1], hv(hyb.F), rtol=1e-4)
    rh = hyb.refine_history
    np.testing.assert_array_equal(rh["generation"], [10, 20, 30])
    assert np.all(rh["n_refined"] >= 1)
    assert np.all(rh["hypervolume_after"] >= rh["hypervolume_before"] - 1e-4)
    assert np.all(rh["mean_improvement"] >= 0.0)
    # Reported objectives match the decision vectors.
    np.testing.assert_allclose(hyb.F, zdt1_batch(hyb.X)[0], rtol=1e-5, atol=1e-6)


@pytest.mark.slow
def test_evaluation_counting(hyb):
    h, rh = hyb.history, hyb.refine_history
    lam = NSGA2Config().n_offspring(POP)
    np.testing.assert_array_equal(h["n_evals_ga"], POP + lam * np.arange(1, GENS + 1))
    # Gradient evaluations: one per refined front member per step, each counted as one.
    np.testing.assert_array_equal(rh["n_evals_grad"], np.cumsum(5 * rh["n_refined"]))
    np.testing.assert_array_equal(h["n_evals"], h["n_evals_fn"] + h["n_evals_grad"])
    assert np.all(np.diff(h["n_evals"]) > 0)
    # Generation 31 (index 30) comes after all three refinements.
    assert h["n_evals_grad"][30] == rh["n_evals_grad"][-1]
    assert h["n_evals_fn"][30] == h["n_evals_ga"][30] + 2 * rh["n_refined"].sum()
    assert h["n_evals_grad"][9] == 0 and h["n_evals_grad"][10] == rh["n_evals_grad"][0]


@pytest.mark.slow
def test_no_gradient_steps_is_plain_nsga2_bitwise(plain):
    res = hybrid(
        zdt1_batch,
        zdt1_one,
        LOWER,
        UPPER,
        pop_size=POP,
        generations=GENS,
        key=jax.random.PRNGKey(0),
        grad_every=EVERY,
        grad_steps=0,
        ref_point=REF,
    )
    np.testing.assert_array_equal(res.X, plain.X)
    np.testing.assert_array_equal(res.F, plain.F)
    np.testing.assert_array_equal(res.history["hypervolume"], plain.history["hypervolume"])


def test_deterministic_and_n_refine(hyb):
    # Same arguments as the fixture (reuses its compiled program).
    again = hybrid(
        zdt1_batch,
        zdt1_one,
        LOWER,
        UPPER,
        pop_size=POP,
        generations=GENS,
        key=jax.random.PRNGKey(0),
        grad_every=EVERY,
        grad_steps=5,
        n_refine=N_REFINE,
        ref_point=REF,
    )
    np.testing.assert_array_equal(again.X, hyb.X)
    np.testing.assert_array_equal(again.history["hypervolume"], hyb.history["hypervolume"])
    np.testing.assert_array_equal(again.refine_history["n_evals"], hyb.refine_history["n_evals"])
    assert np.all(hyb.refine_history["n_refined"] <= N_REFINE)
    other = hybrid(
        zdt1_batch,
        zdt1_one,
        LOWER,
        UPPER,
        pop_size=POP,
        generations=GENS,
        key=jax.random.PRNGKey(1),
        grad_every=EVERY,
        grad_steps=5,
        n_refine=N_REFINE,
        ref_point=REF,
    )
    assert not np.array_equal(np.asarray(other.X), np.asarray(hyb.X))


def test_bad_arguments():
    with pytest.raises(ValueError, match="grad_every"):
        hybrid(
            zdt1_batch,
            None,
            LOWER,
            UPPER,
            pop_size=POP,
            generations=2,
            key=jax.random.PRNGKey(0),
            grad_every=0,
        )
    with pytest.raises(ValueError, match="n_refine"):
        hybrid(
            zdt1_batch,
            None,
            LOWER,
            UPPER,
            pop_size=POP,
            generations=2,
            key=jax.random.PRNGKey(0),
            n_refine=POP + 1,
        )
