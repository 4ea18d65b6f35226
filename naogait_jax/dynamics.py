"""Joint torques of the walking robot by rigid-body inverse dynamics (docs/gait_model.md).

For a base foot b, each joint's torque is the moment about its axis that the bodies it carries
need: for joints between b and the torso, the bodies on the torso side; for the other leg, the
bodies on its foot side. The walk's torque blends the two bases by the left-foot load share,
which is exactly the solution that splits the ground wrench in that ratio. One time sample.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from naogait_jax import robot
from naogait_jax.kinematics import (
    _BODY_COMS_LOCAL,
    _BODY_INERTIAS,
    BODY_MASSES,
    BodyMotion,
    chain_motion,
)
from naogait_jax.small_linalg import s_mul, t_add, t_cross, t_dot, t_mtv, t_mv, t_scale, t_sub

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
    (BODY_NAMES order, 3-tuples of scalars [m], [m/s^2]) and the 12 joint torques [N m]."""

    com: list
    com_acc: list
    tau: list


def walk_dynamics(q12, qd12, qdd12, torso_pos, torso_acc, load_left, gravity: float = 9.81):
    """`body_motion` and `joint_torques` in one pass, for the planner (one instant).

    Arguments as `kinematics.body_motion`, plus load_left () and gravity [m/s^2]. Each link's
    wrench is computed inside the chain's loop (`kinematics.chain_motion`), so XLA computes it
    once; only the sums over bodies are left outside. Returns `WalkDynamics`.
    """
    dtype = jnp.result_type(q12, qd12, qdd12, torso_pos, float)
    consts = (jnp.asarray(_LINK_MASSES, dtype), jnp.asarray(_LINK_DIAGS, dtype))

    def link_wrench(mo, c):
        diag = tuple(c[1][i] for i in range(3))
        return _wrench(c[0], diag, mo.R, mo.com, mo.com_acc, mo.omega, mo.alpha, gravity)

    legs, wrenches = chain_motion(q12, qd12, qdd12, torso_pos, torso_acc, link_wrench, consts)
    torso_pos = tuple(jnp.asarray(torso_pos, dtype))
    torso_acc = tuple(jnp.asarray(torso_acc, dtype))
    com0 = t_add(torso_pos, tuple(float(x) for x in _BODY_COMS_LOCAL[0]))
    eye = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
    zero = (0.0, 0.0, 0.0)
    torso = (float(BODY_MASSES[0]), tuple(float(x) for x in _BODY_INERTIAS[0]))
    f0, m0 = _wrench(*torso, eye, com0, torso_acc, zero, zero, gravity)
    link = lambda tree, j: jax.tree.map(lambda x: x[j], tree)  # link j of a stacked leg
    F, M, com, com_acc, p, z = [f0], [m0], [com0], [torso_acc], [], []
    for leg, (f, m) in zip(legs, wrenches, strict=True):
        for j in range(6):
            mo = link(leg, j)
            F.append(link(f, j))
            M.append(link(m, j))
            com.append(mo.com)
            com_acc.append(mo.com_acc)
            p.append(mo.p)
            z.append(mo.z)
    return WalkDynamics(com, com_acc, _torques(F, M, p, z, jnp.asarray(load_left, dtype)))
