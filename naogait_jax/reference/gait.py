"""Plain NumPy float64 reference implementation of the gait model (`docs/gait_model.md`).

The test oracle of the JAX pipeline and the "MATLAB-style" baseline of the benchmarks: one gait at
a time, vectorised over that gait's time samples, written from the specification only (it reads
`naogait_jax.gait.robot` for the robot's data and nothing of the JAX modules).

    from naogait_jax.reference import gait as ref
    plan = ref.plan_one((0.70, 0.0798, 0.020, 0.185, 0.0359, -0.0265))
    objectives, violation = ref.evaluate_one(params)      # (S [m], E [J], F_v [s/m]), float

Time derivatives without autodiff: the hip and ankle paths are polynomials, differentiated
analytically to position, velocity and acceleration "jets" at each sample time t. Everything
downstream (IK, forward kinematics, body centres of mass and orientations) is a smooth function
of the three path points, so it is evaluated at the Taylor-expanded path points
p(t) + pdot tau + pddot tau^2 / 2 for tau in {-2h, -h, 0, h, 2h} and differentiated by 5-point
central stencils in tau. That gives the exact first and second time derivatives at t up to the
stencil's O(h^4) truncation and rounding, even at the knots where the paths are only C2 (a stencil
over real times would pick up an O(h) error from the jump of the third derivative there).

Step h = JET_STEP = 1e-4 s. Rounding: about 5 eps |x| / h^2, i.e. ~3e-8 m/s^2 on the centre-of-mass
accelerations (positions are taken relative to the torso, |x| < 0.3 m) and ~1e-6 rad/s^2 on the
angular accelerations; ~1e-11 rad/s on qd. Truncation (h^4 f^(6) / 90 for the second derivative):
below 1e-12 for well-bent legs, but it grows near a straight knee, where the IK's arccos is
singular: for the seed's Table 5 gait (a rear knee straightening just before lift-off) the
differences between h = 2.5e-4 and 1e-4 are 3e-5 rad/s (qd), 3e-4 m/s^2, 6e-3 rad/s^2, 3e-7 m (ZMP),
3e-5 N m, i.e. the error at h = 1e-4 is about 40 times smaller than those. At a sample within 2h of
the instant a leg reaches full stretch (where the true knee rate is infinite) no finite value is
meaningful.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any

import numpy as np

from naogait_jax.gait import robot
from naogait_jax.reference import preview
from naogait_jax.reference.dynamics import (
    body_wrenches,
    joint_torques,
    support_margin,
    zmp,
)
from naogait_jax.reference.kinematics import BODY_NAMES, body_frames, leg_ik, vee
from naogait_jax.reference.paths import (
    contact,
    foot_path,
    hip_path,
    load_share,
    make_timeline,
)

__all__ = [
    "BODY_NAMES",
    "DEFAULT_CONFIG",
    "PARAM_LOWER",
    "PARAM_NAMES",
    "PARAM_UPPER",
    "ReferenceConfig",
    "evaluate_details",
    "evaluate_one",
    "plan_one",
]

PARAM_NAMES: tuple[str, ...] = ("T", "H", "Z1", "Z2", "Y", "Y1")
PARAM_LOWER = np.array([0.5, 0.0, 0.0, 0.180, 0.0, -0.050])  # seed §3.1, SI
PARAM_UPPER = np.array([1.0, 0.312, 0.020, robot.LEG_LENGTH, 0.100, 0.050])
# The doc's fast-walking bounds of hip_path "preview".
PREVIEW_LOWER = np.array([0.25, 0.0, 0.0, 0.140, 0.090, -0.010])
PREVIEW_UPPER = np.array([1.0, 0.100, 0.020, robot.LEG_LENGTH, 0.120, 0.020])
T_MIN = 0.05  # [s] internal clamp of the step period so the timeline stays valid
H_MIN_SPEED = 1e-3  # [m] F_v = T / max(H, 1 mm)
VIOLATION_SCALE = 0.01  # [m] the doc's length scale of the reach, zmp and ground terms

JET_STEP = 1e-4  # [s] stencil step h of the jets (see the module docstring)
_TAU = np.array([-2.0, -1.0, 0.0, 1.0, 2.0])
_D1 = np.array([1.0, -8.0, 0.0, 8.0, -1.0]) / 12.0  # first derivative, times 1/h
_D2 = np.array([-1.0, 16.0, -30.0, 16.0, -1.0]) / 12.0  # second derivative, times 1/h^2

SAGITTAL = robot.SAGITTAL
MAX_SPEED = np.tile(robot.JOINT_MAX_SPEED, 2)  # (12,) rad/s
MAX_TORQUE = np.tile(robot.JOINT_STALL_TORQUE, 2)  # (12,) N m, the motors' peak
ROTOR = np.tile(robot.JOINT_ARMATURE, 2)  # (12,) kg m^2, the geared rotors' inertia
VIOLATION_TERMS = ("bounds", "joint_limits", "reach", "zmp", "speed", "torque", "ground",
                   "clearance", "walk_speed")  # fmt: skip
SPEED_SCALE = 0.01  # [m/s] the doc's speed scale of the walk_speed term


@dataclass(frozen=True)
class ReferenceConfig:
    """The doc's fixed configuration table, with its defaults."""

    double_support_fraction: float | None = None  # None: the hip path family's
    n_steps: int = 5
    samples_per_step: int = 40
    start_duration: float = 1.0
    start_samples: int = 40
    stop_duration: float = 1.0
    stop_samples: int = 60
    foot_separation: float = 0.10
    stand_height: float = 0.200
    hip_x_offset: float = 0.0
    swing_profile: str | None = None  # None: the hip path family's
    hip_path: str = "seed"
    preview_passes: int = 2
    zmp_margin: float = 0.0
    gravity: float = 9.81
    min_clearance: float = 0.015
    min_speed: float = 0.03
    motor_torque_share: float | None = None  # None: |tau| <= stall; else the torque-speed line


