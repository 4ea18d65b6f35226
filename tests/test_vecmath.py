"""vecmath's float32 sin, cos, atan2 and acos against float64 NumPy, and their derivatives."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from naogait_jax import vecmath

RNG = np.random.default_rng(0)
ANGLES = np.concatenate(
    [RNG.uniform(-100.0, 100.0, 20_000), np.linspace(-7.0, 7.0, 20_001), [0.0, -0.0]]
).astype(np.float32)
PI32 = float(np.float32(np.pi))  # just above pi
fast = pytest.mark.skipif(
    jax.default_backend() != "cpu" or jax.config.jax_enable_x64,
    reason="the polynomial versions serve float32 on the CPU",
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
    np.testing.assert_array_equal(vecmath.atan2(yy, xx), np.arctan2(yy, xx))  # incl. the signs


@fast
def test_acos_matches_float64_and_clamps() -> None:
    u = np.concatenate([RNG.uniform(-1.0, 1.0, 20_000), [-1.0, -0.5, 0.0, 0.5, 1.0]])
    u = u.astype(np.float32)
    assert _err(jax.jit(vecmath.acos)(u), np.arccos(u.astype(np.float64))) < 5e-7
    np.testing.assert_allclose(vecmath.acos(np.float32([1.5, -1.5])), [0.0, np.pi], atol=1e-6)


@fast
def test_huge_arguments_stay_finite_and_bounded() -> None:
    x = np.float32([1e4, -3e7, 1e30, -3.4e38])
    s, c = np.asarray(vecmath.sin(x)), np.asarray(vecmath.cos(x))
    assert np.all(np.isfinite(s)) and np.all(np.abs(s) <= 1.0)
    assert np.all(np.isfinite(c)) and np.all(np.abs(c) <= 1.0)


@fast
def test_program_calls_no_library_routine() -> None:
    # The point of the module: no sine/cosine/atan2 instruction for XLA to call a routine for.
    x = jnp.linspace(-0.9, 0.9, 64, dtype=jnp.float32)
    f = lambda v: vecmath.sin(v) + vecmath.cos(v) + vecmath.atan2(v, 1.0 + v) + vecmath.acos(v)
    hlo = jax.jit(f).lower(x).as_text()
    for op in ("sine", "cosine", "atan2", "acos"):
        assert f"stablehlo.{op}" not in hlo and f"chlo.{op}" not in hlo


@fast
def test_derivatives_match_jnp_to_second_order() -> None:
    x = jnp.linspace(-0.95, 0.95, 201, dtype=jnp.float32)
    for f, g in ((vecmath.sin, jnp.sin), (vecmath.cos, jnp.cos), (vecmath.acos, jnp.arccos)):
        d2 = lambda h: jax.vmap(jax.grad(jax.grad(h)))(x)
        np.testing.assert_allclose(d2(f), d2(g), rtol=2e-5, atol=2e-6)
    gx = 0.5 + x * x
    a = jax.vmap(jax.grad(vecmath.atan2, argnums=(0, 1)))(x, gx)
    b = jax.vmap(jax.grad(jnp.arctan2, argnums=(0, 1)))(x, gx)
    np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)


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
