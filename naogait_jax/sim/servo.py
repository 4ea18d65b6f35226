"""Joint commands for NAO's position servos: the plan as-is, or with the load fed forward.

A NAO joint is a P servo, tau = kp (q_cmd - q) (clipped to the stall torque), behind the motor's
back-EMF damping b qdot (`naogait_jax.sim.model`). Commanded the planned angle, it can only push
when it lags: under the robot's weight it sags (about 2 deg at the knee with the model's gains),
more than a few millimetres of planned foot lift, and the gait skates instead of stepping. The
feed-forward command asks for the lag the load needs, so that at the planned motion the servo
gives the planned torque:

    q_cmd = q_plan + (tau_plan + J qddot_plan + b qdot_plan) / kp,

tau_plan being the planner's rigid-body inverse dynamics (`plan.walk_state`, the torques the
objectives score), J the geared rotor's inertia (`robot.JOINT_ARMATURE`: the links' dynamics
leave it out, and in a fast swing it is up to a quarter of stall) and qdot_plan, qddot_plan
the planned joint velocity and acceleration. The HipYawPitch pair is one motor (the model ties
the two joints and gives each half the motor's kp, damping and armature), so both get one
command that delivers the pair's summed torque. docs/simulation.md derives and measures it.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from naogait_jax.sim import model

CONTROLLERS = ("feedforward", "position", "feedforward+balance")
"""`sim.simulate`'s controllers: "feedforward" (default), "position" (the plan as the command)
and "feedforward+balance" (the feed-forward plus torso-attitude feedback, joint tracking, an
integral of the lean and an adaptive feed-forward scale: `BalanceGains`, `feedback_step`)."""

HIP_YAW_PITCH = (0, 6)  # JOINTS indices of the tied pair


def servo_gains() -> tuple[np.ndarray, np.ndarray]:
    """(kp (12,) [N m/rad], b (12,) [N m s/rad]) of the model's servos in `robot.JOINTS` order:
    each HipYawPitch joint carries half its motor's (as in models/nao_lower.xml)."""
    share = model.motor_share("left")
    kp = np.tile(model.position_gain() * share, 2)
    b = np.tile(model.joint_damping() * share, 2)
    return kp, b


def rotor_inertia() -> np.ndarray:
    """(12,) [kg m^2] the geared rotors' inertia each joint carries, `robot.JOINTS` order (each
    HipYawPitch joint half its motor's, as in models/nao_lower.xml)."""
    return np.tile(model.joint_armature() * model.motor_share("left"), 2)


def commands(
    q: np.ndarray,
    qd: np.ndarray,
    qdd: np.ndarray,
    tau: np.ndarray,
    controller: str = "feedforward",
    kp: np.ndarray | None = None,
    damping: np.ndarray | None = None,
) -> np.ndarray:
    """Servo commands (..., 12) [rad] for planned angles q, velocities qd [rad/s], accelerations
    qdd [rad/s^2] and torques tau [N m] (each (..., 12), `robot.JOINTS` order).

    controller: "feedforward" or "feedforward+balance" (q + (tau + J qdd + b qd) / kp, the
    HipYawPitch pair sharing one command; the balance feedback is added at run time) or
    "position" (q).
    kp, damping: (12,) the gains the servos are assumed to have (default `servo_gains()`: the
    model's; a real NAO's differ, so the export takes them from the config). Not clipped to
    the joint ranges: the caller knows its limits.
    """
    if controller not in CONTROLLERS:
        raise ValueError(f"controller must be one of {CONTROLLERS}, got {controller!r}")
    q = np.asarray(q, float)
    if controller == "position":
        return q.copy()
    kp0, b0 = servo_gains()
    kp = kp0 if kp is None else np.broadcast_to(np.asarray(kp, float), (12,))
    b = b0 if damping is None else np.broadcast_to(np.asarray(damping, float), (12,))
    if not (np.all(np.isfinite(kp)) and np.all(kp > 0) and np.all(b >= 0)):
        raise ValueError("servo gains kp must be positive and damping non-negative")
    # (..., 12) the torque the servo gives: the links' load, the rotor's and the back-EMF's
    need = np.asarray(tau, float) + rotor_inertia() * np.asarray(qdd, float)
    need = need + b * np.asarray(qd, float)
    cmd = q + need / kp
    i, j = HIP_YAW_PITCH
    # One motor drives both: its command makes the pair's summed torque at the planned angles
    # (the plan keeps the two angles equal, so their mean is either).
    pair = (q[..., i] + q[..., j]) / 2 + (need[..., i] + need[..., j]) / (kp[i] + kp[j])
    cmd[..., i] = cmd[..., j] = pair
    return cmd


