"""The hip's horizontal path planned from a ZMP reference on the linear inverted pendulum.

`GaitConfig(hip_path="preview")`: the ZMP reference steps from sole to sole (a linear shift in
every double support, and at the start and the stop of the walk), and the hip follows the
linear inverted pendulum (LIPM, the cart-table model of Kajita et al., ICRA 2003)
x - x''/w^2 = p(t), w = sqrt(g / z_c), at rest at both ends of the walk. For a piecewise-linear p
the solution is closed-form (docs/gait_model.md, "Preview hip path"): between two knots of p it
is p + A cosh(w s) + B sinh(w s), and the knots' (A, B) follow from exponentially decayed sums of
p's slope changes, the anticipation that preview control with an unlimited preview converges to.
The same solution, of minus the multibody ZMP's error, corrects the path (`plan.gait_timeline`).
`zmp_reference_knots` builds one gait's reference, `lipm_path` solves the pendulum for a
reference, `lipm_position` evaluates it at one time: one interval's formula a sample, no loops.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from naogait_jax.gait import robot
from naogait_jax.gait.polynomials import piece_index

Array = jnp.ndarray


def lipm_omega(Z2: Array, gravity: float) -> Array:
    """() w = sqrt(g / z_c) [1/s] of the pendulum at hip-to-ankle height Z2 [m]."""
    return jnp.sqrt(gravity / (robot.FOOT_HEIGHT + Z2 + robot.COM_ABOVE_HIP))


def zmp_reference_knots(
    step_start: Array, T1: Array, t_end: Array, swing_x1: Array, Y: Array, Y1: Array, config
) -> tuple[Array, Array]:
    """Knots (times (M,), points (M, 2)) of one gait's ZMP reference, M = 2 n + 6, linear between.

    step_start (n+1,) t_k [s]; T1, t_end () [s]; swing_x1 (n+1,) footholds [m]; Y () the
    reference's peak-to-peak lateral shift [m] (in single support it is Y/2 towards the stance
    side); Y1 () its forward travel within the stance sole over a single support [m] (from Y1/2
    behind the sole centre to Y1/2 ahead); config: GaitConfig (static).

    Standing between the ankles until half the start phase, then onto the first stance sole by
    the first lift-off; each single support rolls it forward by Y1 within the sole; each double
    support takes it to the next stance sole; after the closing step it returns between the
    ankles in the first half of the stop phase. (Over the ankles, not the sole centres: 30 mm
    ahead, a hip at stand_height would stretch the legs beyond their reach.)
    """
    dtype = T1.dtype
    n = config.n_steps
    sole_dx = float(robot.sole_center("left")[0])
    sigma = jnp.asarray(np.where(np.arange(1, n + 2) % 2 == 1, 1.0, -1.0), dtype)  # left stance
    # Stance sole of step k (k = 1..n+1): both feet start at 0; then the foot that landed last.
    centre = jnp.concatenate([jnp.zeros((1,), dtype), swing_x1[:n]]) + sole_dx
    zero = jnp.zeros((1,), dtype)
    still = jnp.zeros((2, 2), dtype)
    # Each single support: (lift-off, touchdown) knots, rolling from c - Y1/2 to c + Y1/2.
    ss_t = jnp.stack([step_start, step_start + T1], axis=1).reshape(-1)
    ss_x = jnp.stack([centre - 0.5 * Y1, centre + 0.5 * Y1], axis=1).reshape(-1)
    ss_y = jnp.repeat(sigma * 0.5 * Y, 2)
    end_x = swing_x1[n]  # the feet side by side
    t = jnp.concatenate(
        [
            zero,
            zero + 0.5 * config.start_duration,
            ss_t,
            step_start[n:] + T1 + 0.5 * config.stop_duration,
            t_end[None],
        ]
    )
    p = jnp.concatenate(
        [
            still,
            jnp.stack([ss_x, ss_y], axis=-1),
            jnp.stack([end_x, end_x])[:, None] * jnp.asarray([[1.0, 0.0]], dtype),
        ]
    )
    return t, p


HOLD_AFTER = 1e-3  # [s] after the last knot, the pendulum path holds still


class LipmPath(NamedTuple):
    """The rest-to-rest pendulum path (x, y) of a piecewise-linear reference u through K knots,
    stored per knot so that a sample evaluates one interval:
    on [t_i, t_i+1), c(t) = u_i + m_i s + a_i exp(w s) + b_i exp(-w s), s = t - t_i.

    One row of `rows` a knot, [u_x, u_y, m_x, m_y, a_x, a_y, b_x, b_y]: a sample gathers one row.
    """

    t: Array  # (K+1,) knots [s], increasing; the last starts the hold
    rows: Array  # (K+1, 8): u [m], its slope from the knot on (0 from the last) [m/s], a, b [m]
    omega: Array  # () [1/s]


def _decayed_sums(decay: Array, x: Array) -> Array:
    """(K, 2) y_i = decay_i y_{i-1} + x_i (y_{-1} = 0), by an associative scan (no loop)."""
    combine = lambda l, r: (l[0] * r[0], r[0][:, None] * l[1] + r[1])
    return jax.lax.associative_scan(combine, (decay, x))[1]


def lipm_path(t: Array, u: Array, omega: Array, hold_after: Array | float = HOLD_AFTER) -> LipmPath:
    """The bounded LIPM path c - c''/w^2 = u of a piecewise-linear reference u (K, 2) through
    knots t (K,) [s] (held constant outside them), at rest at the first and the last knot, and
    held still from `hold_after` [s] after the last (a (K+1)-th knot, whose row has no slope
    and no exponentials: evaluating it needs no clipping of t, which would cost a quarter of a
    gait's scoring under the nested derivatives; the hold's velocity step is ~1e-5 m/s).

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
    A, B = value - u, (slope - m) / omega  # of cosh(w s) and sinh(w s)
    rows = jnp.concatenate([u, m, 0.5 * (A + B), 0.5 * (A - B)], axis=1)
    hold_t = t[-1] + hold_after
    end = _row_position(rows[-1], hold_after, omega)
    hold = jnp.concatenate([end, jnp.zeros((6,), rows.dtype)])
    return LipmPath(jnp.concatenate([t, hold_t[None]]), jnp.concatenate([rows, hold[None]]), omega)


def _row_position(r: Array, s: Array, omega: Array) -> Array:
    """(2,) one knot's interval formula at local time s [s]."""
    e = jnp.exp(omega * s)  # one exponential for both
    return r[0:2] + r[2:4] * s + r[4:6] * e + r[6:8] / e


def _held(t: Array, t0, t1) -> Array:
    """t clipped to [t0, t1], with derivative 1 at both ends (jnp.clip's is 1/2 there, and the
    walk's first and last samples fall on them)."""
    return jnp.where(t > t1, t1, jnp.where(t < t0, t0, t))


def lipm_position(c: LipmPath, t: Array, i: Array | None = None) -> Array:
    """(2,) the path's (x, y) at time t >= its first knot [s] (still after its hold knot).
    i: the interval of t if the caller knows it (int32; a neighbour of it is as good at a
    knot), else found by a search."""
    if i is None:
        i = piece_index(c.t, t)
    return _row_position(c.rows[i], t - c.t[i], c.omega)


def zmp_reference(c: LipmPath, t: Array) -> Array:
    """(2,) the reference u(t) [m] the path was solved for (its cart-table ZMP), at a time t
    between its first and last knot (not the hold's)."""
    t = _held(t, c.t[0], c.t[-2])
    i = piece_index(c.t, t)
    r = c.rows[i]
    return r[0:2] + r[2:4] * (t - c.t[i])
