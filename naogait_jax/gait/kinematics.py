"""Leg forward and analytic inverse kinematics of the NAO (seed section 1), in JAX.

Each leg is the chain  torso -> HipYawPitch -> HipRoll -> HipPitch -> (thigh) -> KneePitch ->
(tibia) -> AnklePitch -> AnkleRoll = ankle frame, with NAO's axes and sign conventions (those of
the maker's URDF and of `models/nao_lower.xml`), so angles computed here play on a real NAO:

    T_ankle_in_torso = Tr(hip) R(a0,q0) Rx(q1) Ry(q2) Tr(0,0,-lt) Ry(q3) Tr(0,0,-ls) Ry(q4) Rx(q5)

with a0 the 45-degree HipYawPitch axis. The same chain written as a D-H table is in
`docs/kinematics.md` (`nao_dh_table`), beside the seed's Table 3. All functions take one
configuration; `leg_fk` and `leg_ik` also broadcast over leading axes. They are pure and usable
under `jit`, `vmap` and `grad`, in float32 or float64.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from naogait_jax.gait import robot, vecmath
from naogait_jax.gait.small_linalg import mm, mv, t_add, t_cross, t_mm, t_mv, t_scale

Array = jnp.ndarray

# Keeps sqrt/atan2/arccos away from their singular points so gradients stay finite.
_EPS = 1e-9
# The knee cosine is clamped this far inside [-1, 1]: a fully stretched leg has an infinite
# arccos slope. It costs at most sqrt(2e-6) ~ 1.4 mrad of knee angle at full stretch.
_KNEE_COS_MARGIN = 1e-6


def _check_side(side: str) -> float:
    return robot.side_sign(side)


def rot_x(a: Array) -> Array:
    """(3, 3) rotation about x by angle a [rad]."""
    c, s = jnp.cos(a), jnp.sin(a)
    o, z = jnp.ones_like(a), jnp.zeros_like(a)
    return jnp.stack([jnp.stack([o, z, z]), jnp.stack([z, c, -s]), jnp.stack([z, s, c])])


def rot_y(a: Array) -> Array:
    """(3, 3) rotation about y by angle a [rad]."""
    c, s = jnp.cos(a), jnp.sin(a)
    o, z = jnp.ones_like(a), jnp.zeros_like(a)
    return jnp.stack([jnp.stack([c, z, s]), jnp.stack([z, o, z]), jnp.stack([-s, z, c])])


def rot_axis(axis: Array, a: Array) -> Array:
    """(3, 3) rotation about the unit vector `axis` (3,) by angle a [rad] (Rodrigues)."""
    axis = jnp.asarray(axis, dtype=jnp.result_type(a, float))
    k = jnp.array(
        [[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]],
        dtype=axis.dtype,
    )
    return jnp.eye(3, dtype=axis.dtype) + jnp.sin(a) * k + (1.0 - jnp.cos(a)) * mm(k, k)


def _joint_rotation(axis: np.ndarray, a: Array) -> Array:
    # The x and y axes (all but HipYawPitch) get their cheap closed forms.
    if np.array_equal(axis, [1.0, 0.0, 0.0]):
        return rot_x(a)
    if np.array_equal(axis, [0.0, 1.0, 0.0]):
        return rot_y(a)
    return rot_axis(axis, a)


def homogeneous(R: Array, p: Array) -> Array:
    """(4, 4) homogeneous transform from a rotation (3, 3) and a translation (3,)."""
    top = jnp.concatenate([R, p[:, None]], axis=1)
    bottom = jnp.zeros((1, 4), R.dtype).at[0, 3].set(1.0)
    return jnp.concatenate([top, bottom], axis=0)


def dh_transform(theta: Array, d: Array, a: Array, alpha: Array) -> Array:
    """(4, 4) D-H transform of seed section 1.1: Rz(theta) Tz(d) Tx(a) Rx(alpha).

    theta, alpha [rad]; d, a [m]. This is the matrix the seed prints (standard D-H).
    """
    ct, st = jnp.cos(theta), jnp.sin(theta)
    ca, sa = jnp.cos(alpha), jnp.sin(alpha)
    z, o = jnp.zeros_like(ct), jnp.ones_like(ct)
    return jnp.stack(
        [
            jnp.stack([ct, -st * ca, st * sa, a * ct]),
            jnp.stack([st, ct * ca, -ct * sa, a * st]),
            jnp.stack([z, sa * o, ca * o, d * o]),
            jnp.stack([z, z, z, o]),
        ]
    )


def leg_link_frames(q: Array, side: str) -> Array:
    """Frames of the six links of one leg in the torso frame.

    q: (6,) joint angles [rad] in `LEG_JOINTS` order. Returns (6, 4, 4): frame i is the link moved
    by joint i, with its origin at that joint's centre (frame 5 is the ankle frame).
    """
    _check_side(side)
    q = jnp.asarray(q)
    dtype = jnp.result_type(q, float)
    axes = robot.joint_axes(side)
    offsets = jnp.asarray(robot.joint_offsets(side), dtype)
    R = jnp.eye(3, dtype=dtype)
    p = jnp.zeros(3, dtype)
    frames = []
    for i in range(6):  # a fixed 6-joint chain: unrolled at trace time
        p = p + mv(R, offsets[i])
        R = mm(R, _joint_rotation(axes[i], q[i]).astype(dtype))
        frames.append(homogeneous(R, p))
    return jnp.stack(frames)


def _leg_fk_one(q: Array, side: str) -> Array:
    return leg_link_frames(q, side)[5]


def leg_fk(q: Array, side: str) -> Array:
    """Ankle frame of one leg in the torso frame, `T_ankle_in_torso`.

    q: (..., 6) joint angles [rad] in `LEG_JOINTS` order; side "left" or "right".
    Returns (..., 4, 4) homogeneous transforms [m].
    """
    _check_side(side)
    q = jnp.asarray(q)
    if q.shape[-1:] != (6,):
        raise ValueError(f"leg_fk: q must have shape (..., 6), got {q.shape}")
    return jnp.vectorize(lambda x: _leg_fk_one(x, side), signature="(6)->(4,4)")(q)


class IKSolution(NamedTuple):
    """Result of `leg_ik_reach`: q (..., 6) [rad] and how far out of reach the target was [m]."""

    q: Array
    out_of_reach: Array


def _safe_norm(v: Array) -> Array:
    return jnp.sqrt(jnp.sum(v * v, axis=-1) + _EPS**2)


def _leg_ik_core(p_rel, R_rel, side: str, hip_yaw_pitch):
    """IK on tuple vectors: ankle position p_rel (3-tuple) and rotation R_rel (tuple rows) in
    the torso frame -> (six angles, out-of-reach distance). hip_yaw_pitch may be the Python
    float 0.0, which skips its rotation, and R_rel None, a foot parallel to the torso (the gait
    planner's case: then the ankle's pitch undoes the leg's and its roll the hip's)."""
    sign = _check_side(side)
    lt, ls = robot.THIGH_LENGTH, robot.TIBIA_LENGTH
    p = (p_rel[0], p_rel[1] - sign * robot.HIP_OFFSET_Y, p_rel[2] + robot.HIP_OFFSET_Z)
    R = R_rel
    no_hyp = isinstance(hip_yaw_pitch, float) and hip_yaw_pitch == 0.0
    if R is None and not no_hyp:
        one, zero = 1.0, 0.0
        R = ((one, zero, zero), (zero, one, zero), (zero, zero, one))
    if not no_hyp:
        # Ankle position and orientation in the hip frame after the HipYawPitch rotation.
        R_hyp = _rotation_tuple(robot.joint_axes(side)[0], hip_yaw_pitch)
        R_hyp_t = tuple(tuple(R_hyp[j][i] for j in range(3)) for i in range(3))
        p = t_mv(R_hyp_t, p)
        R = t_mm(R_hyp_t, R)

    # Reachable distances are [l_t - l_s, l_t + l_s] (|l_t - l_s| = 2.9 mm); clamp onto them and
    # report by how much the target missed, so callers flag it instead of getting NaN.
    dist = jnp.sqrt(p[0] ** 2 + p[1] ** 2 + p[2] ** 2 + _EPS**2)
    d_max = (lt + ls) * (1.0 - 1e-7)
    d_min = abs(lt - ls) + 1e-6
    out_of_reach = jnp.maximum(dist - d_max, 0.0) + jnp.maximum(d_min - dist, 0.0)
    dist_c = jnp.clip(dist, d_min, d_max)
    c_knee = (dist_c**2 - lt**2 - ls**2) / (2.0 * lt * ls)
    c_knee = jnp.clip(c_knee, -1.0 + _KNEE_COS_MARGIN, 1.0 - _KNEE_COS_MARGIN)
    knee = vecmath.acos(c_knee)  # >= 0: NAO's knee bends backwards (positive KneePitch)

    # HipRoll tilts the leg plane about x: the ankle lies at (x, -sin(q1) v, cos(q1) v), v < 0.
    lateral = jnp.sqrt(p[1] ** 2 + p[2] ** 2 + _EPS**2)
    py_safe = jnp.where(lateral > 1e-7, p[1], 0.0)
    pz_safe = jnp.where(lateral > 1e-7, p[2], -1.0)
    hip_roll = vecmath.atan2(py_safe, -pz_safe)
    # In the leg plane, a rotation Ry(a) turns a vector's angle from straight down by -a.
    ang_target = vecmath.atan2(p[0], lateral)
    # sin and cos of the knee from its cosine (knee in [0, pi]): no polynomial, no rounding of
    # the arccos in between.
    sin_knee, cos_knee = jnp.sqrt(1.0 - c_knee * c_knee), c_knee
    ang_leg = vecmath.atan2(-ls * sin_knee, lt + ls * cos_knee)
    hip_pitch = ang_leg - ang_target

    # Orientation: R = Rx(q1) Ry(q2 + q3 + q4) Rx(q5); M = Rx(-q1) R, rows 1 and 2 mix.
    if R is None:  # R = I: q2 + q3 + q4 = 0 and q5 = -q1, without the atan2s' work
        pitch_sum, ankle_roll = 0.0, -hip_roll
    else:
        s1, c1 = vecmath.sincos(hip_roll)
        m00, m11, m12 = R[0][0], c1 * R[1][1] + s1 * R[2][1], c1 * R[1][2] + s1 * R[2][2]
        m20 = -s1 * R[1][0] + c1 * R[2][0]
        pitch_sum = vecmath.atan2(-m20, m00 + 0.0 * m20)
        ankle_roll = vecmath.atan2(-m12, m11)
    ankle_pitch = pitch_sum - hip_pitch - knee
    # Wrap the ankle pitch into (-pi, pi] so it is comparable with joint limits (whole turns
    # added: the derivatives pass unchanged).
    turns = jnp.floor((np.pi - ankle_pitch) * (0.5 / np.pi))
    ankle_pitch = ankle_pitch + (2.0 * np.pi) * turns
    hyp = jnp.zeros_like(knee) + hip_yaw_pitch
    return [hyp, hip_roll, hip_pitch, knee, ankle_pitch, ankle_roll], out_of_reach


def _leg_ik_one(pose: Array, side: str, hip_yaw_pitch: Array) -> IKSolution:
    dtype = jnp.result_type(pose, float)
    p = tuple(pose[i, 3] for i in range(3))
    R = tuple(tuple(pose[i, j] for j in range(3)) for i in range(3))
    q, miss = _leg_ik_core(p, R, side, hip_yaw_pitch)
    return IKSolution(jnp.stack(q).astype(dtype), miss.astype(dtype))


def leg_ik_reach(pose: Array, side: str, hip_yaw_pitch: Array | float = 0.0) -> IKSolution:
    """Analytic inverse of `leg_fk`, with a reachability figure.

    pose: (..., 4, 4) target ankle frame in the torso frame [m]; its position and the foot's roll
    and pitch are matched (with HipYawPitch given, the foot's yaw follows from it).
    hip_yaw_pitch: (...) HipYawPitch angle [rad] (NAO drives both legs' with one motor).
    Returns `IKSolution(q (..., 6) [rad], out_of_reach (...) [m])`; out_of_reach is 0 for
    reachable targets and otherwise the distance the hip-to-ankle length had to be clamped by.
    Angles are always finite, as are their gradients.
    """
    _check_side(side)
    pose = jnp.asarray(pose)
    if pose.shape[-2:] != (4, 4):
        raise ValueError(f"leg_ik: pose must have shape (..., 4, 4), got {pose.shape}")
    hyp = jnp.asarray(hip_yaw_pitch, jnp.result_type(pose, float))
    fn = jnp.vectorize(lambda P, h: tuple(_leg_ik_one(P, side, h)), signature="(4,4),()->(6),()")
    q, miss = fn(pose, hyp)
    return IKSolution(q, miss)


def leg_ik(pose: Array, side: str, hip_yaw_pitch: Array | float = 0.0) -> Array:
    """Inverse of `leg_fk`: (..., 4, 4) ankle pose in the torso frame -> (..., 6) angles [rad].

    See `leg_ik_reach` for the reachability figure and the exact conventions.
    """
    return leg_ik_reach(pose, side, hip_yaw_pitch).q


# --- whole lower body ------------------------------------------------------------------------

BODY_NAMES: tuple[str, ...] = ("torso",) + tuple(
    f"{s[0]}_{n}" for s in robot.SIDES for n in robot.LINK_NAMES
)
"""The 13 rigid bodies in the order of `body_frames` (torso, then left and right links)."""

BODY_MASSES = np.concatenate([[robot.TORSO_MASS], robot.LINK_MASSES, robot.LINK_MASSES])
"""(13,) body masses [kg] in `BODY_NAMES` order."""

_BODY_COMS_LOCAL = np.concatenate(
    [robot.TORSO_COM[None], robot.link_coms("left"), robot.link_coms("right")]
)
_BODY_INERTIAS = np.concatenate(
    [robot.TORSO_INERTIA[None], robot.LINK_INERTIAS, robot.LINK_INERTIAS]
)


def body_frames(q12: Array, T_torso_in_world: Array) -> Array:
    """World frames of the 13 bodies for a full configuration.

    q12: (12,) joint angles [rad] in `JOINTS` order; T_torso_in_world: (4, 4).
    Returns (13, 4, 4) in `BODY_NAMES` order (each at its joint centre).
    """
    left = leg_link_frames(q12[:6], "left")
    right = leg_link_frames(q12[6:], "right")
    local = jnp.concatenate([jnp.eye(4, dtype=left.dtype)[None], left, right])
    return mm(T_torso_in_world.astype(left.dtype)[None], local)


def body_coms(frames: Array) -> Array:
    """(13, 3) world centres of mass [m] from `body_frames` output (13, 4, 4)."""
    c = jnp.asarray(_BODY_COMS_LOCAL, frames.dtype)
    return mv(frames[:, :3, :3], c) + frames[:, :3, 3]


def body_inertias_world(frames: Array) -> Array:
    """(13, 3, 3) world-frame inertia tensors about each body's CoM [kg m^2]."""
    R = frames[:, :3, :3]
    diag = jnp.asarray(_BODY_INERTIAS, frames.dtype)
    return mm(R * diag[:, None, :], jnp.swapaxes(R, -1, -2))


class BodyMotion(NamedTuple):
    """World-frame motion of the 13 bodies (`BODY_NAMES` order) at one instant."""

    frames: Array  # (13, 4, 4) body frames
    com: Array  # (13, 3) centres of mass [m]
    com_acc: Array  # (13, 3) CoM accelerations [m/s^2]
    omega: Array  # (13, 3) angular velocities [rad/s]
    alpha: Array  # (13, 3) angular accelerations [rad/s^2]
    joint_axes: Array  # (12, 3) unit joint axes in the world frame


def _rotation_tuple(axis: np.ndarray, a: Array):
    # Joint rotation as a tuple matrix (IK); x and y axes in closed form, others by Rodrigues.
    is_x, is_y = np.array_equal(axis, [1.0, 0.0, 0.0]), np.array_equal(axis, [0.0, 1.0, 0.0])
    if not (is_x or is_y):
        return _rotation_about(tuple(float(v) for v in axis), a)
    s, c = vecmath.sincos(a)
    if is_x:
        return ((1.0, 0.0, 0.0), (0.0, c, -s), (0.0, s, c))
    return ((c, 0.0, s), (0.0, 1.0, 0.0), (-s, 0.0, c))


# Per-joint constants of both legs, (6, 2, 3): joint axis, offset from the previous centre, and
# the centre of mass of the link it moves (link frame).
_LEG_AXES = np.stack([robot.joint_axes(s) for s in robot.SIDES], axis=1)
_LEG_OFFSETS = np.stack([robot.joint_offsets(s) for s in robot.SIDES], axis=1)
_LEG_COMS = np.stack([robot.link_coms(s) for s in robot.SIDES], axis=1)


class LinkMotion(NamedTuple):
    """One link's motion in tuple form: 3-tuples of scalars, R a tuple of rows. Out of
    `chain_motion` every scalar gains a leading axis of the leg's six links."""

    R: tuple  # rotation, world frame
    p: tuple  # frame origin = joint centre [m]
    com: tuple  # centre of mass [m]
    com_acc: tuple  # [m/s^2]
    omega: tuple  # angular velocity [rad/s]
    alpha: tuple  # angular acceleration [rad/s^2]
    z: tuple  # world axis of the joint that moves the link


def _rotation_about(axis, a):
    """Rodrigues rotation (tuple rows) about a unit axis given as a 3-tuple of scalars."""
    s, c = vecmath.sincos(a)
    x, y, w = axis
    k = 1.0 - c
    return (
        (c + x * x * k, x * y * k - w * s, x * w * k + y * s),
        (y * x * k + w * s, c + y * y * k, y * w * k - x * s),
        (w * x * k - y * s, w * y * k + x * s, c + w * w * k),
    )


def _joint_step(state, axis, offset, c_local, q, qd, qdd):
    """Advance one joint down a chain: state (R, p, a_p, w, dw) of the parent -> the child's,
    and its LinkMotion (the forward pass of recursive Newton-Euler, tuple form)."""
    R, p, a_p, w, dw = state
    r = t_mv(R, offset)
    p = t_add(p, r)
    a_p = t_add(a_p, t_add(t_cross(dw, r), t_cross(w, t_cross(w, r))))
    z = t_mv(R, axis)  # the joint axis is fixed in parent and child alike
    R = t_mm(R, _rotation_about(axis, q))
    dw = t_add(dw, t_add(t_scale(z, qdd), t_cross(w, t_scale(z, qd))))
    w = t_add(w, t_scale(z, qd))
    rc = t_mv(R, c_local)
    com_acc = t_add(a_p, t_add(t_cross(dw, rc), t_cross(w, t_cross(w, rc))))
    return (R, p, a_p, w, dw), LinkMotion(R, p, t_add(p, rc), com_acc, w, dw, z)


# `lax.scan`'s unroll for `chain_motion`'s joint loop (a tuning knob: clear JAX's caches after
# changing it). Rolled, XLA computes each link once; unrolled, it fuses the chain into its
# consumers and recomputes it there. On the CPU that is 3-4x the FLOPs and 3x the compile time.
# On an H100 unrolled once paid (766,000 vs 609,000 gaits/s at 65,536), while the loop stored
# every link's wrench; since the loop carries the inverse dynamics' sums, rolled is as fast or
# faster there too (751,000 rolled vs 611,000 unrolled at 65,536; BENCHMARKS.md), so every
# backend keeps the loop.
_CHAIN_UNROLL: bool | int = 1


def _chain_unroll() -> bool | int:
    return _CHAIN_UNROLL


def chain_motion(q12, qd12, qdd12, torso_pos, torso_acc, link_fn=None, link_consts=None, acc0=None):
    """Motion of both legs' links with an upright, non-rotating torso, in tuple form.

    q12, qd12, qdd12: (12,) [rad, rad/s, rad/s^2] in JOINTS order; torso_pos, torso_acc: (3,)
    [m, m/s^2]. Returns (left, right) `LinkMotion`s whose scalars have a leading axis of six
    links. With link_fn, each leg also carries an accumulator (a pytree of scalars) down its
    chain, from acc0 at the hip: link_fn(motion, consts, acc) -> (output, next acc) is called
    for every link (consts: that link's slice of link_consts, a pytree of (6, 2, ...) arrays,
    joint-major), and the return is ((left, right) motions, their outputs stacked like the
    motions, the two legs' final accumulators).

    Both legs advance together through a `lax.scan` over their six joints. The loop is what
    makes XLA compute each link once: unrolled, XLA fuses the whole chain into every consumer
    (each of twelve torques, say) and recomputes it there (see _CHAIN_UNROLL).
    Every value is a separate scalar, i.e. one contiguous array under vmap, so each step is a
    few wide loops.
    """
    dtype = jnp.result_type(q12, qd12, qdd12, torso_pos, float)
    cast = lambda x: jnp.asarray(x, dtype)
    legs = lambda x: cast(x).reshape(2, 6).T  # (12,) -> (6, 2)
    ones = jnp.ones_like(cast(q12)[0])
    zero = (0.0 * ones,) * 3
    eye = tuple(tuple(ones * float(i == j) for j in range(3)) for i in range(3))
    start = (eye, tuple(cast(torso_pos)), tuple(cast(torso_acc)), zero, zero)
    xs = (cast(_LEG_AXES), cast(_LEG_OFFSETS), cast(_LEG_COMS), legs(q12), legs(qd12))
    xs = xs + (legs(qdd12), link_consts)

    def joint(carry, x):
        axis, offset, c_local, q, qd, qdd, consts = x
        new, outs = [], []
        for leg in range(2):
            vec = lambda v, leg=leg: tuple(v[leg, i] for i in range(3))
            state, acc = carry[leg]
            state, motion = _joint_step(
                state, vec(axis), vec(offset), vec(c_local), q[leg], qd[leg], qdd[leg]
            )
            extra = None
            if link_fn is not None:
                c = jax.tree.map(lambda a, leg=leg: a[leg], consts)
                extra, acc = link_fn(motion, c, acc)
            new.append((state, acc))
            outs.append((motion, extra))
        return tuple(new), tuple(outs)

    carry, ((left, left_extra), (right, right_extra)) = jax.lax.scan(
        joint, ((start, acc0), (start, acc0)), xs, unroll=_chain_unroll()
    )
    if link_fn is None:
        return left, right
    return (left, right), (left_extra, right_extra), (carry[0][1], carry[1][1])


def body_motion(
    q12: Array, qd12: Array, qdd12: Array, torso_pos: Array, torso_acc: Array
) -> BodyMotion:
    """Exact rigid-body kinematics of the lower body with an upright, non-rotating torso.

    q12, qd12, qdd12: (12,) joint angles [rad], velocities [rad/s], accelerations [rad/s^2];
    torso_pos, torso_acc: (3,) torso origin [m] and its acceleration [m/s^2], world frame.
    Velocities and accelerations are propagated down each chain from the torso (the forward pass
    of recursive Newton-Euler), so they are the exact time derivatives of `body_frames`.
    """
    dtype = jnp.result_type(q12, qd12, qdd12, torso_pos, float)
    torso_pos, torso_acc = jnp.asarray(torso_pos, dtype), jnp.asarray(torso_acc, dtype)
    left, right = chain_motion(q12, qd12, qdd12, torso_pos, torso_acc)
    # (6,)-leading tuple scalars -> (12, ...) arrays in JOINTS order (left leg, then right).
    vecs = lambda name: jnp.concatenate(
        [jnp.stack(getattr(leg, name), -1) for leg in (left, right)]
    )  # (12, 3)
    R = jnp.concatenate(
        [jnp.stack([jnp.stack(row, -1) for row in leg.R], -2) for leg in (left, right)]
    )  # (12, 3, 3)
    frames = jax.vmap(homogeneous)(R, vecs("p"))
    torso_frame = homogeneous(jnp.eye(3, dtype=dtype), torso_pos)
    torso_com = torso_pos + jnp.asarray(_BODY_COMS_LOCAL[0], dtype)
    zero1 = jnp.zeros((1, 3), dtype)
    return BodyMotion(
        frames=jnp.concatenate([torso_frame[None], frames]),
        com=jnp.concatenate([torso_com[None], vecs("com")]),
        com_acc=jnp.concatenate([torso_acc[None], vecs("com_acc")]),
        omega=jnp.concatenate([zero1, vecs("omega")]),
        alpha=jnp.concatenate([zero1, vecs("alpha")]),
        joint_axes=vecs("z"),
    )


def whole_body_com(q12: Array, T_torso_in_world: Array) -> Array:
    """(3,) whole-body centre of mass [m] in the world frame."""
    coms = body_coms(body_frames(q12, T_torso_in_world))
    m = jnp.asarray(BODY_MASSES, coms.dtype)
    return (m[:, None] * coms).sum(0) / m.sum()
