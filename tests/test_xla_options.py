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
    assert f._optioned()._cache_size() == 1 and f._plain._cache_size() == 0


def _rotating_loop(x):
    """Six steps of a loop whose carried values are each updated from the others (as the joint
    loop's rotation entries are)."""

    def body(c, _):
        a, b, d = c
        return (a * b + d, b * d - a, d * a + b), None

    return jax.lax.scan(body, (x, x + 1.0, x + 2.0), None, length=6)[0]


@pytest.mark.skipif(jax.default_backend() != "cpu", reason="a CPU compiler option")
def test_loop_carry_needs_fewer_copies() -> None:
    """With copy insertion's region analysis XLA updates more of such a carry in place."""
    x = X[..., 0]
    plain = jax.jit(_rotating_loop).lower(x).compile().as_text().count(" copy(")
    f = xla_options.jit(lambda v: _rotating_loop(v))
    if plain == 0:
        pytest.skip("this XLA copies none of the carry anyway")
    assert f.lower(x).compile().as_text().count(" copy(") < plain
    for a, b in zip(f(x), jax.jit(_rotating_loop)(x), strict=True):
        np.testing.assert_array_equal(a, b)


def test_cpu_compiler_options_reach_the_cpu_compiler_only() -> None:
    """cpu_compiler_options go to XLA where the default backend is the CPU (an option XLA does
    not know fails the compile there, so it was passed), and nowhere else."""
    bogus = {"xla_no_such_option_for_this_test": True}
    f = xla_options.jit(lambda x: x * 2.0, cpu_compiler_options=bogus)
    if jax.default_backend() == "cpu":
        with pytest.raises(Exception, match="xla_no_such_option_for_this_test"):
            f(np.float32(1.0))
    else:
        assert float(f(np.float32(1.0))) == 2.0
    # What NSGA-II's small programs get on the CPU: a lower optimisation level, same numbers.
    light = xla_options.jit(_reduce, cpu_compiler_options={"xla_backend_optimization_level": 1})
    np.testing.assert_allclose(light(X), jax.jit(_reduce)(X), rtol=1e-5)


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
    # Inside a trace with none of its own arguments traced: JAX's refusal picks the plain jit.
    assert float(jax.jit(lambda x: x + static(np.float32(2.0), n=3))(1.0)) == 7.0


def test_evaluate_inside_a_users_jit() -> None:
    """ng.evaluate staged into a user's program (JAX checks nesting while tracing, so tracing
    is enough here; the nested call's numbers are test_nested_in_other_traces' business)."""
    small = ng.GaitConfig(n_steps=3, samples_per_step=16, start_samples=16, stop_samples=16)
    p = ng.GaitParams(*(jnp.full((2,), float(v)) for v in ng.SEED_TABLE5))
    out = jax.eval_shape(jax.jit(lambda q: ng.evaluate(q, small).objectives), p)
    assert out.shape == (2, 3)
    closed = jax.make_jaxpr(lambda q: jax.lax.map(lambda r: ng.evaluate_array(r[None], small), q))
    assert closed(jnp.zeros((2, 6))).out_avals[0].shape == (2, 1, 3)


def _twice(x, n):
    for _ in range(n):  # n must stay static
        x = x * 2.0
    return x


_twice_jit = xla_options.jit(_twice, static_argnames=("n",))


def test_wrapper_behaves_like_a_jitted_function() -> None:
    """Wrapping a wrapped function keeps the outer settings; it binds as a method, pickles by
    reference, and clears both of its caches."""
    import pickle

    inner = xla_options.jit(lambda x, n: _twice(x, n), static_argnames=("n",))
    outer = xla_options.jit(inner, static_argnames=("n",), donate_argnums=())
    assert outer._fn is inner and outer._kwargs == {"static_argnames": ("n",), "donate_argnums": ()}
    assert float(outer(1.0, 3)) == 8.0 and outer.__wrapped__ is inner
    assert pickle.loads(pickle.dumps(ng.evaluate_array)) is ng.evaluate_array  # a decorated one

    class Scaled:
        k = 3.0

        @xla_options.jit(static_argnames=("self",))
        def times(self, x):
            return self.k * x

    assert float(Scaled().times(2.0)) == 6.0
    assert float(_twice_jit(1.0, n=2)) == 4.0
    assert float(jax.jit(lambda x: _twice_jit(x, 1))(1.0)) == 2.0
    _twice_jit.clear_cache()
    assert _twice_jit._plain._cache_size() == 0 and _twice_jit._optioned()._cache_size() == 0