DEFAULT_CONFIG = ReferenceConfig()


def _config(config: Any) -> Any:
    """None -> defaults; a mapping -> attribute access; any other object is used as it is."""
    if config is None:
        return DEFAULT_CONFIG
    if isinstance(config, Mapping):
        return SimpleNamespace(**{**DEFAULT_CONFIG.__dict__, **dict(config)})
    return config


def _params(params: Any) -> np.ndarray:
    """(6,) float64 (T, H, Z1, Z2, Y, Y1) from a sequence or an object with those attributes."""
    # Arrays have a `.T` attribute, so recognise parameter objects by their other fields.
    if all(hasattr(params, name) for name in PARAM_NAMES[1:]):
        values = [getattr(params, name) for name in PARAM_NAMES]
    else:
        values = list(np.asarray(params, dtype=np.float64).reshape(-1))
    p = np.array([float(np.asarray(v)) for v in values], dtype=np.float64)
    if p.shape != (6,):
        raise ValueError(f"expected 6 gait parameters, got {p.shape}")
    return p


def _stencil(values: np.ndarray, weights: np.ndarray, scale: float) -> np.ndarray:
    """Apply a 5-point stencil along the leading (tau) axis."""
    return np.tensordot(weights, values, axes=(0, 0)) / scale


def plan_one(params: Any, config: Any = None) -> dict[str, np.ndarray]:
    """Plan one walk: paths, joint angles, bodies, ZMP, support and torques at every sample.

    params: 6 floats (T [s], H [m], Z1 [m], Z2 [m], Y [m], Y1 [m]) or an object with those
    attributes; config: None (doc defaults), an object or a mapping with the doc's field names.
    Returns, with K samples (301 for the defaults):
      t (K,) [s]; dt (K,) [s] left-rectangle weights; steady (K,) bool (steps 2..n);
      hip (K, 3) hip midpoint, left_ankle / right_ankle (K, 3) planned ankle centres [m, world];
      q, qd (K, 12) [rad, rad/s] in robot.JOINTS order; out_of_reach (K, 2) [m] (left, right);
      com, com_acc (K, 13, 3) body centres of mass [m] and their accelerations [m/s^2];
      omega, alpha (K, 13, 3) body angular velocities [rad/s] and accelerations [rad/s^2];
      zmp, zmp_ref (K, 2) [m]; load_left (K,) lambda; contact (K, 2) bool (left, right);
      margin (K,) [m] signed ZMP distance to the support polygon (positive inside);
      tau (K, 12) [N m]; joint_pos, joint_axis (K, 12, 3) joint centres [m] and unit axes (world);
      sole_low (K, 2) [m] lowest sole point of each achieved foot (left, right).
    """
    cfg = _config(config)
    p = _params(params)
    T = max(float(p[0]), T_MIN)
    tl = make_timeline(T, cfg)
    t = tl.t
    if tl.n < 2:
        raise ValueError("n_steps must be >= 2 (the objectives use the steady steps 2..n)")

    hip = hip_path(t, p, tl, cfg)
    if getattr(cfg, "hip_path", "seed") != "preview":
        return _plan_on(hip, p, tl, cfg)
    # The preview path: the pendulum's, then corrected by the multibody ZMP's error against the
    # ZMP reference, summed over the passes (docs/gait_model.md, "Preview hip path").
    xy = preview.preview_hip_xy(t, p, tl, cfg)
    with_xy = lambda xy: tuple(
        np.concatenate([a, b[:, 2:]], -1) for a, b in zip(xy, hip, strict=True)
    )
    # The correction's knots: every other sample, and the last.
    knots = np.unique(np.concatenate([np.arange(0, len(t), 2), [len(t) - 1]]))
    pendulum = preview.zmp_reference(t, p, tl, cfg)[knots]
    u = np.zeros((len(knots), 2))
    for _ in range(int(getattr(cfg, "preview_passes", 2))):
        u = u - (_plan_on(with_xy(xy), p, tl, cfg)["zmp"][knots] - pendulum)
        xy = preview.preview_hip_xy(t, p, tl, cfg, correction=(t[knots], u))
    return _plan_on(with_xy(xy), p, tl, cfg)


