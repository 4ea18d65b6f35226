"""Joint torques of the walking robot by rigid-body inverse dynamics (docs/gait_model.md).

For a base foot b, each joint's torque is the moment about its axis that the bodies it carries
need: for joints between b and the torso, the bodies on the torso side; for the other leg, the
bodies on its foot side. The walk's torque blends the two bases by the left-foot load share,
which is exactly the solution that splits the ground wrench in that ratio. One time sample.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from naogait_jax.gait import robot
from naogait_jax.gait.kinematics import (
    _BODY_COMS_LOCAL,
    _BODY_INERTIAS,
    BODY_MASSES,
    BodyMotion,
    chain_motion,
)
from naogait_jax.gait.small_linalg import s_mul, t_add, t_cross, t_dot, t_mtv, t_mv, t_scale, t_sub
from naogait_jax.gait.zmp import zmp_sums_add

Array = jnp.ndarray


def _inertia_times(R, diag, v):
    """I v for the body inertia I = R diag(diag) R^T (tuple values)."""
    return t_mv(R, tuple(s_mul(d, x) for d, x in zip(diag, t_mtv(R, v), strict=True)))


def _wrench(mass, diag, R, com, com_acc, omega, alpha, gravity):
    """A body's gravito-inertial wrench (tuple values): force F = m (a - g) and its moment
    about the world origin, c x F + I alpha + omega x I omega."""
    f = t_scale(t_add(com_acc, (0.0, 0.0, gravity)), mass)
    n = t_add(_inertia_times(R, diag, alpha), t_cross(omega, _inertia_times(R, diag, omega)))
    return f, t_add(t_cross(com, f), n)


def _torques(F, M, p, z, load_left) -> list:
    """12 torques from the bodies' wrenches F, M (13 tuples each, BODY_NAMES order), the joint
    centres p and world axes z (12 tuples, JOINTS order) and the left foot's load share.

    The bodies beyond joint j of a leg are its links j..5; the bodies on the torso side of a
    base-leg joint are all bodies minus those."""
    total_f, total_m = F[0], M[0]
    for b in range(1, 13):
        total_f, total_m = t_add(total_f, F[b]), t_add(total_m, M[b])
    tau = [0.0] * 12
    for leg, share in ((0, load_left), (1, 1.0 - load_left)):  # share: its weight as the base
        s_m = s_f = (0.0, 0.0, 0.0)
        for j in range(5, -1, -1):  # from the foot up: s_* sums the bodies beyond joint j
            k = 6 * leg + j
            s_m, s_f = t_add(s_m, M[k + 1]), t_add(s_f, F[k + 1])
            free = t_dot(z[k], t_sub(s_m, t_cross(p[k], s_f)))
            base = -t_dot(z[k], t_sub(t_sub(total_m, s_m), t_cross(p[k], t_sub(total_f, s_f))))
            tau[k] = share * base + (1.0 - share) * free
    return tau


def joint_torques(bm: BodyMotion, load_left: Array, gravity: float = 9.81) -> Array:
    """Joint torques (12,) [N m] in `JOINTS` order, MuJoCo's sign convention.

    bm: the bodies' motion (`kinematics.body_motion`); load_left: () share of the ground wrench
    carried by the left foot. Each body's gravito-inertial wrench (force F = m (a - g) and
    moment c x F + I alpha + omega x I omega about the world origin) is summed along each leg
    from the foot up.
    """
    dtype = bm.com.dtype
    vec = lambda x: tuple(x[..., i] for i in range(3))
    F, M = [], []
    for b in range(13):
        R = tuple(vec(bm.frames[b, i, :3]) for i in range(3))
        diag = tuple(float(x) for x in _BODY_INERTIAS[b])
        f, m = _wrench(
            float(BODY_MASSES[b]),
            diag,
            R,
            vec(bm.com[b]),
            vec(bm.com_acc[b]),
            vec(bm.omega[b]),
            vec(bm.alpha[b]),
            gravity,
        )
        F.append(f)
        M.append(m)
    p = [vec(bm.frames[b, :3, 3]) for b in range(1, 13)]
    z = [vec(a) for a in bm.joint_axes]
    return jnp.stack(_torques(F, M, p, z, jnp.asarray(load_left, dtype)))


# Per-link mass and inertia diagonal of both legs, joint-major like kinematics' chain constants.
_LINK_MASSES = np.stack([robot.LINK_MASSES] * 2, axis=1)  # (6, 2)
_LINK_DIAGS = np.stack([robot.LINK_INERTIAS] * 2, axis=1)  # (6, 2, 3)


class WalkDynamics(NamedTuple):
    """One instant of the planner: the 13 bodies' centres of mass and their accelerations
    (BODY_NAMES order, 3-tuples of scalars [m], [m/s^2]), the joint torques (12,) [N m] in
    JOINTS order and the multibody ZMP (x, y) [m] (`zmp.multibody_zmp` of those bodies)."""

    com: list
    com_acc: list
    tau: Array
    zmp: tuple


def walk_dynamics(q12, qd12, qdd12, torso_pos, torso_acc, load_left, gravity: float = 9.81):
    """`body_motion`, `joint_torques` and the multibody ZMP in one pass, for the planner.

    Arguments as `kinematics.body_motion`, plus load_left () and gravity [m/s^2]; one instant.
    Returns `WalkDynamics`. Each link's wrench is computed inside the chain's loop
    (`kinematics.chain_motion`), and so are the sums the torques and the ZMP need, so the loop
    hands out three values a joint instead of every link's wrench and position:

      tau_j = z_j . (L_m - s T_m) + u_j . (L_f - s T_f) - b_j,   u_j = p_j x z_j,
      b_j = z_j . P_m,j + u_j . P_f,j,

    which is `_torques`' sum rearranged: P_j sums the wrenches (F, M) of the leg's links above
    joint j (its suffix from the foot is L - P_j), L is the leg's total, T the whole body's and
    s the leg's share as the base (load_left for the left leg).
    """
    dtype = jnp.result_type(q12, qd12, qdd12, torso_pos, float)
    consts = (jnp.asarray(_LINK_MASSES, dtype), jnp.asarray(_LINK_DIAGS, dtype))
    zero = jnp.zeros_like(jnp.asarray(q12, dtype)[0])
    zero3 = (zero, zero, zero)

    def link(mo, c, acc):
        mass, diag = c[0], tuple(c[1][i] for i in range(3))
        f, m = _wrench(mass, diag, mo.R, mo.com, mo.com_acc, mo.omega, mo.alpha, gravity)
        p_f, p_m, zmp_sums = acc
        u = t_cross(mo.p, mo.z)
        b = t_dot(mo.z, p_m) + t_dot(u, p_f)
        zmp_sums = zmp_sums_add(zmp_sums, mass, mo.com, mo.com_acc, gravity)
        return (u, b), (t_add(p_f, f), t_add(p_m, m), zmp_sums)

    legs, extras, totals = chain_motion(
        q12, qd12, qdd12, torso_pos, torso_acc, link, consts, (zero3, zero3, zero3)
    )
    torso_pos = tuple(jnp.asarray(torso_pos, dtype))
    torso_acc = tuple(jnp.asarray(torso_acc, dtype))
    com0 = t_add(torso_pos, tuple(float(x) for x in _BODY_COMS_LOCAL[0]))
    eye = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
    zero_v = (0.0, 0.0, 0.0)
    m_torso = float(BODY_MASSES[0])
    torso = (m_torso, tuple(float(x) for x in _BODY_INERTIAS[0]))
    f0, m0 = _wrench(*torso, eye, com0, torso_acc, zero_v, zero_v, gravity)
    total_f = t_add(f0, t_add(totals[0][0], totals[1][0]))
    total_m = t_add(m0, t_add(totals[0][1], totals[1][1]))
    zmp_sums = zmp_sums_add((0.0, 0.0, 0.0), m_torso, com0, torso_acc, gravity)
    zmp_sums = tuple(
        a + b + c for a, b, c in zip(zmp_sums, totals[0][2], totals[1][2], strict=True)
    )
    load_left = jnp.asarray(load_left, dtype)
    tau = []
    for leg, share in ((0, load_left), (1, 1.0 - load_left)):
        c_f = t_sub(totals[leg][0], t_scale(total_f, share))
        c_m = t_sub(totals[leg][1], t_scale(total_m, share))
        (u, b), z = extras[leg], legs[leg].z
        tau.append(t_dot(z, c_m) + t_dot(u, c_f) - b)  # (6,): the leg's joints at once
    link_of = lambda leg, name: [tuple(v[j] for v in getattr(legs[leg], name)) for j in range(6)]
    com = [com0, *link_of(0, "com"), *link_of(1, "com")]
    com_acc = [torso_acc, *link_of(0, "com_acc"), *link_of(1, "com_acc")]
    zmp = (zmp_sums[1] / zmp_sums[0], zmp_sums[2] / zmp_sums[0])
    return WalkDynamics(com, com_acc, jnp.concatenate(tau), zmp)
