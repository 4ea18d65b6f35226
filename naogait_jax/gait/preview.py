"""The hip's horizontal path planned from a ZMP reference on the linear inverted pendulum.

`GaitConfig(hip_path="preview")`: the ZMP reference steps from sole to sole (a linear shift in
every double support, and at the start and the stop of the walk), and the hip follows the exact
solution of the linear inverted pendulum (LIPM, the cart-table model of Kajita et al., ICRA 2003)
x - x''/w^2 = p(t), w = sqrt(g / z_c), that is bounded over the whole walk. For a piecewise-linear
p the solution is closed-form (docs/gait_model.md, "Preview hip path"):

    x(t) = p(t) + sum_j (dm_j / 2w) exp(-w |t - tau_j|),

dm_j the change of p's slope at its knot tau_j: the hip anticipates every shift of the ZMP by
exp(-w |t - tau_j|), which is what a preview controller with an infinite preview converges to.
The path is a sum over the reference's ramps, so one sample costs a few exponentials: no scan,
no knots per sample, jit / vmap / grad-able. `lipm_ramps` builds the reference of one gait,
`lipm_position` evaluates the path at one time.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from naogait_jax.gait import robot
from naogait_jax.gait.polynomials import piece_index

Array = jnp.ndarray


class LipmRamps(NamedTuple):
    """The ZMP reference of one gait as linear ramps: p(t) = p0 + sum_i dp_i r((t - a_i)/D_i),
    r(u) = clip(u, 0, 1), and the pendulum's constants. R = 2 n + 3 ramps (static)."""

    p0: Array  # (2,) reference at the start (x, y) [m]
    a: Array  # (R,) ramp starts [s]
    D: Array  # (R,) ramp durations [s], > 0
    dp: Array  # (R, 2) ramp heights (x, y) [m]
    omega: Array  # () sqrt(g / z_c) [1/s]
    rest: Array  # (2, 2) rows: coefficients of exp(-w t) and exp(-w (t_end - t)), per axis [m]
    t_end: Array  # () [s]


def _ramp_response(s: Array, D: Array, omega: Array) -> Array:
    """Bounded LIPM response to one unit ramp of duration D starting at s = 0, at local time s.

    r(s/D) + (exp(-w|s|) - exp(-w|s - D|)) / (2 w D). Every kink takes its right-hand branch
    (s >= knot), the ramp and the exponentials alike, so that forward-mode derivatives at a knot
    (sample times fall on them) are the one-sided ones of the same side: the sum is C2 there.
    """
    right = lambda u: jnp.where(u >= 0.0, jnp.exp(-omega * u), jnp.exp(omega * u))
    ramp = jnp.where(s < D, jnp.where(s >= 0.0, s / D, 0.0), 1.0)
    return ramp + (right(s) - right(s - D)) / (2.0 * omega * D)


def _ramps_sum(t: Array, p0: Array, a: Array, D: Array, dp: Array, omega: Array) -> Array:
    """(2,) the bounded LIPM path of the ramp reference at time t (no rest terms)."""
    resp = _ramp_response(t - a, D, omega)  # (R,)
    return p0 + jnp.sum(resp[:, None] * dp, axis=0)


def _ramps_velocity(t: Array, a: Array, D: Array, dp: Array, omega: Array) -> Array:
    """(2,) time derivative of `_ramps_sum` at t, by its closed form (for the rest terms)."""
    s = t - a
    dright = lambda u: jnp.where(u >= 0.0, -omega * jnp.exp(-omega * u), omega * jnp.exp(omega * u))
    dramp = jnp.where((s >= 0.0) & (s < D), 1.0 / D, 0.0)
    dresp = dramp + (dright(s) - dright(s - D)) / (2.0 * omega * D)
    return jnp.sum(dresp[:, None] * dp, axis=0)


def lipm_omega(Z2: Array, gravity: float) -> Array:
    """() w = sqrt(g / z_c) [1/s] of the pendulum at hip-to-ankle height Z2 [m]."""
    return jnp.sqrt(gravity / (robot.FOOT_HEIGHT + Z2 + robot.COM_ABOVE_HIP))


