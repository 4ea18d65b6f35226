"""NumPy float64 leg kinematics of the NAO for the reference oracle (`naogait_jax.reference.gait`).

Written from `docs/gait_model.md` and `naogait_jax.gait.robot` alone, independently of the JAX
modules. Each leg is the chain

    T_ankle = Tr(hip) R(a0,q0) Rx(q1) Ry(q2) Tr(0,0,-l_t) Ry(q3) Tr(0,0,-l_s) Ry(q4) Rx(q5)

i.e. frame j = frame j-1 * Tr(offset_j) * R(axis_j, q_j), with the axes and offsets of
`robot.joint_axes(side)` / `robot.joint_offsets(side)`. Link j is moved by joint j and its frame
sits at joint j's centre, aligned with the torso at q = 0. All functions broadcast over leading
axes (`...`), the way MATLAB code works on whole time series at once.
"""

from __future__ import annotations

import numpy as np

from naogait_jax.gait import robot

LT = robot.THIGH_LENGTH  # thigh [m]
LS = robot.TIBIA_LENGTH  # shank [m]
REACH_MAX = LT + LS  # stretched hip-ankle distance [m]
REACH_MIN = abs(LT - LS)  # fully folded hip-ankle distance [m] (geometric, knee = pi)

BODY_NAMES: tuple[str, ...] = ("torso",) + tuple(
    f"{s}_{n}" for s in ("l", "r") for n in robot.LINK_NAMES
)
"""The 13 rigid bodies: torso, then the six links of the left leg, then of the right leg."""

BODY_MASSES = np.concatenate([[robot.TORSO_MASS], robot.LINK_MASSES, robot.LINK_MASSES])  # (13,)
BODY_LOCAL_COMS = np.concatenate(
    [robot.TORSO_COM[None], robot.link_coms("left"), robot.link_coms("right")]
)  # (13, 3) in each body's own frame [m]
# Principal inertias in the body frames (the URDF's are diagonal), kg m^2. The right leg's equal
# the left's: mirroring in y keeps a diagonal inertia unchanged.
BODY_INERTIAS = np.concatenate(
    [robot.TORSO_INERTIA[None], robot.LINK_INERTIAS, robot.LINK_INERTIAS]
)  # (13, 3)

SIDE_BODY_SLICE = {"left": slice(1, 7), "right": slice(7, 13)}
SIDE_JOINT_SLICE = {"left": slice(0, 6), "right": slice(6, 12)}


def skew(v: np.ndarray) -> np.ndarray:
    """(..., 3) -> (..., 3, 3) cross-product matrix [v]x."""
    z = np.zeros_like(v[..., 0])
    return np.stack(
        [
            np.stack([z, -v[..., 2], v[..., 1]], -1),
            np.stack([v[..., 2], z, -v[..., 0]], -1),
            np.stack([-v[..., 1], v[..., 0], z], -1),
        ],
        -2,
    )


def vee(m: np.ndarray) -> np.ndarray:
    """(..., 3, 3) -> (..., 3): the vector of the skew-symmetric part of m."""
    s = 0.5 * (m - np.swapaxes(m, -1, -2))
    return np.stack([s[..., 2, 1], s[..., 0, 2], s[..., 1, 0]], -1)