def _plan_on(hip: tuple[np.ndarray, ...], p: np.ndarray, tl, cfg) -> dict[str, np.ndarray]:
    """`plan_one` for a given hip path (position, velocity, acceleration, each (K, 3))."""
    t = tl.t
    g = float(cfg.gravity)
    feet = [foot_path(t, side, p, tl, cfg) for side in ("left", "right")]

    # Jets: the path points at t + tau, Taylor-expanded to second order (exact derivatives at t).
    tau = (_TAU * JET_STEP)[:, None, None]

    def jet(path: tuple[np.ndarray, ...]) -> np.ndarray:
        return path[0][None] + path[1][None] * tau + 0.5 * path[2][None] * tau**2

    torso = jet(hip) + np.array([0.0, 0.0, robot.HIP_OFFSET_Z])  # (5, K, 3)
    q_l, oor_l = leg_ik(jet(feet[0]) - torso, "left")
    q_r, oor_r = leg_ik(jet(feet[1]) - torso, "right")
    q = np.concatenate([q_l, q_r], -1)  # (5, K, 12)
    fr = body_frames(q)  # positions relative to the torso origin

    h = JET_STEP
    torso0 = torso[2]
    com = torso0[:, None, :] + fr["com"][2]
    com_acc = hip[2][:, None, :] + _stencil(fr["com"], _D2, h * h)
    qd = _stencil(q, _D1, h)
    qdd = _stencil(q, _D2, h * h)
    rot = fr["rot"][2]
    rot_t = np.swapaxes(rot, -1, -2)
    # Rdot = [w] R and Rddot = ([alpha] + [w]^2) R; [w]^2 is symmetric, so the skew parts of
    # Rdot R^T and Rddot R^T give w and alpha.
    omega = vee(_stencil(fr["rot"], _D1, h) @ rot_t)
    alpha = vee(_stencil(fr["rot"], _D2, h * h) @ rot_t)

    z = zmp(com, com_acc, g)
    lam = load_share(t, tl)
    cont = contact(t, tl)
    centre_l = feet[0][0][:, :2] + robot.sole_center("left")[:2]
    centre_r = feet[1][0][:, :2] + robot.sole_center("right")[:2]
    z_ref = lam[:, None] * centre_l + (1.0 - lam[:, None]) * centre_r
    margin = support_margin(z, feet[0][0][:, :2], feet[1][0][:, :2], cont)

    force, moment = body_wrenches(com_acc, rot, omega, alpha, g)
    joint_pos = torso0[:, None, :] + fr["joint_pos"][2]
    joint_axis = fr["joint_axis"][2]
    torque = joint_torques(com, force, moment, joint_pos, joint_axis, lam)

    # Lowest sole point of each achieved foot (after any reach clamp): the sole rectangle's
    # corners through the foot link's orientation.
    hx = np.array([-robot.SOLE_BACK, robot.SOLE_FRONT])
    sole_low = []
    for side, col, body in (("left", 0, 6), ("right", 1, 12)):
        ys = robot.side_sign(side) * np.array([-robot.SOLE_INNER, robot.SOLE_OUTER])
        corners = np.array([[x, y, -robot.FOOT_HEIGHT] for x in hx for y in ys])  # (4, 3)
        ankle = torso0 + fr["ankle"][2][:, col]
        world = ankle[:, None, :] + np.einsum("kab,cb->kca", fr["rot"][2][:, body], corners)
        sole_low.append(world[..., 2].min(-1))

    return {
        "t": t,
        "dt": tl.dt,
        "steady": tl.steady,
        "hip": hip[0],
        "left_ankle": feet[0][0],
        "right_ankle": feet[1][0],
        "q": q[2],
        "qd": qd,
        "qdd": qdd,
        "out_of_reach": np.stack([oor_l[2], oor_r[2]], -1),
        "com": com,
        "com_acc": com_acc,
        "omega": omega,
        "alpha": alpha,
        "zmp": z,
        "zmp_ref": z_ref,
        "load_left": lam,
        "contact": cont,
        "margin": margin,
        "tau": torque,
        "joint_pos": joint_pos,
        "joint_axis": joint_axis,
        "sole_low": np.stack(sole_low, -1),
    }