def lipm_ramps(
    step_start: Array,
    T: Array,
    T1: Array,
    t_end: Array,
    swing_x1: Array,
    Y: Array,
    Y1: Array,
    Z2: Array,
    config,
) -> LipmRamps:
    """The ZMP reference and pendulum of one gait (docs/gait_model.md, "Preview hip path").

    step_start (n+1,) t_k [s]; T, T1, t_end () [s]; swing_x1 (n+1,) footholds [m]; Y () the
    reference's peak-to-peak lateral shift [m] (in single support it is Y/2 towards the stance
    side); Y1 () its forward travel within the stance sole over a single support [m] (from Y1/2
    behind the sole centre to Y1/2 ahead); Z2 () hip height [m]; config: GaitConfig (static).
    """
    dtype = T.dtype
    n = config.n_steps
    sole_dx = float(robot.sole_center("left")[0])
    sigma = jnp.asarray(np.where(np.arange(1, n + 2) % 2 == 1, 1.0, -1.0), dtype)  # left stance
    # Stance foot of step k (k = 1..n+1): both feet start at 0; then the foot that landed last.
    stance_x = jnp.concatenate([jnp.zeros((1,), dtype), swing_x1[:n]]) + sole_dx
    zero = jnp.zeros((), dtype)
    half = 0.5 * Y1
    p0 = jnp.stack([zero, zero])  # standing: the pendulum over the ankles
    # Start: the reference moves from between the ankles onto the first stance sole in the start
    # phase's second half; each single support rolls it forward by Y1 within the sole; each double
    # support moves it to the next stance sole; the stop moves it back between the ankles in the
    # first half of the stop phase. (Standing over the ankles, not the sole centres: 30 mm ahead,
    # a hip at stand_height would stretch the legs out of reach.)
    d_start = 0.5 * config.start_duration
    d_stop = 0.5 * config.stop_duration
    first = jnp.stack([stance_x[0] - half, sigma[0] * 0.5 * Y])
    roll = jnp.broadcast_to(jnp.stack([Y1, zero]), (n + 1, 2))
    ds = jnp.stack(
        [(stance_x[1:] - half) - (stance_x[:-1] + half), -(sigma[:-1]) * Y], axis=-1
    )  # (n, 2)
    last = jnp.stack([-half - sole_dx, -sigma[n] * 0.5 * Y])
    a = jnp.concatenate(
        [
            (step_start[0] - d_start)[None],
            step_start,
            step_start[:n] + T1,
            (step_start[n] + T1)[None],
        ]
    )
    D = jnp.concatenate(
        [
            jnp.full((1,), d_start, dtype),
            jnp.broadcast_to(T1, (n + 1,)),
            jnp.broadcast_to(T - T1, (n,)),
            jnp.full((1,), d_stop, dtype),
        ]
    )
    dp = jnp.concatenate([first[None], roll, ds, last[None]])
    omega = lipm_omega(Z2, config.gravity)
    # The bounded solution is not quite at rest at the walk's ends (the first and last shifts
    # leak exp(-w d) there); a exp(-w t) + b exp(-w (t_end - t)), which moves the hip but not its
    # ZMP, sets both ends' velocities to zero exactly.
    v0 = _ramps_velocity(zero, a, D, dp, omega)
    v1 = _ramps_velocity(t_end, a, D, dp, omega)
    E = jnp.exp(-omega * t_end)
    c_start = (v0 - E * v1) / (omega * (1.0 - E * E))
    c_end = E * c_start - v1 / omega
    return LipmRamps(p0, a, D, dp, omega, jnp.stack([c_start, c_end]), t_end)


def _held(t: Array, t0, t1) -> Array:
    """t clipped to [t0, t1], with derivative 1 at both ends (jnp.clip's is 1/2 there, and the
    walk's first and last samples fall on them)."""
    return jnp.where(t > t1, t1, jnp.where(t < t0, t0, t))


def lipm_position(lr: LipmRamps, t: Array) -> Array:
    """(2,) hip (x, y) at time t [s]: the bounded LIPM path of the ramps, at rest at both ends
    and held there outside [0, t_end] (the rest terms grow without bound beyond them)."""
    t = _held(t, 0.0, lr.t_end)
    w = lr.omega
    rest = lr.rest[0] * jnp.exp(-w * t) + lr.rest[1] * jnp.exp(-w * (lr.t_end - t))
    return _ramps_sum(t, lr.p0, lr.a, lr.D, lr.dp, w) + rest


