"""vecmath's float32 sin, cos, atan2 and acos against float64 NumPy, and their derivatives."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from naogait_jax.gait import vecmath

RNG = np.random.default_rng(0)
ANGLES = np.concatenate(
    [
        RNG.uniform(-100.0, 100.0, 20_000),
        RNG.uniform(-8192.0, 8192.0, 20_000),  # the whole range the reduction serves
        np.linspace(-7.0, 7.0, 20_001),
        [0.0, -0.0, 8192.0, -8192.0],
    ]
).astype(np.float32)
PI32 = float(np.float32(np.pi))  # just above pi
fast = pytest.mark.skipif(
    jax.default_backend() not in vecmath._PLATFORMS,
    reason="the polynomial versions serve float32 on the CPU and the GPU",
)


def _err(fast_values, exact):
    return float(np.max(np.abs(np.asarray(fast_values, np.float64) - exact)))


@fast
def test_sin_cos_match_float64() -> None:
    x64 = ANGLES.astype(np.float64)
    assert _err(jax.jit(vecmath.sin)(ANGLES), np.sin(x64)) < 4e-7
    assert _err(jax.jit(vecmath.cos)(ANGLES), np.cos(x64)) < 4e-7


@fast
def test_atan2_matches_float64_and_its_signed_zeros() -> None:
    y = RNG.uniform(-3.0, 3.0, ANGLES.size).astype(np.float32)
    x = RNG.uniform(-3.0, 3.0, ANGLES.size).astype(np.float32)
    y[:100], x[50:150] = 0.0, 0.0  # axes, and the origin
    exact = np.arctan2(y.astype(np.float64), x.astype(np.float64))
    assert _err(jax.jit(vecmath.atan2)(y, x), exact) < 5e-7
    zeros = np.array([0.0, -0.0], np.float32)
    yy, xx = (a.ravel() for a in np.meshgrid(zeros, np.array([0.0, -0.0, 1.0, -1.0], np.float32)))
    got, want = np.asarray(vecmath.atan2(yy, xx)), np.arctan2(yy, xx)
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(np.signbit(got), np.signbit(want))  # -0 is not +0 here


@fast
def test_acos_matches_float64_and_clamps() -> None:
    u = np.concatenate([RNG.uniform(-1.0, 1.0, 20_000), [-1.0, -0.5, 0.0, 0.5, 1.0]])
    u = u.astype(np.float32)
    assert _err(jax.jit(vecmath.acos)(u), np.arccos(u.astype(np.float64))) < 5e-7
    np.testing.assert_allclose(vecmath.acos(np.float32([1.5, -1.5])), [0.0, np.pi], atol=1e-6)


@fast
def test_sin_cos_beyond_the_reduction_are_nan_not_wrong() -> None:
    x = np.float32([8193.0, -3e7, 3.4e38, np.inf, -np.inf, np.nan])
    assert np.all(np.isnan(vecmath.sin(x))) and np.all(np.isnan(vecmath.cos(x)))
    assert np.isnan(jax.grad(vecmath.sin)(np.float32(np.inf)))


@fast
def test_program_calls_no_library_routine() -> None:
    # The point of the module: no sine/cosine/atan2 instruction for XLA to call a routine for.
    x = jnp.linspace(-0.9, 0.9, 64, dtype=jnp.float32)
    f = lambda v: vecmath.sin(v) + vecmath.cos(v) + vecmath.atan2(v, 1.0 + v) + vecmath.acos(v)
    hlo = jax.jit(f).lower(x).as_text()
    for op in ("sine", "cosine", "atan2", "acos"):
        assert f"stablehlo.{op}" not in hlo and f"chlo.{op}" not in hlo


@pytest.mark.slow
@fast
def test_derivatives_match_jnp_to_second_order() -> None:
    x = jnp.linspace(-0.95, 0.95, 201, dtype=jnp.float32)
    for f, g in ((vecmath.sin, jnp.sin), (vecmath.cos, jnp.cos), (vecmath.acos, jnp.arccos)):
        d2 = lambda h: jax.vmap(jax.grad(jax.grad(h)))(x)
        np.testing.assert_allclose(d2(f), d2(g), rtol=2e-5, atol=2e-6)
    for gx in (0.5 + x * x, -0.5 - x * x):  # both half-planes
        for order in (jax.grad, lambda f, **k: jax.grad(jax.grad(f, **k), argnums=k["argnums"])):
            for arg in (0, 1):
                a = jax.vmap(order(vecmath.atan2, argnums=arg))(x, gx)
                b = jax.vmap(order(jnp.arctan2, argnums=arg))(x, gx)
                np.testing.assert_allclose(a, b, rtol=2e-5, atol=2e-6)


def test_float64_uses_jnp() -> None:
    with jax.enable_x64(True):
        x = jnp.linspace(-3.0, 3.0, 7, dtype=jnp.float64)
        np.testing.assert_array_equal(vecmath.sin(x), jnp.sin(x))
        np.testing.assert_array_equal(vecmath.atan2(x, 1.0 - x), jnp.arctan2(x, 1.0 - x))


@fast
@settings(max_examples=200, deadline=None)
@given(st.floats(-PI32, PI32, width=32, allow_subnormal=False))
def test_atan2_inverts_sin_cos(a: float) -> None:
    a32 = np.float32(a)
    back = float(vecmath.atan2(vecmath.sin(a32), vecmath.cos(a32)))
    # -pi and pi are the same angle
    assert abs(back - a) < 1e-6 or abs(abs(back - a) - 2 * np.pi) < 1e-6
    assert abs(float(vecmath.sin(a32)) ** 2 + float(vecmath.cos(a32)) ** 2 - 1.0) < 6e-7


@fast
def test_numpy_constant_under_vmap_in_jit() -> None:
    # jax 0.10's custom_jvp batching rejected a closed-over NumPy array there.
    x = np.linspace(-1.0, 1.0, 5, dtype=np.float32)
    cos = jax.jit(lambda: jax.vmap(vecmath.cos)(x))()
    np.testing.assert_allclose(cos, np.cos(x), atol=1e-6)
    acos = jax.jit(lambda: jax.vmap(vecmath.acos)(x))()
    np.testing.assert_allclose(acos, np.arccos(x), atol=1e-6)


def test_python_scalars_stay_weakly_typed() -> None:
    # as jnp's: 0.5 beside a float16 array gives float16
    for f in (vecmath.sin, vecmath.cos, vecmath.acos):
        assert (f(0.5) * jnp.ones(2, jnp.float16)).dtype == jnp.float16
