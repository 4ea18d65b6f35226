"""Joint commands for NAO's position servos: the plan as-is, or with the load fed forward.

A NAO joint is a P servo, tau = kp (q_cmd - q) (clipped to the stall torque), behind the motor's
back-EMF damping b qdot (`naogait_jax.model`). Commanded the planned angle, it can only push when
it lags: under the robot's weight it sags (about 2 deg at the knee with the model's gains), more
than a few millimetres of planned foot lift, and the gait skates instead of stepping. The
feed-forward command asks for the lag the load needs, so that at the planned motion the servo
gives the planned torque:

    q_cmd = q_plan + (tau_plan + b qdot_plan) / kp,

tau_plan being the planner's rigid-body inverse dynamics (`plan.walk_state`, the torques the
objectives score) and qdot_plan the planned joint velocity. The HipYawPitch pair is one motor
(the model ties the two joints and gives each half the motor's kp and damping), so both get one
command that delivers the pair's summed torque. docs/simulation.md derives and measures it.
"""

from __future__ import annotations

import numpy as np

from naogait_jax import model

CONTROLLERS = ("feedforward", "position")
"""`sim.simulate`'s controllers: "feedforward" (default) and "position" (the plan as command)."""

HIP_YAW_PITCH = (0, 6)  # JOINTS indices of the tied pair


def servo_gains() -> tuple[np.ndarray, np.ndarray]:
    """(kp (12,) [N m/rad], b (12,) [N m s/rad]) of the model's servos in `robot.JOINTS` order:
    each HipYawPitch joint carries half its motor's (as in models/nao_lower.xml)."""
    share = model.motor_share("left")
    kp = np.tile(model.position_gain() * share, 2)
    b = np.tile(model.joint_damping() * share, 2)
    return kp, b


def commands(
    q: np.ndarray,
    qd: np.ndarray,
    tau: np.ndarray,
    controller: str = "feedforward",
    kp: np.ndarray | None = None,
    damping: np.ndarray | None = None,
) -> np.ndarray:
    """Servo commands (..., 12) [rad] for planned angles q, velocities qd [rad/s] and torques tau
    [N m] (each (..., 12), `robot.JOINTS` order).

    controller: "feedforward" (q + (tau + b qd) / kp, the HipYawPitch pair sharing one command)
    or "position" (q itself). kp, damping: (12,) the gains the servos are assumed to have
    (default `servo_gains()`: the model's; a real NAO's differ, so the export takes them from
    the config). Not clipped to the joint ranges: the caller knows its limits.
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
    need = np.asarray(tau, float) + b * np.asarray(qd, float)  # (..., 12) torque the servo gives
    cmd = q + need / kp
    i, j = HIP_YAW_PITCH
    # One motor drives both: its command makes the pair's summed torque at the planned angles
    # (the plan keeps the two angles equal, so their mean is either).
    pair = (q[..., i] + q[..., j]) / 2 + (need[..., i] + need[..., j]) / (kp[i] + kp[j])
    cmd[..., i] = cmd[..., j] = pair
    return cmd
