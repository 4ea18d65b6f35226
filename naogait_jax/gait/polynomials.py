"""Polynomial boundary-value pieces of the trajectories (seed sections 2.3, 2.4).

`solve_poly_bvp` is the general solver (any degree, conditions on value and derivatives at any
times); the trajectories use the closed forms below, which the tests check against it.
"""

from __future__ import annotations

import math

import jax.numpy as jnp

Array = jnp.ndarray


def solve_poly_bvp(times: Array, orders: tuple[int, ...], values: Array) -> Array:
    """Coefficients c (n,) of p(t) = sum_k c_k t^k meeting n conditions p^(order_i)(t_i) = v_i.

    times: (n,) [s]; orders: n static derivative orders; values: (n,). The degree is n - 1.
    Differentiable in times and values; vmap it for a batch.
    """
    n = len(orders)
    times = jnp.asarray(times)
    values = jnp.asarray(values)
    if times.shape != (n,) or values.shape != (n,):
        raise ValueError(f"need {n} times and values, got {times.shape} and {values.shape}")
    k = jnp.arange(n)
    rows = []
    for i, r in enumerate(orders):
        # d^r/dt^r t^k = k!/(k-r)! t^(k-r) for k >= r.
        fall = jnp.asarray([math.perm(int(kk), r) if kk >= r else 0 for kk in range(n)])
        power = jnp.maximum(k - r, 0)
        rows.append(fall * times[i] ** power)
    A = jnp.stack(rows).astype(values.dtype)
    return jnp.linalg.solve(A, values)


def poly_eval(coeffs: Array, t: Array, order: int = 0) -> Array:
    """Value (or derivative of the given order) of sum_k c_k t^k at t."""
    p = coeffs
    for _ in range(order):
        p = p[1:] * jnp.arange(1, p.shape[0], dtype=p.dtype)
    return jnp.polyval(p[::-1], t)


def smoothstep5(s: Array) -> Array:
    """h(s) = 10 s^3 - 15 s^4 + 6 s^5 on s clipped to [0, 1]: rest-to-rest 0 -> 1."""
    s = jnp.clip(s, 0.0, 1.0)
    return s**3 * (10.0 + s * (-15.0 + 6.0 * s))


def swing_height(s: Array, Z1: Array) -> Array:
    """Vertical swing path 64 Z1 s^3 (1 - s)^3 for s in [0, 1], zero outside [m].

    The sixth-order polynomial meeting all seven conditions of seed 2.3: zero height, velocity and
    acceleration at lift-off and touchdown, and Z1 at mid-swing.
    """
    s = jnp.clip(s, 0.0, 1.0)
    return 64.0 * Z1 * (s * (1.0 - s)) ** 3


CRUISE_BLEND = 0.2
"""Fraction of the swing that the "cruise" profile spends reaching its cruise speed, and again
leaving it: the speed peaks at 1 / (1 - CRUISE_BLEND) = 1.25 times the mean (a quintic's 1.875)."""


def _ramp_area(u: Array) -> Array:
    """Integral of smoothstep5 from 0 to u, smoothstep5 being 0 below 0 and 1 above 1."""
    c = jnp.clip(u, 0.0, 1.0)
    return jnp.where(u < 1.0, c**4 * (2.5 + c * (-3.0 + c)), u - 0.5)


def swing_progress(s: Array, profile: str = "seed") -> Array:
    """Horizontal swing progress sigma(s) in [0, 1] for s in [0, 1].

    "seed": two quintic halves, each rest-to-rest (the foot stops at mid-swing, as seed 2.3
    writes it); "smooth": one rest-to-rest quintic; "cruise": rest-to-rest at a constant speed
    between a smoothstep5 rise and fall of the speed over CRUISE_BLEND of the swing each (the
    S-curve of a trapezoidal speed profile; zero speed and acceleration at both ends). Cruising
    lowers the peak foot speed, so the joints' speed limit allows faster walking.
    """
    s = jnp.clip(s, 0.0, 1.0)
    if profile == "seed":
        # 0.5 h(2s) on the first half, 0.5 + 0.5 h(2s - 1) on the second: one h evaluated.
        second = jnp.where(s < 0.5, 0.0, 1.0)
        return 0.5 * (smoothstep5(2.0 * s - second) + second)
    if profile == "smooth":
        return smoothstep5(s)
    if profile == "cruise":
        # The speed is v_peak (h(s/b) - h((s - 1 + b)/b)), so sigma is the ramp areas' difference.
        b = CRUISE_BLEND
        return (_ramp_area(s / b) - _ramp_area((s - 1.0 + b) / b)) * (b / (1.0 - b))
    raise ValueError(f"swing profile must be 'seed', 'smooth' or 'cruise', got {profile!r}")