def mid_swing_clearance(p: np.ndarray, cfg: Any) -> float:
    """[m] the lowest swing sole's height over the floor at the middle of its swings: the
    swing foot's path evaluated at each swing's midpoint, minus the foot height (the planned
    feet stay parallel to the floor), the least over the walk's swings."""
    tl = make_timeline(max(float(p[0]), T_MIN), cfg)
    lows = []
    for k in range(1, tl.n + 2):
        t_mid = np.array([tl.t_step[k - 1] + tl.T1 / 2.0])
        ankle = foot_path(t_mid, tl.swing_side(k), p, tl, cfg)[0]
        lows.append(float(ankle[0, 2]) - robot.FOOT_HEIGHT)
    return min(lows)


def violation_terms(p: np.ndarray, plan: dict[str, np.ndarray], cfg: Any) -> dict[str, float]:
    """The doc's constraint-violation terms (each >= 0, dimensionless) of one planned walk."""
    lower, upper = (
        (PREVIEW_LOWER, PREVIEW_UPPER)
        if getattr(cfg, "hip_path", "seed") == "preview"
        else (PARAM_LOWER, PARAM_UPPER)
    )
    bounds = np.sum((np.maximum(lower - p, 0.0) + np.maximum(p - upper, 0.0)) / (upper - lower))
    q = plan["q"]
    lo, hi = robot.JOINT_LIMITS[:, 0], robot.JOINT_LIMITS[:, 1]
    excess = np.maximum(np.maximum(q - hi, lo - q), 0.0).max(0)  # (12,) worst per joint
    swing_low = np.where(~plan["contact"], plan["sole_low"], np.inf)
    T = max(float(p[0]), T_MIN)
    terms = {
        "bounds": bounds,
        "joint_limits": excess.sum(),
        "reach": plan["out_of_reach"].sum(-1).max() / VIOLATION_SCALE,
        "zmp": np.maximum(float(cfg.zmp_margin) - plan["margin"], 0.0).max() / VIOLATION_SCALE,
        "speed": np.maximum(np.abs(plan["qd"]) / MAX_SPEED - 1.0, 0.0).max(),
        "torque": torque_excess(plan["tau"], plan["qd"], plan["qdd"], cfg.motor_torque_share),
        "ground": np.maximum(-swing_low, 0.0).max() / VIOLATION_SCALE,
        "clearance": max(
            float(getattr(cfg, "min_clearance", 0.0)) - mid_swing_clearance(p, cfg), 0.0
        )
        / VIOLATION_SCALE,  # fmt: skip
        "walk_speed": max(float(getattr(cfg, "min_speed", 0.0)) - float(p[1]) / T, 0.0)
        / SPEED_SCALE,
    }
    return {k: float(v) for k, v in terms.items()}