class BalanceGains(NamedTuple):
    """The feedback of `controller="feedforward+balance"`, every 10 ms control tick.

    Torso attitude (NAO walking engines' gyro balancing): the commands of the ankle and hip
    pitch and roll joints of both legs are moved by gain * tilt + rate_gain * tilt rate, the
    torso's tilt [rad] and rate [rad/s] measured about the world-fixed forward (roll) and
    lateral (pitch) axes (the IMU's angle and gyro). Positive gains push the torso back
    upright.

    Joint tracking (`leg_pitch`): the hip, knee and ankle pitch commands of both legs are moved
    by gain * (q_plan - q) + rate_gain * (qd_plan - qd), from the joint encoders: a servo
    softer or stiffer than the feed-forward assumes (a real NAO's gains are not the model's)
    lags or leads its plan, and this takes up the part of that error the feed-forward leaves.

    Adaptive feed-forward (`feedforward_rate` [1/s]): the fed-forward lag u = q_cmd - q_plan
    of all 12 joints is scaled by s (one number a gait, from 1), and s adapts towards the scale
    at which the joints track their plan, a normalised least-mean-squares step every tick:
    s += rate * dt * sum(e u) / (sum(u^2) + FF_EPS), e = q_plan - q, within FF_SCALE_RANGE.
    A servo 30% softer than assumed needs 1/0.7 of the lag, and s settles that much higher than
    on the nominal robot (docs/simulation.md).

    Lean (`lean_pitch`, `lean_roll` [1/s]): the torso's tilt is integrated, offset += gain * dt
    * tilt (within LEAN_RANGE), and the offset is added to the ankle pitch and roll commands of
    the legs the plan has on the ground. A load the plan does not know (the upper body's centre
    of mass 10 mm forward) bends the stance leg's servos and pitches the whole robot a little
    forward for as long as it walks; the swing foot's toe then meets the ground early and the
    steps land short. The proportional attitude feedback leaves that lean, the integral takes
    it out. It acts on the stance ankles only: the same offset on the swing ankle would turn
    the swing foot's toe down by it.

    Units: rad/rad, rad/(rad/s) and 1/s. The defaults (`BalanceGains()`, the thesis' hip path's)
    were chosen on the sensitivity table (docs/results.md): hip roll feedback did not help
    there, so it is off, and joint tracking on the roll joints too cost walks there, so it is
    on the pitch joints only. The preview path's (`PREVIEW_GAINS`) were chosen on randomised
    rollouts of its front (docs/results.md); `family_gains` picks a config's.
    """

    ankle_pitch: float = 0.3
    ankle_pitch_rate: float = 0.03
    ankle_roll: float = 0.3
    ankle_roll_rate: float = 0.03
    hip_pitch: float = 0.5
    hip_pitch_rate: float = 0.03
    hip_roll: float = 0.0
    hip_roll_rate: float = 0.0
    leg_pitch: float = 0.5
    leg_pitch_rate: float = 0.02
    feedforward_rate: float = 5.0
    lean_pitch: float = 0.0
    lean_roll: float = 0.0


# The preview path's plans are dynamically consistent (their ZMP stays on the feet), so the loop
# holds them stiffly and takes the lean out; on the thesis path's (ZMP 35-52 mm off) the same
# gains cost walks (docs/results.md), so its gains stay the defaults.
PREVIEW_GAINS = BalanceGains(leg_pitch=3.0, leg_pitch_rate=0.02, lean_pitch=3.0, lean_roll=3.0)


def family_gains(config=None) -> BalanceGains:
    """The balance gains of a `GaitConfig`'s gait family: PREVIEW_GAINS for hip_path "preview",
    else `BalanceGains()` (also for config None)."""
    return PREVIEW_GAINS if config is not None and config.hip_path == "preview" else BalanceGains()


LEAN_RANGE = 0.1  # [rad] the lean offset stays within +-this (a few degrees is all a walk needs)
FF_EPS = 1e-4  # [rad^2] keeps the adaptation's step finite where the plan feeds nothing forward
FF_SCALE_RANGE = (0.2, 3.0)  # the adaptive feed-forward's scale stays within these


# The joints the balance feedback moves, by (gain field, tilt axis). One sign rights the torso on
# both legs: the pitch joints of the two legs turn alike (NAO's conventions), and so do the roll
# joints (both about x).
_BALANCE_JOINTS = {
    ("ankle_pitch", "pitch"): [4, 10],
    ("hip_pitch", "pitch"): [2, 8],
    ("ankle_roll", "roll"): [5, 11],
    ("hip_roll", "roll"): [1, 7],
}


_LEG_PITCH = [2, 3, 4, 8, 9, 10]  # hip, knee and ankle pitch of both legs (JOINTS indices)


