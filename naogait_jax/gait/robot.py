"""NAO H25 lower-body constants: the one source of truth for geometry, masses and limits.

Everything else (the kinematics, the dynamics, `models/nao_lower.xml` through
`scripts/make_model.py`) reads its numbers from here. Units are SI (m, kg, rad, N m).

Sources, abbreviated in the comments below:
  [seed T1], [seed T2], [seed T3]: the thesis' Tables 1-3 (the specification).
  [H25]: Aldebaran's "H25 links" documentation (offsets, axes).
  [URDF V4]: ros-naoqi nao_description, V4.0 (centres of mass, inertias, motor limits).
  [B-Human]: B-Human RobotDimensions (foot sole outline).

Frames: the torso frame is NAO's (x forward, y left, z up, origin at the torso's reference point;
the hip joints are at (0, +-0.050, -0.085)). Each link frame sits at its joint's centre and is
aligned with the torso frame when all joint angles are zero. Right-leg quantities are the left
ones mirrored in y.
"""

from __future__ import annotations

import math

import numpy as np

LEG_JOINTS: tuple[str, ...] = (
    "HipYawPitch",
    "HipRoll",
    "HipPitch",
    "KneePitch",
    "AnklePitch",
    "AnkleRoll",
)
"""Joint order of one leg, from the hip down (the order of every `(6,)` leg vector)."""

JOINTS: tuple[str, ...] = tuple("L" + j for j in LEG_JOINTS) + tuple("R" + j for j in LEG_JOINTS)
"""The 12 NAO joint names, left leg then right leg (the order of every `(12,)` vector)."""

SIDES: tuple[str, ...] = ("left", "right")

SAGITTAL = np.array([2, 3, 4, 8, 9, 10])
"""Indices into JOINTS of the sagittal joints (HipPitch, KneePitch, AnklePitch of both legs)."""

# --- geometry [H25; seed T1, T3] -------------------------------------------------------------
HIP_OFFSET_Y = 0.050  # [H25] hip joints at y = +-50 mm; seed T3 row 7: a = 50 mm
HIP_OFFSET_Z = 0.085  # [H25] hip joints 85 mm below the torso origin
THIGH_LENGTH = 0.100  # [seed T1, T3] thigh 100 mm (HipPitch -> KneePitch)
TIBIA_LENGTH = 0.1029  # [seed T1, T3] shank 102.9 mm (KneePitch -> AnklePitch)
FOOT_HEIGHT = 0.04519  # [seed T1] foot 45.19 mm (ankle centre -> sole); URDFs use 45.11
LEG_LENGTH = THIGH_LENGTH + TIBIA_LENGTH  # stretched hip-to-ankle distance, 0.2029 m