def torque_excess(tau: np.ndarray, qd: np.ndarray, qdd: np.ndarray, share: float | None) -> float:
    """The torque constraint's term: max over samples and joints of |tau| / stall - 1 (share
    None), or of |tau + rotor qdd + (stall / top speed) qd| / stall - share (the motor with its
    rotor's inertia and back-EMF); tau, qd, qdd (K, 12); 0 when within."""
    if share is None:
        load = np.abs(tau) / MAX_TORQUE - 1.0
    else:
        load = np.abs(tau + ROTOR * qdd + MAX_TORQUE / MAX_SPEED * qd) / MAX_TORQUE - float(share)
    return float(np.maximum(load, 0.0).max())


def evaluate_details(params: Any, config: Any = None) -> dict[str, float]:
    """Objectives, their companions and every violation term of one gait.

    Keys: S [m] (steady ZMP-error sum per steady step), S_mean [m] (mean ZMP error),
    E [J] (sagittal mechanical work per steady step), E_torque [N m] (mean sagittal sum |tau|),
    F_v [s/m], violation (sum of the terms), and the terms bounds, joint_limits, reach, zmp,
    speed, torque, ground, clearance, walk_speed.
    """
    cfg = _config(config)
    p = _params(params)
    plan = plan_one(p, cfg)
    steady = plan["steady"]
    n_steady = int(cfg.n_steps) - 1
    err = np.linalg.norm(plan["zmp"] - plan["zmp_ref"], axis=-1)[steady]
    tau_s = plan["tau"][steady][:, SAGITTAL]
    power = np.abs(tau_s * plan["qd"][steady][:, SAGITTAL]).sum(-1)
    T = max(float(p[0]), T_MIN)
    out = {
        "S": float(err.sum() / n_steady),
        "S_mean": float(err.mean()),
        "E": float((power * plan["dt"][steady]).sum() / n_steady),
        "E_torque": float(np.abs(tau_s).sum(-1).mean()),
        "F_v": T / max(float(p[1]), H_MIN_SPEED),
    }
    terms = violation_terms(p, plan, cfg)
    out["violation"] = float(sum(terms.values()))
    out.update(terms)
    return out


def evaluate_one(params: Any, config: Any = None) -> tuple[np.ndarray, float]:
    """(objectives (3,) float64 = (S [m], E [J], F_v [s/m]), violation float) of one gait."""
    d = evaluate_details(params, config)
    return np.array([d["S"], d["E"], d["F_v"]], dtype=np.float64), d["violation"]
