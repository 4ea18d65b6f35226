"""Multibody ZMP (seed section 2.1) and the support polygon of flat feet.

All functions are for one time sample; vmap over samples and gaits.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from naogait_jax.gait import robot

Array = jnp.ndarray


def multibody_zmp(masses: Array, com_pos: Array, com_acc: Array, gravity: float = 9.81) -> Array:
    """Zero-moment point of a system of point masses on the ground plane z = 0, seed 2.1.

    masses: (..., B) [kg]; com_pos, com_acc: (..., B, 3) body centres of mass [m] and their
    accelerations [m/s^2], world frame. Returns (..., 2) ZMP (x, y) [m]:
    x_zmp = (sum m (zdd + g) x - sum m xdd z) / sum m (zdd + g), and likewise y.
    """
    com_pos = jnp.asarray(com_pos)
    com_acc = jnp.asarray(com_acc)
    m = jnp.broadcast_to(jnp.asarray(masses), com_pos.shape[:-1])
    # Body sums term by term (they fuse on the CPU, unlike a reduce over a small axis).
    bodies = range(com_pos.shape[-2])
    vecs = lambda a: [tuple(a[..., b, i] for i in range(3)) for b in bodies]
    x, y = multibody_zmp_tuples([m[..., b] for b in bodies], vecs(com_pos), vecs(com_acc), gravity)
    return jnp.stack([x, y], axis=-1)


def zmp_sums_add(sums, mass, com, com_acc, gravity: float = 9.81):
    """Add one body to the ZMP's running sums (den, num_x, num_y), tuple values: den = sum
    m (zdd + g), num_x = sum m (zdd + g) x - m xdd z, likewise num_y. Start from (0, 0, 0)."""
    den, num_x, num_y = sums
    w = mass * (com_acc[2] + gravity)
    return (
        den + w,
        num_x + w * com[0] - mass * com_acc[0] * com[2],
        num_y + w * com[1] - mass * com_acc[1] * com[2],
    )


def multibody_zmp_tuples(masses, com_pos, com_acc, gravity: float = 9.81):
    """`multibody_zmp` on tuple values: masses a sequence of B floats [kg], com_pos and com_acc
    B 3-tuples of scalars [m, m/s^2]. Returns the ZMP (x, y) as a 2-tuple [m]."""
    sums = (0.0, 0.0, 0.0)
    for m, c, a in zip(masses, com_pos, com_acc, strict=True):
        sums = zmp_sums_add(sums, m, c, a, gravity)
    den, num_x, num_y = sums
    return num_x / den, num_y / den


def sole_center_xy(ankle: Array, side: str) -> Array:
    """(2,) ground-plane sole centre of a flat foot whose ankle is at (3,) `ankle` [m]."""
    return ankle[:2] + jnp.asarray(robot.sole_center(side)[:2], ankle.dtype)


def sole_corners(center_xy: Array) -> Array:
    """(4, 2) corners of a flat, unrotated sole centred at (2,) `center_xy`, counter-clockwise."""
    hx, hy = 0.5 * robot.SOLE_LENGTH, 0.5 * robot.SOLE_WIDTH
    d = jnp.asarray(np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]]), center_xy.dtype)
    return center_xy[None, :] + d


def rectangle_signed_distance(p: Array, center_xy: Array) -> Array:
    """Signed distance [m] of point p (2,) to the sole rectangle's boundary, positive inside."""
    half = jnp.asarray([0.5 * robot.SOLE_LENGTH, 0.5 * robot.SOLE_WIDTH], p.dtype)
    d = jnp.abs(p - center_xy) - half
    outside = jnp.sqrt(jnp.sum(jnp.maximum(d, 0.0) ** 2) + 1e-18)
    inside = jnp.minimum(jnp.max(d), 0.0)
    return jnp.where(jnp.max(d) > 0.0, -outside, -inside)


def _support_value(n: Array, c_a: Array, c_b: Array) -> Array:
    # Support function of (sole rectangle) + segment [c_a, c_b], for unit directions n (..., 2).
    half = jnp.asarray([0.5 * robot.SOLE_LENGTH, 0.5 * robot.SOLE_WIDTH], n.dtype)
    h_rect = jnp.sum(half * jnp.abs(n), -1)
    return h_rect + jnp.maximum(jnp.sum(n * c_a, -1), jnp.sum(n * c_b, -1))


def _unit(v: Array) -> Array:
    return v / jnp.sqrt(jnp.sum(v * v, -1, keepdims=True) + 1e-18)


def support_signed_distance(p: Array, left_xy: Array, right_xy: Array, contact: Array) -> Array:
    """Signed distance [m] of the ZMP p (2,) to the support polygon's boundary, positive inside.

    left_xy, right_xy: (2,) sole centres; contact: (2,) bool (left, right). One foot down: its
    sole rectangle; both (or, which a walk never has, neither): the convex hull of both soles.

    The polygon is a sole rectangle swept along the segment between the two centres (the same
    centre twice for one foot), so its support function h is closed-form. For a convex set,
    sd(p) = -max over unit n of (n.p - h(n)), and the maximum is attained at an edge normal
    (inside, or outside next to an edge) or at the direction from the nearest vertex to p
    (outside next to a vertex). Evaluating exactly those candidates gives the exact Euclidean
    signed distance with static shapes and no hull construction.
    """
    only_left = contact[0] & ~contact[1]
    only_right = contact[1] & ~contact[0]
    c_a = jnp.where(only_right, right_xy, left_xy)
    c_b = jnp.where(only_left, left_xy, right_xy)
    d = c_b - c_a
    axes = jnp.asarray([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]], p.dtype)
    # With one foot down d = 0; any unit vector is a harmless extra candidate there.
    far = jnp.sum(d * d) > 1e-12
    perp = _unit(jnp.where(far, jnp.stack([-d[1], d[0]]), jnp.asarray([1.0, 0.0], p.dtype)))
    corners = jnp.concatenate([sole_corners(c_a), sole_corners(c_b)])  # (8, 2)
    normals = jnp.concatenate([axes, perp[None], -perp[None], _unit(p[None] - corners)])
    g = jnp.sum(normals * p, -1) - _support_value(normals, c_a, c_b)
    return -jnp.max(g)