def axis_rotation(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rotation matrices about a fixed unit axis (Rodrigues).

    axis (3,), angle (...) [rad] -> (..., 3, 3).
    """
    angle = np.asarray(angle, dtype=np.float64)
    k = skew(np.asarray(axis, dtype=np.float64))
    s = np.sin(angle)[..., None, None]
    c = np.cos(angle)[..., None, None]
    return np.eye(3) + s * k + (1.0 - c) * (k @ k)


def leg_fk(q: np.ndarray, side: str) -> tuple[np.ndarray, np.ndarray]:
    """Frames of the six links of one leg in the torso frame.

    q (..., 6) [rad] in `robot.LEG_JOINTS` order -> (pos (..., 6, 3) [m], rot (..., 6, 3, 3)).
    pos[..., j] is joint j's centre (= link j's frame origin); pos[..., 5] is the ankle centre.
    """
    q = np.asarray(q, dtype=np.float64)
    axes, offs = robot.joint_axes(side), robot.joint_offsets(side)
    rot = np.broadcast_to(np.eye(3), q.shape[:-1] + (3, 3))
    pos = np.zeros(q.shape[:-1] + (3,))
    all_pos, all_rot = [], []
    for j in range(6):
        pos = pos + rot @ offs[j]
        rot = rot @ axis_rotation(axes[j], q[..., j])
        all_pos.append(pos)
        all_rot.append(rot)
    return np.stack(all_pos, -2), np.stack(all_rot, -3)


def leg_ik(target: np.ndarray, side: str) -> tuple[np.ndarray, np.ndarray]:
    """Analytic IK of one leg for an ankle position with the foot parallel to the torso.

    target (..., 3): ankle centre in the torso frame [m]. Returns q (..., 6) [rad]
    (HipYawPitch = 0, knee >= 0) and out_of_reach (...) [m]: how far the hip-ankle distance lies
    outside [REACH_MIN, REACH_MAX] (positive when too far or too near; the target is then moved
    along the hip-ankle line onto the reachable distance).

    Derivation (q0 = 0): the ankle relative to the hip joint is p = Rx(q1) d with
    d = Ry(q2) (0,0,-l_t) + Ry(q2+q3) (0,0,-l_s) in the x-z plane, so q1 = atan2(p_y, -p_z);
    |p|^2 = l_t^2 + l_s^2 + 2 l_t l_s cos q3; and in the rolled sagittal plane
    (a sin q2 + b cos q2, a cos q2 - b sin q2) = (-p_x, r), r = sqrt(p_y^2 + p_z^2),
    a = l_t + l_s cos q3, b = l_s sin q3, so q2 = atan2(-p_x, r) - atan2(b, a). A flat foot needs
    Ry(q2+q3+q4) Rx(q5) = Rx(-q1): q4 = -(q2 + q3), q5 = -q1.
    """
    target = np.asarray(target, dtype=np.float64)
    p = target - robot.joint_offsets(side)[0]
    dist = np.linalg.norm(p, axis=-1)
    clamped = np.clip(dist, REACH_MIN, REACH_MAX)
    out_of_reach = np.maximum(dist - REACH_MAX, 0.0) + np.maximum(REACH_MIN - dist, 0.0)
    # Keep the direction when clamping; a target at the hip joint itself points straight down.
    safe = np.where(dist > 1e-12, dist, 1.0)
    direction = np.where((dist > 1e-12)[..., None], p / safe[..., None], np.array([0.0, 0.0, -1.0]))
    p = direction * clamped[..., None]
    px, py, pz = p[..., 0], p[..., 1], p[..., 2]
    q1 = np.arctan2(py, -pz)
    r = np.sqrt(py**2 + pz**2)
    c3 = np.clip((clamped**2 - LT**2 - LS**2) / (2.0 * LT * LS), -1.0, 1.0)
    q3 = np.arccos(c3)
    q2 = np.arctan2(-px, r) - np.arctan2(LS * np.sin(q3), LT + LS * c3)
    q4 = -(q2 + q3)
    q5 = -q1
    q = np.stack([np.zeros_like(q1), q1, q2, q3, q4, q5], -1)
    return q, out_of_reach


def body_frames(q: np.ndarray) -> dict[str, np.ndarray]:
    """Frames, centres of mass and joint axes of the 13 bodies, relative to the torso origin.

    q (..., 12) [rad] in `robot.JOINTS` order. The torso is upright (identity rotation), so these
    are world-frame vectors from the torso origin. Returns
      rot (..., 13, 3, 3): body orientations (torso first, then left and right links);
      com (..., 13, 3) [m]: centres of mass;
      joint_pos (..., 12, 3) [m]: joint centres; joint_axis (..., 12, 3): unit axes (world);
      ankle (..., 2, 3) [m]: left and right ankle centres.
    """
    q = np.asarray(q, dtype=np.float64)
    lead = q.shape[:-1]
    rots = [np.broadcast_to(np.eye(3), lead + (3, 3))]
    poss = [np.zeros(lead + (3,))]
    jpos, jaxis = [], []
    for side in ("left", "right"):
        pos, rot = leg_fk(q[..., SIDE_JOINT_SLICE[side]], side)
        rots.append(rot)
        poss.append(pos)
        jpos.append(pos)
        # R(axis, q) leaves its own axis fixed, so the world axis is rot_j @ axis_j.
        jaxis.append(np.einsum("...jab,jb->...ja", rot, robot.joint_axes(side)))
    rot = np.concatenate([rots[0][..., None, :, :]] + rots[1:], -3)
    pos = np.concatenate([poss[0][..., None, :]] + poss[1:], -2)
    com = pos + np.einsum("...iab,ib->...ia", rot, BODY_LOCAL_COMS)
    joint_pos = np.concatenate(jpos, -2)
    return {
        "rot": rot,
        "com": com,
        "origin": pos,
        "joint_pos": joint_pos,
        "joint_axis": np.concatenate(jaxis, -2),
        "ankle": np.stack([joint_pos[..., 5, :], joint_pos[..., 11, :]], -2),
    }