def zmp_reference(lr: LipmRamps, t: Array) -> Array:
    """(2,) the ZMP reference p(t) [m] the path was planned from (the pendulum's exact ZMP)."""
    s = t - lr.a
    ramp = jnp.where(s < lr.D, jnp.where(s >= 0.0, s / lr.D, 0.0), 1.0)
    return lr.p0 + jnp.sum(ramp[:, None] * lr.dp, axis=0)


class LipmCorrection(NamedTuple):
    """A correction of the hip's (x, y) path: the bounded LIPM response to a piecewise-linear
    reference u through K knots, stored per knot so that a sample evaluates one segment:
    on [t_i, t_i+1), c(t) = u_i + m_i s + A_i cosh(w s) + B_i sinh(w s), s = t - t_i."""

    t: Array  # (K,) knots [s], increasing
    u: Array  # (K, 2) reference at the knots [m]
    m: Array  # (K, 2) its slope on the segment from each knot (0 on the last) [m/s]
    A: Array  # (K, 2) [m]
    B: Array  # (K, 2) [m]
    omega: Array  # () [1/s]


def _decayed_sums(decay: Array, x: Array) -> Array:
    """(K, 2) y_i = decay_i y_{i-1} + x_i (y_{-1} = 0), by an associative scan (no loop)."""
    combine = lambda l, r: (l[0] * r[0], r[0][:, None] * l[1] + r[1])
    return jax.lax.associative_scan(combine, (decay, x))[1]


def lipm_correction(t: Array, u: Array, omega: Array) -> LipmCorrection:
    """The bounded LIPM path c - c''/w^2 = u of a piecewise-linear reference u (K, 2) through
    knots t (K,) [s] (held constant outside them), at rest at the first and the last knot.

    Its knot values come from two exponentially decayed sums of the slope changes dm_j:
    c(t_i) = u_i + (F_i + G_i) / 2w with F_i = sum_{j <= i} dm_j exp(-w (t_i - t_j)) and
    G_i = sum_{j > i} dm_j exp(-w (t_j - t_i)), each a first-order linear recursion.
    """
    dt = t[1:] - t[:-1]
    m = jnp.concatenate([(u[1:] - u[:-1]) / dt[:, None], jnp.zeros_like(u[:1])])
    dm = m - jnp.concatenate([jnp.zeros_like(m[:1]), m[:-1]])
    e = jnp.exp(-omega * dt)  # (K-1,)
    zero = jnp.zeros_like(e[:1])
    F = _decayed_sums(jnp.concatenate([zero, e]), dm)
    # G_i + dm_i is the same recursion run backwards.
    G = _decayed_sums(jnp.concatenate([zero, e[::-1]]), dm[::-1])[::-1] - dm
    value = u + (F + G) / (2.0 * omega)
    slope = m + 0.5 * (G - F)  # right-hand derivative at each knot
    # At rest at both ends: add a exp(-w (t - t_0)) + b exp(-w (t_K - t)) (it leaves c - c''/w^2).
    v0, v1 = slope[0], slope[-1]
    E = jnp.exp(-omega * (t[-1] - t[0]))
    a = (v0 - E * v1) / (omega * (1.0 - E * E))
    b = E * a - v1 / omega
    ea = jnp.exp(-omega * (t - t[0]))[:, None]
    eb = jnp.exp(-omega * (t[-1] - t))[:, None]
    value = value + a * ea + b * eb
    slope = slope - omega * a * ea + omega * b * eb
    return LipmCorrection(t, u, m, value - u, (slope - m) / omega, omega)


def correction_position(c: LipmCorrection, t: Array) -> Array:
    """(2,) the correction's (x, y) at time t [s], held outside its first and last knots."""
    t = _held(t, c.t[0], c.t[-1])
    i = piece_index(c.t, t)
    s = t - c.t[i]
    ws = c.omega * s
    return c.u[i] + c.m[i] * s + c.A[i] * jnp.cosh(ws) + c.B[i] * jnp.sinh(ws)
