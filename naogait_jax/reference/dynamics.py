"""NumPy float64 ZMP, support polygon and inverse dynamics for `naogait_jax.reference.gait`.

Independent of the JAX modules; written from `docs/gait_model.md`. Shapes: K samples,
13 bodies (`reference_kinematics.BODY_NAMES`), 12 joints (`robot.JOINTS`).
"""

from __future__ import annotations

import numpy as np

from naogait_jax.gait import robot
from naogait_jax.reference.kinematics import (
    BODY_INERTIAS,
    BODY_MASSES,
    SIDE_BODY_SLICE,
    SIDE_JOINT_SLICE,
)


def zmp(com: np.ndarray, com_acc: np.ndarray, gravity: float, masses=BODY_MASSES) -> np.ndarray:
    """The seed's multi-body ZMP on the ground z = 0.

    com, com_acc (..., B, 3) [m, m/s^2], masses (B,) [kg] -> (..., 2) [m]:
    x = (sum m (zdd + g) x - sum m xdd z) / sum m (zdd + g), the same for y.
    """
    w = masses * (com_acc[..., 2] + gravity)  # (..., B) vertical "weights"
    den = w.sum(-1)
    num = np.einsum("...b,...bc->...c", w, com[..., :2]) - np.einsum(
        "b,...bc,...b->...c", masses, com_acc[..., :2], com[..., 2]
    )
    return num / den[..., None]


# --- support polygon ------------------------------------------------------------------------------
def convex_hull(points: np.ndarray) -> np.ndarray:
    """Andrew's monotone chain. points (P, 2) -> hull vertices (V, 2), counter-clockwise."""
    pts = sorted({(float(x), float(y)) for x, y in points})
    if len(pts) <= 2:
        return np.array(pts)

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower: list = []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    upper: list = []
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return np.array(lower[:-1] + upper[:-1])


