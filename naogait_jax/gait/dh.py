"""D-H descriptions of the leg: ours, and the seed's Table 3 and section 1.2 as printed.

`leg_fk` (kinematics.py) multiplies joint rotations about NAO's axes directly. The same chain in
modified (Craig) D-H parameters, the convention of the seed's Table 3 headers (alpha_{i-1},
a_{i-1}), is `NAO_DH_TABLE`; `nao_dh_fk` evaluates it and the tests show it equals `leg_fk`.

The seed's Table 3 joins both legs through the hips (rows 1-6 from one foot up, row 7 the hip
separation, rows 8-12 down the other leg) and its section 1.2 prints a closed form for rows 1-6.
`seed_closed_form_fk` is that formula exactly as printed, and `seed_table3_chain` the chain
product of the table's rows; docs/kinematics.md says where they disagree (tests pin it down):
the printed position is the chain's with the two link lengths exchanged, seen in a frame turned
by pi about x, and the printed rotation part is not a rotation matrix.
"""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np

from naogait_jax.gait import robot
from naogait_jax.gait.kinematics import dh_transform

Array = jnp.ndarray
_PI = math.pi


def modified_dh_transform(alpha_prev: Array, a_prev: Array, theta: Array, d: Array) -> Array:
    """(4, 4) modified (Craig) D-H transform Rx(alpha_{i-1}) Tx(a_{i-1}) Rz(theta_i) Tz(d_i)."""
    ca, sa = jnp.cos(alpha_prev), jnp.sin(alpha_prev)
    ct, st = jnp.cos(theta), jnp.sin(theta)
    z, o = jnp.zeros_like(ct), jnp.ones_like(ct)
    return jnp.stack(
        [
            jnp.stack([ct, -st, z, a_prev * o]),
            jnp.stack([st * ca, ct * ca, -sa * o, -sa * d]),
            jnp.stack([st * sa, ct * sa, ca * o, ca * d]),
            jnp.stack([z, z, z, o]),
        ]
    )


def _table(side: str) -> np.ndarray:
    # Columns: alpha_{i-1} [rad], a_{i-1} [m], theta offset [rad], d_i [m]; joint angle q_i is
    # added to the theta offset. Only the HipYawPitch and HipRoll rows differ between legs,
    # because the 45-degree HipYawPitch axis is mirrored.
    s = robot.side_sign(side)
    return np.array(
        [
            [-_PI / 2 - s * _PI / 4, 0.0, -_PI / 2, 0.0],  # HipYawPitch
            [-_PI / 2, 0.0, s * _PI / 4, 0.0],  # HipRoll
            [_PI / 2, 0.0, 0.0, 0.0],  # HipPitch
            [0.0, -robot.THIGH_LENGTH, 0.0, 0.0],  # KneePitch
            [0.0, -robot.TIBIA_LENGTH, 0.0, 0.0],  # AnklePitch
            [-_PI / 2, 0.0, 0.0, 0.0],  # AnkleRoll
        ]
    )


NAO_DH_TABLE = {"left": _table("left"), "right": _table("right")}
"""Modified D-H rows (alpha_{i-1}, a_{i-1}, theta offset, d_i) of each leg, hip to ankle."""


def nao_dh_fk(q: Array, side: str) -> Array:
    """Ankle frame in the torso frame from `NAO_DH_TABLE`: (6,) angles [rad] -> (4, 4).

    Base: translation to the hip joint; tool: Rz(pi) Ry(-pi/2), which turns the last D-H frame
    (z along the AnkleRoll axis) back into the torso-aligned ankle frame.
    """
    s = robot.side_sign(side)
    q = jnp.asarray(q)
    dtype = jnp.result_type(q, float)
    tab = jnp.asarray(NAO_DH_TABLE[side], dtype)
    T = jnp.eye(4, dtype=dtype)
    T = T.at[1, 3].set(s * robot.HIP_OFFSET_Y).at[2, 3].set(-robot.HIP_OFFSET_Z)
    for i in range(6):
        T = T @ modified_dh_transform(tab[i, 0], tab[i, 1], q[i] + tab[i, 2], tab[i, 3])
    tool = jnp.asarray([[0.0, 0.0, 1.0, 0.0], [0.0, -1.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]], dtype)
    tool = jnp.concatenate([tool, jnp.asarray([[0.0, 0.0, 0.0, 1.0]], dtype)])
    return T @ tool


def seed_table3_chain(
    theta: Array, rows: slice = slice(0, 6), convention: str = "modified"
) -> Array:
    """Chain product of the seed's Table 3 rows (default rows 1-6), theta (n,) [rad] -> (4, 4) [m].

    convention "modified" reads the table by its headers (alpha_{i-1}, a_{i-1}); "standard" reads
    the same numbers into the section 1.1 matrix Rz(theta) Tz(d) Tx(a) Rx(alpha).
    """
    tab = robot.SEED_DH_TABLE[rows]
    theta = jnp.asarray(theta)
    if theta.shape != (len(tab),):
        raise ValueError(f"theta must have shape ({len(tab)},), got {theta.shape}")
    T = jnp.eye(4, dtype=jnp.result_type(theta, float))
    for i, (alpha, a, d) in enumerate(tab):
        if convention == "modified":
            T = T @ modified_dh_transform(alpha, a, theta[i], d)
        elif convention == "standard":
            T = T @ dh_transform(theta[i], d, a, alpha)
        else:
            raise ValueError(f"convention must be 'modified' or 'standard', got {convention!r}")
    return T


def seed_closed_form_fk(theta: Array) -> Array:
    """The seed's section 1.2 closed form, exactly as printed: theta (6,) [rad] -> (4, 4) [m].

    C_{11} and S_{11} in the print are read as C_1 and S_1 (theta_11 belongs to the other leg).
    """
    t1, t2, t3, t4, t5, t6 = (theta[i] for i in range(6))
    c1, s1 = jnp.cos(t1), jnp.sin(t1)
    c234, s234 = jnp.cos(t2 + t3 + t4), jnp.sin(t2 + t3 + t4)
    c56, s56 = jnp.cos(t5 + t6), jnp.sin(t5 + t6)
    reach = jnp.cos(t2 + t3) * 0.1029 + jnp.cos(t2) * 0.100
    z, o = jnp.zeros_like(c1), jnp.ones_like(c1)
    return jnp.stack(
        [
            jnp.stack(
                [c1 * c234 * c56 + s1 * s56, -c1 * c234 * s56 + s1 * c56, -c1 * s234, c1 * reach]
            ),
            jnp.stack(
                [-s1 * c234 * c56 + c1 * s56, s1 * c234 * s56 + c1 * c56, -s1 * s234, -s1 * reach]
            ),
            jnp.stack(
                [
                    -s234 * c56,
                    s234 * s56,
                    -c234,
                    -(jnp.sin(t2 + t3) * 0.1029 + jnp.sin(t2) * 0.100),
                ]
            ),
            jnp.stack([z, z, z, o]),
        ]
    )