def _tilt(xp, quat):
    """(pitch, roll) [rad] of a torso orientation quat (..., 4) (w, x, y, z): its z axis's tilt
    towards world +x and -y, small-angle exact enough at the few degrees a walk shows."""
    w, x, y, z = (quat[..., i] for i in range(4))
    up_x = 2.0 * (x * z + w * y)
    up_y = 2.0 * (y * z - w * x)
    return xp.arcsin(xp.clip(up_x, -1.0, 1.0)), -xp.arcsin(xp.clip(up_y, -1.0, 1.0))


def balance_offsets(xp, quat, angvel, gains: BalanceGains, q_err=None, qd_err=None):
    """(..., 12) [rad] command offsets from the torso's attitude and the joints' tracking:
    quat (..., 4) (w, x, y, z) torso orientation in the world, angvel (..., 3) [rad/s] its
    angular velocity in the torso frame (MuJoCo's free-joint qvel); q_err, qd_err (..., 12)
    [rad, rad/s] planned minus measured joint angles and velocities (None: no joint tracking).
    xp: numpy or jax.numpy."""
    pitch, roll = _tilt(xp, quat)
    # Rates from the gyro (torso frame ~ world frame at the few degrees a walk shows).
    tilt = {"pitch": (pitch, angvel[..., 1]), "roll": (roll, angvel[..., 0])}
    out = 0.0
    for (name, axis), joints in _BALANCE_JOINTS.items():
        angle, rate = tilt[axis]
        on = np.zeros(12)
        on[joints] = 1.0
        gain, rate_gain = getattr(gains, name), getattr(gains, f"{name}_rate")
        out = out + xp.asarray(on, angle.dtype) * (gain * angle + rate_gain * rate)[..., None]
    if q_err is not None:
        on = np.zeros(12)
        on[_LEG_PITCH] = 1.0
        track = gains.leg_pitch * q_err + gains.leg_pitch_rate * qd_err
        out = out + xp.asarray(on, q_err.dtype) * track
    return out


_STANCE_ANKLES = ((4, 5), (10, 11))  # (pitch, roll) JOINTS indices of the left, right ankle
# (12, leg, axis): 1 where a joint is that leg's ankle about that axis (the lean's joints).
_LEAN_PICK = np.zeros((12, 2, 2))
for _leg, _joints in enumerate(_STANCE_ANKLES):
    for _axis, _j in enumerate(_joints):
        _LEAN_PICK[_j, _leg, _axis] = 1.0


def feedback_init(xp, shape=(), dtype=float):
    """The feedback's state at the start of a walk, (*shape, 3): the feed-forward scale (1)
    and the lean offsets about pitch and roll (0) [rad]."""
    return xp.concatenate([xp.ones((*shape, 1), dtype), xp.zeros((*shape, 2), dtype)], axis=-1)


def feedback_step(
    xp, state, quat, angvel, q_err, qd_err, ff, stance, gains: BalanceGains, dt: float
):
    """One control tick of `controller="feedforward+balance"`: (command offsets (..., 12)
    [rad], the new state (..., 3)).

    state (..., 3) the feedback's state so far (`feedback_init`: the adaptive feed-forward's
    scale, the lean offsets about pitch and roll [rad]); quat, angvel the torso's attitude and
    rate (`balance_offsets`); q_err, qd_err (..., 12) planned minus measured joint angles and
    velocities; ff (..., 12) [rad] this tick's fed-forward lag (command minus planned angle);
    stance (..., 2) the plan's left, right sole contact (1 on the ground, 0 in swing); dt [s]
    the control period. xp: numpy or jax.numpy.
    """
    scale, lean = state[..., :1], state[..., 1:]
    num = xp.sum(q_err * ff, axis=-1, keepdims=True)
    den = xp.sum(ff * ff, axis=-1, keepdims=True) + FF_EPS
    scale = xp.clip(scale + gains.feedforward_rate * dt * num / den, *FF_SCALE_RANGE)
    pitch, roll = _tilt(xp, quat)
    rate = xp.stack([gains.lean_pitch * pitch, gains.lean_roll * roll], axis=-1)
    lean = xp.clip(lean + dt * rate, -LEAN_RANGE, LEAN_RANGE)
    off = balance_offsets(xp, quat, angvel, gains, q_err, qd_err) + (scale - 1.0) * ff
    on = stance[..., :, None] * lean[..., None, :]  # (..., leg, axis): on the stance legs only
    off = off + xp.einsum("jla,...la->...j", xp.asarray(_LEAN_PICK, on.dtype), on)
    return off, xp.concatenate([scale, lean], axis=-1)
