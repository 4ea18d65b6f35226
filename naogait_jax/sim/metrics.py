"""Scores of simulated walks, one NumPy definition for every backend.

`SimMetrics` (per gait, with the "walks" verdict and its WALK_* thresholds) and the per-tick
`SimTrace`, both computed by `_metrics` from a rollout's per-tick observations and per-substep
accumulators; `metrics_table` lists the metrics as plain dicts (e.g. for a CSV writer).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from naogait_jax.gait import robot
from naogait_jax.gait.params import GaitConfig
from naogait_jax.sim.control_grid import _Reference
from naogait_jax.sim.layout import _Layout

FALL_HEIGHT_FRACTION = 0.8  # fell: torso height below this fraction of the planned height ...
FALL_TILT_DEG = 30.0  # ... or the torso tilted more than this from upright
COP_MIN_LOAD = 0.2  # COP compared only while the floor carries >= this share of the weight
# The "walks" verdict (SimMetrics.walks): a gait walks as planned when it does not fall and ...
WALK_SPEED_TOL = 0.10  # ... its steady forward speed is within 10% of the planned H / T,
WALK_SWING_LOAD = 0.05  # ... the planned swing sole carries at most 5% of the weight on average,
WALK_NET_SLIP = 0.010  # [m] ... and the stance soles creep at most 10 mm a step (net).


class SimMetrics(NamedTuple):
    """Scores of simulated walks, one entry per gait: every field is an (N,) NumPy array.

    fell: bool, the torso dropped below FALL_HEIGHT_FRACTION of its planned height or tilted
      more than FALL_TILT_DEG; fall_time [s]: the first such tick (NaN if it never fell).
    flagged: bool, the plan itself asks the impossible (a leg out of reach by > 1 mm, a joint
      target outside its range by > 1 mrad, or non-finite angles).
    forward_speed [m/s]: torso advance over the steady steps (steps 2..n, a whole number of
      cycles) / their duration; NaN if it fell before the steady phase ended.
    planned_speed [m/s]: H / T.
    joint_rmse [rad]: RMS of simulated - planned angles over the 12 joints and the ticks before
      any fall (the seed's ADAMS-vs-MATLAB comparison).
    cop_rmse [m]: RMS distance of the centre of pressure (from the sole contact forces) to the
      planned ZMP, both relative to the feet (the planned ZMP moved by the load-weighted drift
      of the soles from their planned places), over the ticks before any fall where the floor
      carries >= COP_MIN_LOAD of the weight; cop_rmse_world [m]: the same in the world frame
      (includes the robot's lag behind its plan).
    slip [m]: horizontal path length of the soles while the plan has them on the ground (both
      feet summed, before any fall).
    peak_torque_ratio: max over joints and physics steps of |actuator torque| / force limit
      (the motor's stall torque; 1 = saturated).
    energy [J]: sum over joints of the integral of |tau q_dot| over the whole rollout, tau the
      motor's net joint torque (the clipped P term minus the back-EMF damping).
    energy_per_step [J]: the same over the six sagittal joints and the steady steps, divided by
      their number: the simulated counterpart of the planner's objective E.
    max_tilt [rad]: largest torso tilt from upright over the whole rollout.
    speed_ratio: forward_speed / planned_speed (NaN if it fell before the steady phase ended or
      plans no speed).
    swing_load: mean normal force on the planned swing sole over the ticks of planned single
      support in the steady steps (before any fall), over the body weight (NaN if none).
    net_slip [m per step]: each stance phase's net horizontal displacement of its sole (start to
      end of the phase, before any fall), summed over both soles and divided by the planned
      number of steps (swings).
    walks: bool, the verdict: not flagged, not fallen, |speed_ratio - 1| <= WALK_SPEED_TOL,
      swing_load <= WALK_SWING_LOAD and net_slip <= WALK_NET_SLIP.
    """

    fell: np.ndarray
    fall_time: np.ndarray
    flagged: np.ndarray
    forward_speed: np.ndarray
    planned_speed: np.ndarray
    joint_rmse: np.ndarray
    cop_rmse: np.ndarray
    cop_rmse_world: np.ndarray
    slip: np.ndarray
    peak_torque_ratio: np.ndarray
    energy: np.ndarray
    energy_per_step: np.ndarray
    max_tilt: np.ndarray
    speed_ratio: np.ndarray
    swing_load: np.ndarray
    net_slip: np.ndarray
    walks: np.ndarray


class SimTrace(NamedTuple):
    """Per-tick traces of simulated walks (N gaits, K + 1 ticks t_k = k / control_rate).

    t (K+1,) [s]; torso_pos (N, K+1, 3) [m]; tilt, yaw (N, K+1) [rad]; q, q_plan (N, K+1, 12) [rad];
    cop (N, K+1, 2) [m] (NaN without load); zmp_plan (N, K+1, 2) [m]; foot_force (N, K+1, 2)
    normal force under the left, right sole [N]; sole_pos (N, K+1, 2, 3) [m]; sole_plan
    (N, K+1, 2, 2) planned sole centres xy [m]; contact_plan
    (N, K+1, 2) bool; torso_z_plan (N, K+1) [m]; peak_torque (N, 12) [N m]; steady (N, 2)
    [s] start and end of the steady steps; t_end (N,) [s] end of each planned walk; qpos
    (N, K+1, nq) MuJoCo qpos (with record_qpos only, else None).
    Sensor values (forces, sole positions) are those of the last physics step of a tick.
    """

    t: np.ndarray
    torso_pos: np.ndarray
    tilt: np.ndarray
    yaw: np.ndarray
    q: np.ndarray
    q_plan: np.ndarray
    cop: np.ndarray
    zmp_plan: np.ndarray
    foot_force: np.ndarray
    sole_pos: np.ndarray
    sole_plan: np.ndarray
    contact_plan: np.ndarray
    torso_z_plan: np.ndarray
    peak_torque: np.ndarray
    steady: np.ndarray
    t_end: np.ndarray
    qpos: np.ndarray | None = None


# --- metrics (shared by both backends) -----------------------------------------------------------
def _swing_load(ref: _Reference, force: np.ndarray, alive: np.ndarray, config: GaitConfig):
    """(N,) mean normal force on the planned swing sole over the steady single-support ticks
    before any fall, over the body weight (NaN where there is no such tick)."""
    t = ref.t[None, :]
    single = (ref.contact.sum(-1) == 1) & alive  # (N, K+1)
    single &= (t >= ref.steady[:, :1]) & (t < ref.steady[:, 1:])
    swing = np.sum(np.where(ref.contact, 0.0, force), axis=-1)  # (N, K+1) [N]
    cnt = single.sum(axis=1)
    mean = np.where(single, swing, 0.0).sum(axis=1) / np.maximum(cnt, 1)
    return np.where(cnt > 0, mean / (robot.TOTAL_MASS * config.gravity), np.nan)


def _net_slip(contact: np.ndarray, sole_xy: np.ndarray, alive: np.ndarray) -> np.ndarray:
    """(N,) [m per step] sum over stance phases of |net sole displacement| / planned swings.

    contact (N, K+1, 2) planned; sole_xy (N, K+1, 2, 2) simulated; alive (N, K+1). A phase's net
    displacement is the sum of its tick-to-tick moves (ticks in contact at both ends, alive).
    """
    n, kp1, _ = contact.shape
    move = np.nan_to_num(np.diff(sole_xy, axis=1))  # (N, K, 2 soles, 2)
    on = contact[:, 1:] & contact[:, :-1] & alive[:, 1:, None]  # (N, K, 2)
    phase = np.cumsum(contact[:, 1:] & ~contact[:, :-1], axis=1)  # touchdowns so far
    net = np.zeros((n, 2, kp1, 2))  # per gait, sole, phase: the summed moves
    g, k, f = np.nonzero(on)
    np.add.at(net, (g, f, phase[g, k, f]), move[g, k, f])
    swings = np.sum(contact[:, :-1] & ~contact[:, 1:], axis=(1, 2))  # lift-offs
    return np.linalg.norm(net, axis=-1).sum(axis=(1, 2)) / np.maximum(swings, 1)


def _metrics(ref: _Reference, obs: dict, acc: dict, lay: _Layout, config: GaitConfig):
    """SimMetrics and SimTrace from the observations (N, K+1, ...) and accumulators (N, ...)."""
    t = ref.t
    z_plan = ref.hip[..., 2] + robot.HIP_OFFSET_Z
    tilt = np.arccos(np.clip(obs["up_z"], -1.0, 1.0))
    bad = ~np.all(np.isfinite(obs["torso_pos"]), axis=-1)  # a diverged rollout counts as a fall
    down = (obs["torso_pos"][..., 2] < FALL_HEIGHT_FRACTION * z_plan) | (
        tilt > math.radians(FALL_TILT_DEG)
    )
    down |= bad
    fell = down.any(axis=1)
    first = np.argmax(down, axis=1)
    fall_time = np.where(fell, t[first], np.nan)
    alive = t[None, :] < np.where(fell, fall_time, np.inf)[:, None]  # (N, K+1)

    def masked_rms(sq: np.ndarray, mask: np.ndarray) -> np.ndarray:
        cnt = mask.sum(axis=1)
        return np.sqrt(np.where(mask, sq, 0.0).sum(axis=1) / np.maximum(cnt, 1))

    joint_rmse = masked_rms(np.mean((obs["q"] - ref.q) ** 2, axis=-1), alive)

    force = obs["force"]  # (N, K+1, 2)
    total = force.sum(-1)
    loaded = total >= COP_MIN_LOAD * robot.TOTAL_MASS * config.gravity
    cop = obs["moment"].sum(-2) / np.where(loaded, total, 1.0)[..., None]
    cop = np.where(loaded[..., None], cop, np.nan)
    cop_sq = np.sum((np.nan_to_num(cop) - ref.zmp) ** 2, axis=-1)
    cop_rmse_world = masked_rms(cop_sq, alive & loaded)
    # Foot-relative: move the planned ZMP with the soles' drift from their planned places
    # (load-weighted), so a robot that lags behind its plan is not scored as a COP error.
    drift = obs["sole_pos"][..., :2] - ref.sole  # (N, K+1, 2 feet, 2)
    w = force / np.where(loaded, total, 1.0)[..., None]
    drift = np.sum(w[..., None] * np.nan_to_num(drift), axis=-2)
    cop_rel_sq = np.sum((np.nan_to_num(cop) - ref.zmp - drift) ** 2, axis=-1)
    cop_rmse = masked_rms(cop_rel_sq, alive & loaded)

    sole_xy = obs["sole_pos"][..., :2]  # (N, K+1, 2 feet, 2)
    step = np.linalg.norm(np.diff(sole_xy, axis=1), axis=-1)  # (N, K, 2)
    on = ref.contact[:, 1:] & ref.contact[:, :-1] & alive[:, 1:, None]
    slip = np.where(on, np.nan_to_num(step), 0.0).sum(axis=(1, 2))

    x = obs["torso_pos"][..., 0]
    a, b = ref.steady[:, 0], ref.steady[:, 1]
    x_a = np.array([np.interp(a[i], t, x[i]) for i in range(len(a))])
    x_b = np.array([np.interp(b[i], t, x[i]) for i in range(len(b))])
    ok = ~fell | (fall_time > b)
    forward_speed = np.where(ok, (x_b - x_a) / (b - a), np.nan)

    planned = ref.planned_speed
    with np.errstate(invalid="ignore", divide="ignore"):
        speed_ratio = np.where(planned > 0, forward_speed / planned, np.nan)
    swing_load = _swing_load(ref, force, alive, config)
    net_slip = _net_slip(ref.contact, sole_xy, alive)
    walks = (  # NaN compares False: a NaN metric does not walk
        ~fell
        & ~ref.flagged
        & (np.abs(speed_ratio - 1.0) <= WALK_SPEED_TOL)
        & (swing_load <= WALK_SWING_LOAD)
        & (net_slip <= WALK_NET_SLIP)
    )
    n_steady = config.n_steps - 1
    metrics = SimMetrics(
        fell=fell,
        fall_time=fall_time,
        flagged=ref.flagged.copy(),
        forward_speed=forward_speed,
        planned_speed=ref.planned_speed,
        joint_rmse=joint_rmse,
        cop_rmse=cop_rmse,
        cop_rmse_world=cop_rmse_world,
        slip=slip,
        peak_torque_ratio=np.max(acc["peak_torque"] / lay.force_limit, axis=-1),
        energy=acc["energy"],
        energy_per_step=acc["energy_steady"] / n_steady,
        max_tilt=tilt.max(axis=1),
        speed_ratio=speed_ratio,
        swing_load=swing_load,
        net_slip=net_slip,
        walks=walks,
    )
    trace = SimTrace(
        t=t,
        torso_pos=obs["torso_pos"],
        tilt=tilt,
        yaw=obs["yaw"],
        q=obs["q"],
        q_plan=ref.q,
        cop=cop,
        zmp_plan=ref.zmp,
        foot_force=force,
        sole_pos=obs["sole_pos"],
        sole_plan=ref.sole,
        contact_plan=ref.contact,
        torso_z_plan=z_plan,
        peak_torque=acc["peak_torque"],
        steady=ref.steady,
        t_end=ref.t_end,
        qpos=obs.get("qpos"),
    )
    return metrics, trace


def metrics_table(metrics: SimMetrics) -> list[dict]:
    """One dict per gait (plain Python numbers), e.g. for a CSV writer."""
    n = len(metrics.fell)
    return [{k: v[i].item() for k, v in metrics._asdict().items()} for i in range(n)]