def signed_distance(points: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Signed distance of points (M, 2) to a convex CCW polygon (V, 2) [m]; positive inside.

    Inside: the smallest distance to an edge line; outside: minus the distance to the polygon.
    """
    a = poly
    e = np.roll(poly, -1, axis=0) - a  # (V, 2) edges
    elen = np.linalg.norm(e, axis=-1)
    rel = points[:, None, :] - a[None]  # (M, V, 2)
    # Left normal of a CCW edge points inwards.
    d_line = (rel[..., 1] * e[:, 0] - rel[..., 0] * e[:, 1]) / elen
    u = np.clip((rel * e).sum(-1) / elen**2, 0.0, 1.0)
    d_seg = np.linalg.norm(rel - u[..., None] * e, axis=-1).min(-1)
    inside = np.all(d_line >= 0.0, axis=-1)
    return np.where(inside, d_line.min(-1), -d_seg)


def sole_corners(ankle_xy: np.ndarray, side: str) -> np.ndarray:
    """(4, 2) ground corners of a flat sole whose ankle is at ankle_xy (2,) [m]."""
    c = ankle_xy + robot.sole_center(side)[:2]
    hx, hy = robot.SOLE_LENGTH / 2.0, robot.SOLE_WIDTH / 2.0
    return c + np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])


def support_margin(
    point: np.ndarray, left_xy: np.ndarray, right_xy: np.ndarray, contact: np.ndarray
) -> np.ndarray:
    """Signed distance [m] of point (K, 2) to the support polygon, positive inside.

    left_xy, right_xy (K, 2): ankle ground positions; contact (K, 2) bool (left, right).
    The feet in contact do not move within a phase, so the polygon is built once per distinct
    support configuration and the distance is vectorised over that configuration's samples.
    """
    key = np.concatenate(
        [contact.astype(float), left_xy * contact[:, :1], right_xy * contact[:, 1:]], -1
    )
    _, first, inverse = np.unique(np.round(key, 9), axis=0, return_index=True, return_inverse=True)
    inverse = inverse.ravel()
    out = np.full(point.shape[0], -np.inf)  # no foot down: nothing supports the robot
    for g, i in enumerate(first):
        corners = []
        if contact[i, 0]:
            corners.append(sole_corners(left_xy[i], "left"))
        if contact[i, 1]:
            corners.append(sole_corners(right_xy[i], "right"))
        if not corners:
            continue
        poly = convex_hull(np.concatenate(corners))
        sel = inverse == g
        out[sel] = signed_distance(point[sel], poly)
    return out


# --- inverse dynamics -------------------------------------------------------------------------
def body_wrenches(
    com_acc: np.ndarray,
    rot: np.ndarray,
    omega: np.ndarray,
    alpha: np.ndarray,
    gravity: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Gravito-inertial wrenches of the bodies: F = m (a - g_vec), N = I alpha + w x I w.

    com_acc, omega, alpha (..., 13, 3) [m/s^2, rad/s, rad/s^2], rot (..., 13, 3, 3) ->
    F (..., 13, 3) [N], N (..., 13, 3) [N m] (world frame, about each CoM).
    """
    force = BODY_MASSES[:, None] * (com_acc + np.array([0.0, 0.0, gravity]))
    inertia = (rot * BODY_INERTIAS[:, None, :]) @ np.swapaxes(rot, -1, -2)  # R diag(I) R^T
    i_w = np.einsum("...ab,...b->...a", inertia, omega)
    moment = np.einsum("...ab,...b->...a", inertia, alpha) + np.cross(omega, i_w)
    return force, moment


def joint_torques(
    com: np.ndarray,
    force: np.ndarray,
    moment: np.ndarray,
    joint_pos: np.ndarray,
    joint_axis: np.ndarray,
    lam: np.ndarray,
) -> np.ndarray:
    """Load-shared joint torques tau (..., 12) [N m] (MuJoCo sign: acting on the child body).

    Computed as the torques of the tree with known contact wrenches: the left foot carries
    lam times the total gravito-inertial wrench W and the right foot (1 - lam) W; each joint then
    balances the bodies on its foot side together with that foot's contact wrench. This is
    algebraically lam tau(base=left) + (1 - lam) tau(base=right) of the doc (see
    `joint_torques_base` for the doc's literal moment sums; the tests compare the two).

    com, force, moment (..., 13, 3); joint_pos, joint_axis (..., 12, 3); lam (...,).
    """
    ref = com[..., :1, :]  # moments about the torso CoM keep the numbers small
    m_ref = np.cross(com - ref, force) + moment  # (..., 13, 3) about ref
    f_tot, m_tot = force.sum(-2), m_ref.sum(-2)
    tau = []
    for side, share in (("left", lam), ("right", 1.0 - lam)):
        bs, js = SIDE_BODY_SLICE[side], SIDE_JOINT_SLICE[side]
        # Suffix sums over the leg's links: bodies j..5 are on the foot side of joint j.
        f_suf = np.flip(np.cumsum(np.flip(force[..., bs, :], -2), -2), -2)
        m_suf = np.flip(np.cumsum(np.flip(m_ref[..., bs, :], -2), -2), -2)
        f_net = f_suf - share[..., None, None] * f_tot[..., None, :]
        m_net = m_suf - share[..., None, None] * m_tot[..., None, :]
        arm = joint_pos[..., js, :] - ref
        m_joint = m_net - np.cross(arm, f_net)  # moment about the joint centre
        tau.append((joint_axis[..., js, :] * m_joint).sum(-1))
    return np.concatenate(tau, -1)


def joint_torques_base(
    com: np.ndarray,
    force: np.ndarray,
    moment: np.ndarray,
    joint_pos: np.ndarray,
    joint_axis: np.ndarray,
    base: str,
) -> np.ndarray:
    """The doc's literal moment sums for one base foot: tau (..., 12) [N m].

    Swing-leg joint j: tau = a_j . sum_{i beyond j} [(c_i - p_j) x F_i + N_i];
    base-leg joint j: tau = -a_j . sum_{i on the torso side of j} [(c_i - p_j) x F_i + N_i].
    """
    tau = np.zeros(joint_pos.shape[:-1])
    for side in ("left", "right"):
        leg_bodies = list(range(13))[SIDE_BODY_SLICE[side]]
        for jj in range(6):
            j = SIDE_JOINT_SLICE[side].start + jj
            beyond = set(leg_bodies[jj:])
            if side == base:
                bodies, sign = [i for i in range(13) if i not in beyond], -1.0
            else:
                bodies, sign = sorted(beyond), 1.0
            p = joint_pos[..., j, :]
            total = np.zeros(p.shape)
            for i in bodies:
                total = total + np.cross(com[..., i, :] - p, force[..., i, :]) + moment[..., i, :]
            tau[..., j] = sign * (joint_axis[..., j, :] * total).sum(-1)
    return tau
