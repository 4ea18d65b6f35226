"""The library's jit: its compiler options apply at the top level, and nesting it still works."""

import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import naogait_jax as ng
from naogait_jax import xla_options


def _reduce(x):
    """(64, 301, 14) -> (64, 301): a sum over a small minor axis, as in the gait pipeline."""
    return jnp.sum(jnp.sin(x) * x, axis=-1)


YNN_FUSION = re.compile(r"\bynn_fusion")  # an instruction's name, not this file's names
X = np.linspace(0.0, 1.0, 64 * 301 * 14, dtype=np.float32).reshape(64, 301, 14)


def test_this_xla_accepts_the_options() -> None:
    assert xla_options.compiler_options() == xla_options.COMPILER_OPTIONS


@pytest.mark.skipif(jax.default_backend() != "cpu", reason="a CPU compiler option")
def test_top_level_program_has_no_ynn_fusion() -> None:
    plain = jax.jit(_reduce).lower(X).compile().as_text()
    if not YNN_FUSION.search(plain):
        pytest.skip("this XLA makes no YNNPACK fusion of the reduction anyway")
    f = xla_options.jit(lambda x: _reduce(x))  # a function of its own: jax.jit shares caches
    assert not YNN_FUSION.search(f.lower(X).compile().as_text())
    np.testing.assert_allclose(f(X), jax.jit(_reduce)(X), rtol=1e-5)
    # The call at the top level ran the optioned jit, not the plain one.
    assert f._optioned._cache_size() == 1 and f._plain._cache_size() == 0


def test_nested_in_other_traces() -> None:
    """JAX refuses compiler options on a nested jit: inside a trace the plain jit is used."""
    f = xla_options.jit(_reduce)
    want = np.asarray(jax.jit(_reduce)(X))
    np.testing.assert_allclose(jax.jit(lambda x: f(x) + 1.0)(X), want + 1.0, rtol=1e-5)
    np.testing.assert_allclose(jax.lax.map(f, X[None])[0], want, rtol=1e-5)
    np.testing.assert_allclose(jax.vmap(f)(X[None])[0], want, rtol=1e-5)
    g = jax.grad(lambda x: f(x).sum())(X)
    np.testing.assert_allclose(g, np.sin(X) + X * np.cos(X), rtol=1e-4, atol=1e-6)
    static = xla_options.jit(lambda x, n: x * n, static_argnames=("n",))
    assert float(jax.jit(lambda x: static(x, n=3))(2.0)) == 6.0


def test_evaluate_inside_a_users_jit() -> None:
    """ng.evaluate staged into a user's program (JAX checks nesting while tracing, so tracing
    is enough here; the nested call's numbers are test_nested_in_other_traces' business)."""
    small = ng.GaitConfig(n_steps=3, samples_per_step=16, start_samples=16, stop_samples=16)
    p = ng.GaitParams(*(jnp.full((2,), float(v)) for v in ng.SEED_TABLE5))
    out = jax.eval_shape(jax.jit(lambda q: ng.evaluate(q, small).objectives), p)
    assert out.shape == (2, 3)
    closed = jax.make_jaxpr(lambda q: jax.lax.map(lambda r: ng.evaluate_array(r[None], small), q))
    assert closed(jnp.zeros((2, 6))).out_avals[0].shape == (2, 1, 3)
