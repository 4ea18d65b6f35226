"""sin, cos, atan2 and acos that XLA's CPU backend vectorises, for the gait pipeline's hot loops.

XLA's CPU backend computes these four by calling a scalar library routine per element, far
slower than exp, which it expands into vector code, and they took a large share of the gait
evaluation's time (measured: BENCHMARKS.md, 'sin, cos, atan2 and acos'; benchmarks/HISTORY.md,
'Gait evaluation'). Here they are written in jnp arithmetic, with the single-precision
algorithms of the Cephes library (S. L. Moshier): a range reduction, then a fixed minimax
polynomial, no tables and no loops, so XLA vectorises them like any other arithmetic.

* float32 arguments on the CPU and the GPU get these; float64 arguments (x64 runs, the
  references) and other backends get jnp's own functions. A GPU computes jnp's per element in
  parallel anyway, but the gait evaluation runs a little faster with these there too
  (measured: BENCHMARKS.md, 'Gait evaluation'), and both backends then compute the same
  polynomials.
* Accuracy, float32 against float64 NumPy (tests/gait/test_vecmath.py): a few float32 ulps, at most
  4e-7 absolute for |x| <= 8192 (sin, cos), 5e-7 for atan2 and acos.
* sin and cos serve |x| <= 8192 (the reduction's limit; joint angles are a few rad) and return
  NaN beyond it, for inf and for NaN (jnp's are accurate beyond it; the fast path says so rather
  than answer wrongly). acos clamps its argument to [-1, 1] instead of returning NaN (callers
  clamp first anyway).
* Derivatives: custom JVP rules with the formulas JAX uses for its own functions (so nested
  forward-mode derivatives, as in `plan.walk_state`, match jnp's to rounding).

Shapes: elementwise, any shape; atan2 broadcasts its two arguments.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

Array = jnp.ndarray

# Cephes sinf/cosf: the argument is reduced by multiples of pi/4 with pi/4 = DP1 + DP2 + DP3
# (DP1 and DP2 have few significant bits, so y * DP1 and y * DP2 are exact for y < 2^13).
_FOUR_OVER_PI = 1.27323954473516
_DP1, _DP2, _DP3 = 0.78515625, 2.4187564849853515625e-4, 3.77489497744594108e-8
_SIN = (-1.9515295891e-4, 8.3321608736e-3, -1.6666654611e-1)
_COS = (2.443315711809948e-5, -1.388731625493765e-3, 4.166664568298827e-2)
_REDUCE_MAX = 8192.0
# Cephes atanf and asinf.
_TAN_PI_8 = 0.4142135623730950
_ATAN = (8.05374449538e-2, -1.38776856032e-1, 1.99777106478e-1, -3.33329491539e-1)
_ASIN = (4.2163199048e-2, 2.4181311049e-2, 4.5470025998e-2, 7.4953002686e-2, 1.6666752422e-1)


def _poly(z: Array, coeffs: tuple[float, ...]) -> Array:
    """Horner's rule, highest coefficient first (Python floats: z's dtype and weak type stay)."""
    acc = coeffs[0] * z + coeffs[1]
    for c in coeffs[2:]:
        acc = acc * z + c
    return acc


# Read at trace time. _ENABLED False: jnp's functions everywhere; _PLATFORMS: the backends whose
# float32 gets the polynomials (benchmarks switch both to compare).
_ENABLED = True
_PLATFORMS = ("cpu", "gpu")


def _fast_dtype(dtype) -> bool:
    # Decided while tracing: the dtype is static, and the library's programs run on the default
    # backend (as objectives._evaluate_local assumes too).
    return _ENABLED and dtype == jnp.float32 and jax.default_backend() in _PLATFORMS


def _use_fast(x: Array) -> bool:
    return _fast_dtype(jnp.result_type(x))


# The polynomials are jitted: a jitted function's trace, and its batched and differentiated
# forms, are cached per argument shape, so the pipeline's dozens of calls (under vmap and nested
# jvp) trace them once instead of once a call (tracing had grown by 1.4 s a program).
@jax.jit
def _sincos_poly(x: Array) -> tuple[Array, Array]:
    ax = jnp.minimum(jnp.abs(x), _REDUCE_MAX)
    # j: the octant rounded up to even (Cephes), so |r| <= pi/4; no remainder op (a scalar call).
    k = jnp.floor((jnp.floor(ax * _FOUR_OVER_PI) + 1.0) * 0.5)
    j = 2.0 * k
    r = ((ax - j * _DP1) - j * _DP2) - j * _DP3
    z = r * r
    s = r + r * z * _poly(z, _SIN)
    c = 1.0 - 0.5 * z + z * z * _poly(z, _COS)
    quadrant = k - 4.0 * jnp.floor(k * 0.25)  # sin(ax) = s, c, -s, -c in quadrants 0..3
    odd = (quadrant == 1.0) | (quadrant == 3.0)
    sin_ax = jnp.where(odd, c, s)
    cos_ax = jnp.where(odd, s, c)
    sin_ax = jnp.where(quadrant >= 2.0, -sin_ax, sin_ax)
    cos_ax = jnp.where((quadrant == 1.0) | (quadrant == 2.0), -cos_ax, cos_ax)
    out = ~(jnp.abs(x) <= _REDUCE_MAX)  # beyond the reduction's limit, inf and NaN
    sin_x = jnp.where(out, jnp.nan, jnp.where(jnp.signbit(x), -sin_ax, sin_ax))
    return sin_x, jnp.where(out, jnp.nan, cos_ax)


@jax.custom_jvp
def _sincos32(x: Array) -> tuple[Array, Array]:
    return _sincos_poly(x)


@_sincos32.defjvp
def _sincos32_jvp(primals, tangents):
    (x,), (t,) = primals, tangents
    s, c = _sincos32(x)
    return (s, c), (c * t, -s * t)


def _atan01(t: Array) -> Array:
    """atan(t) for t in [0, 1]."""
    mid = t > _TAN_PI_8
    u = jnp.where(mid, (t - 1.0) / (t + 1.0), t)
    z = u * u
    return u + u * z * _poly(z, _ATAN) + jnp.where(mid, np.pi / 4, 0.0)


@jax.jit
def _atan2_poly(y: Array, x: Array) -> Array:
    ay, ax = jnp.abs(y), jnp.abs(x)
    lo, hi = jnp.minimum(ay, ax), jnp.maximum(ay, ax)
    a = _atan01(lo / jnp.where(hi > 0.0, hi, 1.0))
    a = jnp.where(ay > ax, np.pi / 2 - a, a)
    a = jnp.where(jnp.signbit(x), np.pi - a, a)  # atan2(+-0, -0) = +-pi, as jnp
    return jnp.where(jnp.signbit(y), -a, a)


@jax.custom_jvp
def _atan2_32(y: Array, x: Array) -> Array:
    return _atan2_poly(y, x)


@_atan2_32.defjvp
def _atan2_32_jvp(primals, tangents):
    (y, x), (ty, tx) = primals, tangents
    r2 = x * x + y * y  # JAX's rule: 0/0 at the origin, as jnp.arctan2's derivative
    return _atan2_32(y, x), (x * ty - y * tx) / r2


def _asin_half(s: Array) -> Array:
    """asin(s) for s in [0, 0.5]."""
    z = s * s
    return s + s * z * _poly(z, _ASIN)


@jax.jit
def _acos_poly(x: Array) -> Array:
    ax = jnp.minimum(jnp.abs(x), 1.0)
    big = ax > 0.5
    # acos(a) = 2 asin(sqrt((1 - a) / 2)) above 0.5, pi/2 - asin(a) below; acos(-a) = pi - acos(a)
    s = jnp.where(big, jnp.sqrt(0.5 * (1.0 - ax)), ax)
    p = _asin_half(s)
    a = jnp.where(big, 2.0 * p, np.pi / 2 - p)
    return jnp.where(x < 0.0, np.pi - a, a)


@jax.custom_jvp
def _acos32(x: Array) -> Array:
    return _acos_poly(x)


@_acos32.defjvp
def _acos32_jvp(primals, tangents):
    (x,), (t,) = primals, tangents
    return _acos32(x), -t * jax.lax.rsqrt(1.0 - x * x)  # JAX's rule for acos


def _as_jax(x) -> Array:
    # jnp.array (a copy), not jnp.asarray: under vmap a NumPy array the enclosing jit closes over
    # stays a NumPy value inside the batch tracer, and jax 0.10's custom_jvp batching rejects it
    # ("non-canonical constant"); the copy is a jax value (and costs nothing once compiled).
    return jnp.array(x)


def sincos(x: Array) -> tuple[Array, Array]:
    """(sin(x), cos(x)) [x in rad]; elementwise; one polynomial evaluation for both."""
    x = _as_jax(x)
    return _sincos32(x) if _use_fast(x) else (jnp.sin(x), jnp.cos(x))


def sin(x: Array) -> Array:
    """sin(x) [x in rad]; elementwise."""
    x = _as_jax(x)
    return _sincos32(x)[0] if _use_fast(x) else jnp.sin(x)


def cos(x: Array) -> Array:
    """cos(x) [x in rad]; elementwise."""
    x = _as_jax(x)
    return _sincos32(x)[1] if _use_fast(x) else jnp.cos(x)


def atan2(y: Array, x: Array) -> Array:
    """atan2(y, x) in [-pi, pi] [rad], as jnp.arctan2; broadcasts."""
    dtype = jnp.result_type(y, x)  # a Python float beside float32 stays float32, x64 or not
    if _fast_dtype(dtype):
        y, x = jnp.broadcast_arrays(jnp.array(y, dtype), jnp.array(x, dtype))
        return _atan2_32(y, x)
    return jnp.arctan2(_as_jax(y), _as_jax(x))


def acos(x: Array) -> Array:
    """acos(x) in [0, pi] [rad]; elementwise (the fast path clamps x to [-1, 1])."""
    x = _as_jax(x)
    return _acos32(x) if _use_fast(x) else jnp.arccos(x)