def quintic_hermite(t: Array, t0: Array, t1: Array, p0, v0, a0, p1, v1, a1) -> Array:
    """Quintic on [t0, t1] from (p0, v0, a0) to (p1, v1, a1), evaluated at t (not clipped)."""
    coeffs = quintic_hermite_coefficients(t1 - t0, p0, v0, a0, p1, v1, a1)
    return _horner(coeffs, (t - t0) / (t1 - t0))


def quintic_hermite_coefficients(D: Array, p0, v0, a0, p1, v1, a1) -> tuple[Array, ...]:
    """Coefficients (c0 .. c5) of `quintic_hermite` in the local time s = (t - t0) / D:
    p = sum_k c_k s^k. Written with p1 - p0 so that the cubic to quintic terms do not cancel."""
    dp, V0, V1, A0, A1 = p1 - p0, D * v0, D * v1, D * D * a0, D * D * a1
    c3 = 10.0 * dp - 6.0 * V0 - 4.0 * V1 - 1.5 * A0 + 0.5 * A1
    c4 = -15.0 * dp + 8.0 * V0 + 7.0 * V1 + 1.5 * A0 - A1
    c5 = 6.0 * dp - 3.0 * V0 - 3.0 * V1 - 0.5 * A0 + 0.5 * A1
    return p0, V0, 0.5 * A0, c3, c4, c5


def _horner(coeffs, s: Array) -> Array:
    """sum_k coeffs[k] s^k (lowest coefficient first)."""
    p = coeffs[-1]
    for c in coeffs[-2::-1]:
        p = p * s + c
    return p


def piece_index(starts: Array, t: Array) -> Array:
    """int32 index of the piece t lies in, for pieces beginning at the increasing times
    `starts` (n,): how many starts after the first t has passed (0 before the first). A compare
    and a sum, faster here than searchsorted's loop; int32 whatever the x64 setting (mixed index
    widths break the gradient's scatter)."""
    return jnp.sum(starts[1:] <= t, dtype=jnp.int32)


def piecewise_quintic(
    t: Array, knot_t: Array, knot_p: Array, knot_v: Array, knot_a: Array | None = None
) -> Array:
    """C2 piecewise quintic through knots (time, position, velocity, acceleration).

    knot_t: (n,) increasing [s]; knot_p, knot_v, knot_a: (n,) (knot_a None: zero accelerations).
    Held constant outside [t_0, t_{n-1}].
    """
    if knot_a is None:
        knot_a = jnp.zeros_like(knot_p)
    # Each piece's polynomial in its local time, and 1 / its length, depend on the knots alone:
    # under a vmap over t they are computed once, and a sample costs a lookup and a Horner sum
    # (no division; the pieces a sample never selects, of zero length, are kept finite).
    t0, D = knot_t[:-1], knot_t[1:] - knot_t[:-1]
    inv_D = 1.0 / jnp.where(D > 0.0, D, 1.0)
    cs = quintic_hermite_coefficients(
        D, knot_p[:-1], knot_v[:-1], knot_a[:-1], knot_p[1:], knot_v[1:], knot_a[1:]
    )
    i = piece_index(t0, t)
    s = (jnp.clip(t, knot_t[0], knot_t[-1]) - t0[i]) * inv_D[i]
    return _horner([c[i] for c in cs], s)


def catmull_rom_velocities(knot_t: Array, knot_p: Array) -> Array:
    """Knot velocities (n,): (p_{i+1} - p_{i-1}) / (t_{i+1} - t_{i-1}) inside, 0 at both ends."""
    inner = (knot_p[2:] - knot_p[:-2]) / (knot_t[2:] - knot_t[:-2])
    zero = jnp.zeros((1,), knot_p.dtype)
    return jnp.concatenate([zero, inner, zero])


def divided_difference_accelerations(knot_t: Array, knot_p: Array) -> Array:
    """Knot accelerations (n,): the second divided difference of the neighbours inside, 0 at the
    ends. With `catmull_rom_velocities` this gives the curvature a smooth curve through the knots
    would have, so a sway turns at its peaks instead of coasting through them."""
    left = (knot_p[1:-1] - knot_p[:-2]) / (knot_t[1:-1] - knot_t[:-2])
    right = (knot_p[2:] - knot_p[1:-1]) / (knot_t[2:] - knot_t[1:-1])
    inner = 2.0 * (right - left) / (knot_t[2:] - knot_t[:-2])
    zero = jnp.zeros((1,), knot_p.dtype)
    return jnp.concatenate([zero, inner, zero])


__all__ = [
    "CRUISE_BLEND",
    "divided_difference_accelerations",
    "solve_poly_bvp",
    "poly_eval",
    "smoothstep5",
    "swing_height",
    "swing_progress",
    "quintic_hermite",
    "quintic_hermite_coefficients",
    "piece_index",
    "piecewise_quintic",
    "catmull_rom_velocities",
]