# Unit axes of the leg joints in the (zero-pose) torso frame, left leg [H25, URDF].
# HipYawPitch is tilted 45 deg; the right leg's is (0, 1, 1)/sqrt(2) so that equal angles give
# mirror-symmetric motion (both are driven by one motor).
_S = 1.0 / math.sqrt(2.0)
JOINT_AXES_LEFT = np.array(
    [
        [0.0, _S, -_S],  # HipYawPitch
        [1.0, 0.0, 0.0],  # HipRoll
        [0.0, 1.0, 0.0],  # HipPitch
        [0.0, 1.0, 0.0],  # KneePitch
        [0.0, 1.0, 0.0],  # AnklePitch
        [1.0, 0.0, 0.0],  # AnkleRoll
    ]
)
JOINT_AXES_RIGHT = np.array(
    [
        [0.0, _S, _S],
        [1.0, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        [0.0, 1.0, 0.0],
        [0.0, 1.0, 0.0],
        [1.0, 0.0, 0.0],
    ]
)

# Position of each joint centre relative to the previous one (left leg; the first is relative to
# the torso origin). The right leg negates y.
JOINT_OFFSETS_LEFT = np.array(
    [
        [0.0, HIP_OFFSET_Y, -HIP_OFFSET_Z],  # HipYawPitch, in the torso frame
        [0.0, 0.0, 0.0],  # HipRoll: same centre
        [0.0, 0.0, 0.0],  # HipPitch: same centre
        [0.0, 0.0, -THIGH_LENGTH],  # KneePitch
        [0.0, 0.0, -TIBIA_LENGTH],  # AnklePitch
        [0.0, 0.0, 0.0],  # AnkleRoll: same centre (the ankle frame)
    ]
)

# --- joint ranges, left leg, rad ----------------------------------------------------------------
# The seed's Table 2 and the NAO V5 URDF (ros-naoqi nao_description) differ: Table 2 lets
# HipPitch bend to -1.7723 where a V5 stops at -1.5359, and KneePitch and AnkleRoll by 3-17 mrad.
# The model, the planner's limits and the exports use their intersection, so that no gait
# commands a joint beyond either the thesis' or a current robot's range.
JOINT_LIMITS_SEED_LEFT = np.array(
    [
        [-1.145303, 0.740810],  # HipYawPitch
        [-0.379472, 0.790477],  # HipRoll
        [-1.772308, 0.485624],  # HipPitch
        [-0.103083, 2.120198],  # KneePitch
        [-1.189516, 0.922747],  # AnklePitch
        [-0.388676, 0.785875],  # AnkleRoll
    ]
)
JOINT_LIMITS_URDF_V5_LEFT = np.array(
    [
        [-1.14529, 0.740718],  # HipYawPitch
        [-0.379435, 0.79046],  # HipRoll
        [-1.53589, 0.48398],  # HipPitch
        [-0.09233, 2.11255],  # KneePitch
        [-1.18944, 0.92258],  # AnklePitch
        [-0.39776, 0.76899],  # AnkleRoll
    ]
)


def _mirrored(left: np.ndarray) -> np.ndarray:
    """A right leg's ranges from a left leg's: the roll joints negated and swapped."""
    right = left.copy()
    right[[1, 5]] = -left[[1, 5], ::-1]
    return right


def _intersection(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.stack([np.maximum(a[:, 0], b[:, 0]), np.minimum(a[:, 1], b[:, 1])], axis=1)


# The V5 URDF's right leg is not the left's mirror at the ankle pitch: RAnklePitch has its own
# range, narrower below and wider above. Each side is the intersection of its own tables.
JOINT_LIMITS_URDF_V5_RIGHT = _mirrored(JOINT_LIMITS_URDF_V5_LEFT)
JOINT_LIMITS_URDF_V5_RIGHT[4] = [-1.186300, 0.932006]  # RAnklePitch
JOINT_LIMITS_LEFT = _intersection(JOINT_LIMITS_SEED_LEFT, JOINT_LIMITS_URDF_V5_LEFT)
JOINT_LIMITS_RIGHT = _intersection(_mirrored(JOINT_LIMITS_SEED_LEFT), JOINT_LIMITS_URDF_V5_RIGHT)

# --- actuators [URDF V4; Aldebaran motor pages] ---------------------------------------------------
JOINT_MAX_SPEED = np.array([4.16174, 4.16174, 6.40239, 6.40239, 6.40239, 4.16174])  # rad/s
JOINT_MAX_TORQUE = np.array([3.348, 3.348, 3.023, 3.023, 3.023, 3.348])  # N m (URDF effort)
JOINT_STALL_TORQUE = np.array([11.97, 11.97, 7.78, 7.78, 7.78, 11.97])  # N m after the gears
CONTROL_RATE_HZ = 100.0  # NAO's joint position control cycle (10 ms)
GEAR_RATIO = np.array([201.3, 201.3, 130.85, 130.85, 130.85, 201.3])
"""Reduction of each leg joint's gearbox [nao-data.md, Aldebaran motor pages: RE-max 24 motor,
type A 201.3 (HipYawPitch, HipRoll, AnkleRoll), type B 130.85 (the pitch joints)]. Consistent
with JOINT_STALL_TORQUE = 59.5 mN m x ratio."""
ROTOR_INERTIA = 4.4e-7
"""Rotor inertia of the maxon RE-max 24 [kg m^2] (about 4.4 g cm^2, maxon catalogue; an estimate:
the gear stages add a little more)."""
JOINT_ARMATURE = GEAR_RATIO**2 * ROTOR_INERTIA
"""(6,) the rotor's inertia reflected through the gears [kg m^2] (0.018 at the roll joints, 0.0075
at the pitch joints): the motor accelerates it on top of the links, so a motor gives tau +
JOINT_ARMATURE q̈. It dominates the small links: in a fast swing it is up to a quarter of stall."""

# --- masses [seed T1], centres of mass and inertias [URDF V4] ----------------------------------
# Links of one leg in chain order; link i is moved by joint i. Table 1 lumps "thigh" = Hip + Thigh;
# we split its 520.25 g in the V4 ratio (130.53 : 389.76) so the two rigid bodies keep their own
# centres of mass. The pelvis (moved by HipYawPitch) is part of Table 1's torso lump, so it carries
# only a token mass here (MuJoCo needs a positive one) and the torso keeps Table 1's 2967.12 g.
LINK_NAMES: tuple[str, ...] = ("pelvis", "hip", "thigh", "tibia", "ankle", "foot")
_THIGH_LUMP = 0.52025  # [seed T1] thigh 520.25 g
_V4_HIP, _V4_THIGH = 0.13053, 0.38976  # [URDF V4]
LINK_MASSES = np.array(
    [
        1.0e-3,  # pelvis: token mass, its real 71 g is in the torso lump [seed T1]
        _THIGH_LUMP * _V4_HIP / (_V4_HIP + _V4_THIGH),  # hip   [seed T1 split by URDF V4]
        _THIGH_LUMP * _V4_THIGH / (_V4_HIP + _V4_THIGH),  # thigh [seed T1 split by URDF V4]
        0.291525,  # tibia ("shank")  [seed T1]
        0.13415,  # ankle            [seed T1]
        0.16477,  # foot             [seed T1]
    ]
)
# Centres of mass in each link's own frame, left leg [URDF V4] (right leg: y negated).
LINK_COMS_LEFT = np.array(
    [
        [-0.00781, -0.01114, 0.02661],
        [-0.01549, 0.00029, -0.00515],
        [0.00138, 0.00221, -0.05373],
        [0.00453, 0.00225, -0.04936],
        [0.00045, 0.00029, 0.00685],
        [0.02542, 0.00330, -0.03239],
    ]
)
# Inertias about each link's centre of mass, kg m^2 [URDF V4]: the URDF gives its tensors about
# the joint origin; these are the diagonal entries moved to the centre of mass (parallel axis),
# with the principal axes taken as aligned with the link frame. The pelvis' is scaled to its mass.
LINK_INERTIAS = np.array(
    [
        [2.34e-5, 4.76e-5, 4.97e-5],
        [2.38e-5, 6.08e-5, 5.44e-5],
        [5.10e-4, 4.65e-4, 3.01e-4],
        [4.46e-4, 3.88e-4, 1.86e-4],
        [3.22e-5, 6.79e-5, 5.48e-5],
        [8.73e-5, 3.53e-4, 4.13e-4],
    ]
)
LINK_INERTIAS[0] *= LINK_MASSES[0] / 0.07118

# The torso carries the whole upper body [seed T1: 2967.12 g]. Its centre of mass and inertia are
# those published for the torso link [URDF V5], the inertia scaled by mass: an estimate, since no
# source gives the lumped upper body's.
TORSO_MASS = 2.96712
TORSO_COM = np.array([-0.00413, 0.0, 0.04342])
TORSO_INERTIA = np.array([3.08e-3, 2.88e-3, 1.59e-3]) * (TORSO_MASS / 1.04956)

TOTAL_MASS = float(TORSO_MASS + 2 * LINK_MASSES.sum())

# Height of the whole-body centre of mass above the hip midpoint, standing on both feet with
# the ankles under the hips [m]: 28.6 mm at a hip-to-ankle height of 0.180 m (33.4 mm at 0.160 m,
# 23.2 mm with straight legs; the planner's bodies, tests/gait/test_preview.py). The height of
# the preview hip path's pendulum (gait.preview) is FOOT_HEIGHT + Z2 + this; the multibody
# correction takes up the rest.
COM_ABOVE_HIP = 0.0286

# Table 1 as published, for the model test (g); "thigh" lumps hip + thigh.
SEED_TABLE1_MASSES = {
    "torso": 2.96712,
    "thigh": 0.52025,
    "shank": 0.291525,
    "ankle": 0.13415,
    "foot": 0.16477,
}

# --- foot sole [B-Human] ----------------------------------------------------------------------
# From the ankle's vertical projection: 110 mm to the toe, 50 mm to the heel, 38.8 mm to the
# inner and 50.0 mm to the outer edge. The sole centre is therefore (30, +-5.6) mm from the ankle.
SOLE_FRONT = 0.110
SOLE_BACK = 0.050
SOLE_INNER = 0.0388
SOLE_OUTER = 0.0500
SOLE_LENGTH = SOLE_FRONT + SOLE_BACK  # 0.160 m
SOLE_WIDTH = SOLE_INNER + SOLE_OUTER  # 0.0888 m
SOLE_CENTER_LEFT = np.array(
    [(SOLE_FRONT - SOLE_BACK) / 2, (SOLE_OUTER - SOLE_INNER) / 2, -FOOT_HEIGHT]
)  # in the left ankle frame; right: y negated
FOOT_FRICTION = 0.7

# --- the seed's D-H table [seed T3], as printed: (alpha_{i-1} rad, a_{i-1} m, d_i m) ------------
SEED_DH_TABLE = np.array(
    [
        [0.0, 0.0, 0.0],
        [math.pi / 2, 0.0, 0.0],
        [0.0, 0.1029, 0.0],
        [0.0, 0.100, 0.0],
        [-math.pi / 2, 0.0, 0.0],
        [-math.pi / 2, 0.0, 0.0],
        [math.pi, 0.050, 0.0],
        [-math.pi / 2, 0.0, 0.0],
        [-math.pi / 2, 0.0, 0.0],
        [0.0, 0.100, 0.0],
        [0.0, 0.1029, 0.0],
        [math.pi / 2, 0.0, 0.0],
    ]
)


def side_sign(side: str) -> float:
    """+1.0 for "left", -1.0 for "right"; anything else is a ValueError."""
    if side == "left":
        return 1.0
    if side == "right":
        return -1.0
    raise ValueError(f"side must be 'left' or 'right', got {side!r}")


def joint_axes(side: str) -> np.ndarray:
    """(6, 3) unit joint axes of one leg in the zero-pose torso frame."""
    return JOINT_AXES_LEFT if side_sign(side) > 0 else JOINT_AXES_RIGHT


def joint_offsets(side: str) -> np.ndarray:
    """(6, 3) joint-centre offsets of one leg [m] (each relative to the previous centre)."""
    return JOINT_OFFSETS_LEFT * np.array([1.0, side_sign(side), 1.0])


def joint_limits(side: str) -> np.ndarray:
    """(6, 2) lower/upper joint limits of one leg [rad]: the seed's Table 2 and the V5 URDF's
    ranges of that side intersected (JOINT_LIMITS_LEFT, JOINT_LIMITS_RIGHT)."""
    return JOINT_LIMITS_LEFT if side_sign(side) > 0 else JOINT_LIMITS_RIGHT


def link_coms(side: str) -> np.ndarray:
    """(6, 3) link centres of mass in their own frames [m]."""
    return LINK_COMS_LEFT * np.array([1.0, side_sign(side), 1.0])


def sole_center(side: str) -> np.ndarray:
    """(3,) sole centre in the ankle frame [m]."""
    return SOLE_CENTER_LEFT * np.array([1.0, side_sign(side), 1.0])


JOINT_LIMITS = np.concatenate([JOINT_LIMITS_LEFT, JOINT_LIMITS_RIGHT])  # (12, 2) in JOINTS order
