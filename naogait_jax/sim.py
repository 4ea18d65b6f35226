"""Dynamic verification of planned gaits in MuJoCo: batched MJX rollouts and a native CPU path.

`simulate(params)` walks every gait of a batch in the MuJoCo model (models/nao_lower.xml), from
the planned initial pose, with servo commands at the NAO control rate (100 Hz): by default the
planned angles with the planned load fed forward (`naogait_jax.servo`; docs/simulation.md), and
scores the rollout (`SimMetrics`, with the "walks" verdict). Three backends run the same physics:

- "mjx": one jit-compiled function, `jax.vmap` over gaits of a `lax.scan` over control ticks with
  an inner `lax.scan` over the physics substeps of a tick (float32 unless x64 is on);
- "warp": the same function with MJX's MuJoCo Warp implementation of the physics step (NVIDIA
  Warp kernels called from JAX; float32; on a GPU each step replays one staged CUDA graph,
  `mjx_model`; needs `pip install 'naogait_jax[warp]'`);
- "native": `mujoco.rollout` (C, multithreaded, float64) on the CPU.

Both return the same per-tick observations (`_observe`) and per-substep accumulators
(`_accumulate`), and one NumPy function (`_metrics`) scores them, so the metric definitions are
shared exactly. What is read from the physics comes from MuJoCo sensors added to the model by
`sim_model` (actuator forces, sole positions, the sole-floor contacts), which both backends
compute alike.

Control: the reference is the plan's servo commands sampled at the control ticks
t_k = k / control_rate (with controller "feedforward+balance" moved at each tick by the torso's
attitude).
interpolation="hold" (default) keeps ctrl = q_plan(t_k) over [t_k, t_k+1) (zero-order hold, as
NAO's 10 ms joint command cycle does); "linear" interpolates q_plan(t_k) -> q_plan(t_k+1) over
the physics substeps of the tick.
"""

from __future__ import annotations

import functools
import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from naogait_jax import model as nm
from naogait_jax import robot, servo, xla_options
from naogait_jax import sharding as shd
from naogait_jax.params import DEFAULT_CONFIG, GaitConfig, GaitParams
from naogait_jax.plan import plan_at
from naogait_jax.trajectory import timeline

SAGITTAL = np.array([2, 3, 4, 8, 9, 10])  # HipPitch, KneePitch, AnklePitch of both legs
CONTACT_SLOTS = 4  # contacts read per sole (a box on a plane makes at most 4)
FALL_HEIGHT_FRACTION = 0.8  # fell: torso height below this fraction of the planned height ...
FALL_TILT_DEG = 30.0  # ... or the torso tilted more than this from upright
COP_MIN_LOAD = 0.2  # COP compared only while the floor carries >= this share of the weight
PLAN_REACH_TOL = 1e-3  # [m] a plan whose leg is further out of reach is flagged
PLAN_RANGE_TOL = 1e-3  # [rad] a target further outside the joint range (clipped) is flagged
_SOLE_OFFSET = np.stack([robot.sole_center(s)[:2] for s in robot.SIDES])  # (2, 2) ankle -> sole
NATIVE_CHUNK_BYTES = 256 * 2**20  # host memory for one chunk of native rollout output
DEFAULT_STEADY_STEPS = 10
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
    max_tilt [rad]: largest torso tilt from upright before any fall (the whole rollout if fell).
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


# --- the simulation model ------------------------------------------------------------------------
class ModelError(NamedTuple):
    """How the simulated robot differs from the planner's model (sensitivity and robustness
    studies); the commands still assume the nominal robot. Defaults: none.

    kp_scale: every servo's position gain times this; mass_scale: every body's mass and inertia
    times this; torso_com: (3,) [m] shift of the torso's centre of mass (torso frame; x forward);
    friction: the soles' sliding friction coefficient (None: the model's FOOT_FRICTION).
    """

    kp_scale: float = 1.0
    mass_scale: float = 1.0
    torso_com: tuple[float, float, float] = (0.0, 0.0, 0.0)
    friction: float | None = None


def _apply_model_error(m: mujoco.MjModel, e: ModelError) -> None:
    if not (e.kp_scale > 0 and e.mass_scale > 0 and (e.friction is None or e.friction > 0)):
        raise ValueError(f"model error needs positive scales and friction, got {e}")
    if e.kp_scale != 1.0:  # position actuator: gain kp, bias -kp q
        m.actuator_gainprm[:, 0] *= e.kp_scale
        m.actuator_biasprm[:, 1] *= e.kp_scale
    if e.mass_scale != 1.0:
        m.body_mass[1:] *= e.mass_scale
        m.body_inertia[1:] *= e.mass_scale
    if any(e.torso_com):
        m.body_ipos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "torso")] += e.torso_com
    if e.friction is not None:
        for p in ("l", "r"):
            m.geom_friction[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"{p}_sole"), 0] = (
                e.friction
            )


NOMINAL = ModelError()  # the planner's robot


class _Layout(NamedTuple):
    """Static indices into qpos, qvel and sensordata of a `sim_model` (host NumPy)."""

    qpos_joints: np.ndarray  # (12,)
    dof_joints: np.ndarray  # (12,)
    root: int  # qpos index of the torso position; its quaternion follows
    root_dof: int  # qvel index of the torso's linear velocity; its angular velocity follows
    tau: np.ndarray  # (12,) sensordata of the actuator forces
    sole: np.ndarray  # (2, 3) sensordata of the left, right sole positions
    contact: np.ndarray  # (2, CONTACT_SLOTS, 6) per slot: force (3, contact frame), pos (3)
    damping: np.ndarray  # (12,) joint damping [N m s/rad]
    force_limit: np.ndarray  # (12,) actuator force limit [N m]
    dt: float


@functools.lru_cache(maxsize=16)
def sim_model(
    timestep: float | None = None,
    iterations: int | None = None,
    ls_iterations: int | None = None,
    kp_scale: float = 1.0,
    path: str | None = None,
    tolerance: float | None = None,
    model_error: ModelError = NOMINAL,
) -> mujoco.MjModel:
    """The NAO model with the sensors the metrics read, and optional solver / gain overrides.

    Adds, per joint, an `actuatorfrc` sensor ("tau_<joint>"); per sole a `framepos` sensor
    ("<l|r>_sole_pos") and a `contact` sensor ("<l|r>_sole_contact": the CONTACT_SLOTS
    deepest sole-floor contacts, force in the contact frame and position). timestep [s],
    iterations, ls_iterations, tolerance: solver settings (default: the model file's); kp_scale
    scales every position gain (for controller studies), and `model_error` perturbs the robot
    further (`ModelError`). Cached: equal arguments give the same object.
    """
    spec = mujoco.MjSpec.from_file(str(path or nm.model_path()))
    for j in robot.JOINTS:
        s = spec.add_sensor()
        s.name, s.type = f"tau_{j}", mujoco.mjtSensor.mjSENS_ACTUATORFRC
        s.objtype, s.objname = mujoco.mjtObj.mjOBJ_ACTUATOR, j
    for p in ("l", "r"):
        s = spec.add_sensor()
        s.name, s.type = f"{p}_sole_pos", mujoco.mjtSensor.mjSENS_FRAMEPOS
        s.objtype, s.objname = mujoco.mjtObj.mjOBJ_SITE, f"{p}_sole"
    for p in ("l", "r"):
        s = spec.add_sensor()
        s.name, s.type = f"{p}_sole_contact", mujoco.mjtSensor.mjSENS_CONTACT
        s.objtype, s.objname = mujoco.mjtObj.mjOBJ_GEOM, f"{p}_sole"
        s.reftype, s.refname = mujoco.mjtObj.mjOBJ_GEOM, "floor"
        # data = force | pos; reduce = mindist (MJX filters the matching contacts only so);
        # CONTACT_SLOTS slots
        s.intprm[0], s.intprm[1], s.intprm[2] = (1 << 1) | (1 << 4), 1, CONTACT_SLOTS
    m = spec.compile()
    if timestep is not None:
        m.opt.timestep = timestep
    if iterations is not None:
        m.opt.iterations = iterations
    if ls_iterations is not None:
        m.opt.ls_iterations = ls_iterations
    if tolerance is not None:
        m.opt.tolerance = tolerance
    e = model_error._replace(kp_scale=model_error.kp_scale * kp_scale)
    _apply_model_error(m, e)
    return m


def _layout(m: mujoco.MjModel) -> _Layout:
    def adr(name: str, n: int) -> np.ndarray:
        i = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, name)
        if i < 0:
            raise KeyError(f"model lacks sensor {name!r}: build it with sim.sim_model()")
        return m.sensor_adr[i] + np.arange(n)

    tau = np.concatenate([adr(f"tau_{j}", 1) for j in robot.JOINTS])
    sole = np.stack([adr(f"{p}_sole_pos", 3) for p in ("l", "r")])
    contact = np.stack([adr(f"{p}_sole_contact", 6 * CONTACT_SLOTS) for p in ("l", "r")])
    act = nm.actuator_indices(m)
    dofs = nm.joint_dof_indices(m)
    return _Layout(
        qpos_joints=nm.joint_qpos_indices(m),
        dof_joints=dofs,
        root=nm.root_qpos_index(m),
        root_dof=int(m.jnt_dofadr[nm.joint_id(m, "root")]),
        tau=tau,
        sole=sole,
        contact=contact.reshape(2, CONTACT_SLOTS, 6),
        damping=np.asarray(m.dof_damping[dofs], float),
        force_limit=np.asarray(m.actuator_forcerange[act, 1], float),
        dt=float(m.opt.timestep),
    )


# --- what both backends read from the physics (xp = numpy or jax.numpy) ------------------------
def _observe(xp: Any, qpos: Any, sens: Any, lay: _Layout, with_qpos: bool = False) -> dict:
    """Per-tick observation from qpos (..., nq) and sensordata (..., ns); leading axes free.

    Returns torso_pos (..., 3), up_z (...) = cos(tilt), yaw (...) [rad], q (..., 12),
    sole_pos (..., 2, 3), force (..., 2) normal force per sole [N], moment (..., 2, 2) sum of
    normal force x contact xy per sole [N m] (COP = moment / force; kept linear so the feet can
    be combined later); with_qpos also the whole qpos (..., nq) (for rendering).
    """
    r = lay.root
    quat = qpos[..., r + 3 : r + 7]
    w, x, y, z = (quat[..., i] for i in range(4))
    up_z = 1.0 - 2.0 * (x**2 + y**2)  # world z of the torso z axis
    yaw = xp.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y**2 + z**2))
    con = sens[..., lay.contact]  # (..., 2, slots, 6)
    fn = xp.abs(con[..., 0])  # normal component, contact frame (unused slots are zero)
    force = xp.sum(fn, axis=-1)
    moment = xp.sum(fn[..., None] * con[..., 3:5], axis=-2)
    extra = dict(qpos=qpos) if with_qpos else {}
    return dict(
        **extra,
        torso_pos=qpos[..., r : r + 3],
        up_z=up_z,
        yaw=yaw,
        q=qpos[..., lay.qpos_joints],
        sole_pos=sens[..., lay.sole],
        force=force,
        moment=moment,
    )


def _step_terms(xp: Any, sens: Any, qvel_pre: Any, lay: _Layout) -> tuple[Any, Any]:
    """Joint power terms of one physics step: (|tau_net qdot| (..., 12) [W], |tau_act| (..., 12)).

    sens: sensordata of the step (computed at its start state); qvel_pre: (..., nv) velocities at
    the start of the step. tau_net = actuator torque - damping qdot (the motor's back-EMF).
    """
    tau = sens[..., lay.tau]
    qd = qvel_pre[..., lay.dof_joints]
    return xp.abs((tau - lay.damping * qd) * qd), xp.abs(tau)


# --- planning on the control grid ----------------------------------------------------------------
@functools.lru_cache(maxsize=8)
def _plan_fn(config: GaitConfig):
    """jit(vmap(plan_at)) over gaits, keeping what the simulation needs."""

    def one(p: GaitParams, times: jnp.ndarray):
        s = plan_at(p, times, config)
        return s.q, s.qd, s.tau, s.hip, s.ankles, s.zmp, s.contact, s.out_of_reach

    return xla_options.jit(jax.vmap(one, in_axes=(0, None)))


@functools.lru_cache(maxsize=8)
def _timeline_fn(config: GaitConfig):
    def one(p: GaitParams):
        tl = timeline(p, config)
        return tl.step_start, tl.t_end

    return xla_options.jit(jax.vmap(one))


def _batch_params(params: GaitParams) -> GaitParams:
    """Fields as (N,) float arrays (scalars broadcast to N = 1 or to the others' N)."""
    arrs = [np.atleast_1d(np.asarray(v, dtype=float)) for v in params]
    n = max(a.shape[0] for a in arrs)
    return GaitParams(*(jnp.asarray(np.broadcast_to(a, (n,))) for a in arrs))


def sim_config(config: GaitConfig | None = None, steady_steps: int | None = None) -> GaitConfig:
    """The walk config simulated: `config` (default DEFAULT_CONFIG) with n_steps set to
    steady_steps + 1 (default DEFAULT_STEADY_STEPS when no config is given, else config's own)."""
    if config is None:
        config = DEFAULT_CONFIG
        steady_steps = DEFAULT_STEADY_STEPS if steady_steps is None else steady_steps
    if steady_steps is not None:
        config = config.replace(n_steps=int(steady_steps) + 1)
    return config


class _Reference(NamedTuple):
    """The planned walks on the control grid (host NumPy, float64)."""

    t: np.ndarray  # (K+1,)
    q: np.ndarray  # (N, K+1, 12) planned joint angles (clipped to the ranges)
    ctrl: np.ndarray  # (N, K+1, 12) the servo commands (`servo.commands`, clipped to ctrlrange)
    hip: np.ndarray  # (N, K+1, 3)
    sole: np.ndarray  # (N, K+1, 2, 2) planned left, right sole centres xy
    zmp: np.ndarray  # (N, K+1, 2)
    contact: np.ndarray  # (N, K+1, 2)
    flagged: np.ndarray  # (N,)
    steady: np.ndarray  # (N, 2)
    t_end: np.ndarray  # (N,)
    planned_speed: np.ndarray  # (N,)


def _reference(
    params: GaitParams,
    config: GaitConfig,
    rate: float,
    settle_time: float,
    m: mujoco.MjModel,
    controller: str = "feedforward",
) -> _Reference:
    p = _batch_params(params)
    starts, t_end = (np.asarray(a, float) for a in _timeline_fn(config)(p))
    n = config.n_steps
    # One common grid: the longest walk plus settle_time; shorter walks hold their final pose.
    n_ticks = int(math.ceil((float(np.max(t_end)) + settle_time) * rate - 1e-9))
    t = np.arange(n_ticks + 1) / rate
    q, qd, tau, hip, ankles, zmp, contact, miss = (
        np.asarray(a, float) for a in _plan_fn(config)(p, jnp.asarray(t, p.T.dtype))
    )
    contact = contact.astype(bool)
    act = nm.actuator_indices(m)
    lo, hi = m.actuator_ctrlrange[act, 0], m.actuator_ctrlrange[act, 1]
    finite = np.all(np.isfinite(q), axis=(1, 2))
    beyond = np.maximum(lo - q, q - hi).max(axis=(1, 2), initial=0.0)
    flagged = ~finite | (miss.max(axis=(1, 2)) > PLAN_REACH_TOL) | (beyond > PLAN_RANGE_TOL)
    q = np.where(np.isfinite(q), q, 0.0)
    q = np.clip(q, lo, hi)  # what the actuators would do anyway (ctrllimited)
    q[..., 6] = q[..., 0]  # one motor drives both HipYawPitch joints: equal commands
    # The servos' load is fed forward with the gains the model file gives them (what the
    # commands assume), whatever kp_scale makes of the simulated servos.
    finite_plan = lambda a: np.where(np.isfinite(a), a, 0.0)
    ctrl = servo.commands(q, finite_plan(qd), finite_plan(tau), controller)
    ctrl = np.clip(ctrl, lo, hi)
    T = np.maximum(np.asarray(p.T, float), 0.05)
    return _Reference(
        t=t,
        q=q,
        ctrl=ctrl,
        hip=hip,
        sole=ankles[..., :2] + _SOLE_OFFSET,
        zmp=zmp,
        contact=contact,
        flagged=flagged,
        steady=np.stack([starts[:, 1], starts[:, n]], axis=1),
        t_end=t_end,
        planned_speed=np.asarray(p.H, float) / T,
    )


def initial_state(m: mujoco.MjModel, q12: np.ndarray, hip: np.ndarray) -> np.ndarray:
    """(nq,) qpos of the planned initial pose: joint angles q12 (12,) [rad], torso upright at
    hip (3,) + (0, 0, HIP_OFFSET_Z) [m], then lowered or raised so the soles (mean of the two)
    sit exactly at z = 0."""
    d = mujoco.MjData(m)
    torso = np.asarray(hip, float) + np.array([0.0, 0.0, robot.HIP_OFFSET_Z])
    d.qpos[:] = nm.qpos_from_joint_angles(m, np.asarray(q12, float), torso)
    mujoco.mj_kinematics(m, d)
    soles = [d.site_xpos[nm.site_id(m, f"{p}_sole")][2] for p in ("l", "r")]
    d.qpos[nm.root_qpos_index(m) + 2] -= float(np.mean(soles))
    return d.qpos.copy()


def _initial_obs(
    m: mujoco.MjModel, qpos0: np.ndarray, ctrl0: np.ndarray, with_qpos: bool = False
) -> dict:
    """Observation (N, ...) of the initial states (at rest, commands ctrl0 (N, 12)), from
    mj_forward: the first tick of both backends."""
    lay = _layout(m)
    d = mujoco.MjData(m)
    sens = np.zeros((len(qpos0), m.nsensordata))
    for i in range(len(qpos0)):
        mujoco.mj_resetData(m, d)
        d.qpos[:] = qpos0[i]
        d.ctrl[nm.actuator_indices(m)] = ctrl0[i]
        mujoco.mj_forward(m, d)
        sens[i] = d.sensordata
    return _observe(np, np.asarray(qpos0, float), sens, lay, with_qpos)


# --- native MuJoCo backend -----------------------------------------------------------------------
def _native_rollout(
    m: mujoco.MjModel,
    qpos0: np.ndarray,
    ctrl: np.ndarray,
    nsub: int,
    linear: bool,
    steady: np.ndarray,
    nthread: int,
    with_qpos: bool = False,
    balance: servo.BalanceGains | None = None,
) -> tuple[dict, dict]:
    """Roll out N gaits with mujoco.rollout from rest at qpos0 (N, nq).

    ctrl (N, K+1, 12) reference at the ticks; steady (N, 2) energy window [s]; balance: the
    torso-attitude feedback's gains (None: open loop). Returns (observations (N, K, ...) at the
    end of every tick, accumulators (N, ...)).
    """
    from mujoco import rollout as mjr

    lay = _layout(m)
    n, kp1, _ = ctrl.shape
    n_ticks = kp1 - 1
    nstep = n_ticks * nsub
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    nstate = mujoco.mj_stateSize(m, spec)
    if nstate != 1 + m.nq + m.nv + m.na:
        raise RuntimeError("unexpected MuJoCo state layout (time, qpos, qvel, act)")
    frac = np.arange(nsub) / nsub if linear else np.zeros(nsub)
    datas = [mujoco.MjData(m) for _ in range(max(nthread, 1))]
    chunk = max(1, int(NATIVE_CHUNK_BYTES // (nstep * (nstate + m.nsensordata + m.nu) * 8)))
    t_pre = np.arange(nstep) * lay.dt  # start time of every physics step
    sagittal = np.zeros(12, bool)
    sagittal[SAGITTAL] = True
    obs_parts, acc_parts = [], []
    with mjr.Rollout(nthread=nthread if nthread > 1 else 0) as pool:
        for a in range(0, n, chunk):
            b = min(n, a + chunk)
            u0, u1 = ctrl[a:b, :-1], ctrl[a:b, 1:]  # (c, K, 12)
            u = u0[:, :, None] + (u1 - u0)[:, :, None] * frac[None, None, :, None]
            u = u.reshape(b - a, nstep, 12)
            cmd = np.zeros((b - a, nstep, m.nu))
            cmd[..., nm.actuator_indices(m)] = u
            state0 = np.zeros((b - a, nstate))
            state0[:, 1 : 1 + m.nq] = qpos0[a:b]  # time 0, at rest
            if balance is None:  # open loop: the whole walk in one call
                state, sens = pool.rollout(m, datas, state0, cmd)
            else:
                state, sens = _closed_loop(pool, m, datas, state0, cmd, nsub, balance, lay)
            qpos = state[..., 1 : 1 + m.nq]
            qvel = state[..., 1 + m.nq : 1 + m.nq + m.nv]
            qvel0 = state0[:, None, 1 + m.nq : 1 + m.nq + m.nv]
            qvel_pre = np.concatenate([qvel0, qvel[:, :-1]], axis=1)
            power, tau_abs = _step_terms(np, sens, qvel_pre, lay)
            win = (t_pre[None] >= steady[a:b, :1]) & (t_pre[None] < steady[a:b, 1:])  # (c, S)
            acc_parts.append(
                dict(
                    energy=power.sum(axis=(1, 2)) * lay.dt,
                    energy_steady=(power[..., sagittal].sum(-1) * win).sum(-1) * lay.dt,
                    peak_torque=tau_abs.max(axis=1),
                )
            )
            tick = slice(nsub - 1, None, nsub)  # last physics step of every tick
            obs_parts.append(_observe(np, qpos[:, tick], sens[:, tick], lay, with_qpos))
            del state, sens, qpos, qvel, qvel_pre, power, tau_abs
    cat = lambda parts: {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    return cat(obs_parts), cat(acc_parts)


def _closed_loop(pool, m, datas, state0, cmd, nsub: int, gains, lay: _Layout):
    """mujoco.rollout tick by tick: before each control tick the balance feedback reads the
    torso's attitude and rate off the state and moves that tick's commands. state0 (c, nstate),
    cmd (c, S, nu) the open-loop commands; returns (state (c, S, nstate), sens (c, S, ns))."""
    c, n_step, _ = cmd.shape
    act = nm.actuator_indices(m)
    q0 = 1 + lay.root + 3  # the quaternion in the state vector (after time)
    w0 = 1 + m.nq + lay.root_dof + 3  # the angular velocity
    state = np.empty((c, n_step, state0.shape[1]))
    sens = np.empty((c, n_step, m.nsensordata))
    s = state0
    for k in range(0, n_step, nsub):
        u = cmd[:, k : k + nsub].copy()
        u[..., act] += servo.balance_offsets(np, s[:, q0 : q0 + 4], s[:, w0 : w0 + 3], gains)[
            :, None
        ]
        state[:, k : k + nsub], sens[:, k : k + nsub] = pool.rollout(m, datas, s, u)
        s = state[:, k + nsub - 1]
    return state, sens


# --- MJX backend ---------------------------------------------------------------------------------
# MuJoCo Warp's buffers per gait. Its box-plane collision makes a contact at every corner below
# the plane, up to 8 a sole (native MuJoCo and MJX's JAX implementation keep the deepest 4): a sole
# pressed in deeper than its 12 mm, as in falls, has more than 4. The constraint rows are 4 per
# contact (pyramidal cone, condim 3), then at most 13 more: one per limited joint (12) and the
# HipYawPitch tie. Warp drops what overflows (a fall's physics would then be wrong), and warns.
_WARP_CONTACTS_PER_SOLE = 8  # a box's corners
_WARP_CONTACTS_PER_GAIT = 2 * _WARP_CONTACTS_PER_SOLE
_WARP_ROWS_PER_GAIT = 4 * _WARP_CONTACTS_PER_GAIT + 16


_WARP_MISSING = (
    "backend 'warp' needs NVIDIA's warp-lang (pip install 'naogait_jax[warp]'); "
    "backend 'mjx' runs without it"
)
WARP_GRAPH_MODES = ("WARP_STAGED", "WARP", "JAX", "WARP_STAGED_EX", "NONE")


def _import_mjx():
    """mujoco.mjx, imported without the lines its Warp module prints when the optional warp-lang
    is absent ("Failed to import warp: ..."): a user who did not ask for Warp sees nothing."""
    import contextlib
    import importlib.util
    import io
    import sys

    if "mujoco.mjx" not in sys.modules and importlib.util.find_spec("warp") is None:
        with contextlib.redirect_stdout(io.StringIO()):
            from mujoco import mjx
    from mujoco import mjx

    return mjx


def warp_available() -> bool:
    """Whether MJX's MuJoCo Warp implementation can run here (warp-lang importable)."""
    _import_mjx()
    try:
        from mujoco.mjx.warp import WARP_INSTALLED
    except ImportError:
        return False
    return bool(WARP_INSTALLED)


# MJX 4.2's Warp step hands MuJoCo Warp's bitmasks of the model's sensor types to its FFI call as
# JAX int32 scalars, which overflow (a traceback) for types from 31 on: this model's contact
# sensors are type 42. Of the types from 31 on, MuJoCo Warp tests the masks' bits only for those
# below, so the other high bits carry nothing and are cleared; a model with one of these is refused.
_WARP_SENSOR_MASKS = ("sensor_plain_types", "sensor_maybe_plain_types")
_WARP_READS_HIGH_SENSOR_TYPES = ("FRAMELINACC", "FRAMEANGACC", "SUBTREELINVEL", "SUBTREEANGMOM",
                                 "E_POTENTIAL", "E_KINETIC", "TACTILE")  # fmt: skip


def _warp_int32_sensor_masks(mx):
    """mx with its Warp sensor-type bitmasks fitting int32 (see _WARP_SENSOR_MASKS)."""
    low = (1 << 31) - 1
    masks = {k: getattr(mx._impl, k, 0) for k in _WARP_SENSOR_MASKS}
    if all(0 <= v <= low for v in masks.values()):
        return mx
    read = sum(
        1 << int(getattr(mujoco.mjtSensor, f"mjSENS_{t}")) for t in _WARP_READS_HIGH_SENSOR_TYPES
    )
    if any(v & read & ~low for v in masks.values()):
        raise ValueError(
            "MJX's Warp step cannot take this model's sensor types (one of "
            f"{_WARP_READS_HIGH_SENSOR_TYPES} overflows its int32 bitmask); use backend 'mjx'"
        )
    return mx.replace(_impl=mx._impl.replace(**{k: v & low for k, v in masks.items()}))


def mjx_model(m: mujoco.MjModel, impl: str = "jax", graph_mode: str | None = None, device=None):
    """MJX model of m for MJX's implementation impl ("jax" or "warp") on device (default: JAX's).

    graph_mode (Warp on a GPU only): how the Warp step's kernels are launched, one of
    WARP_GRAPH_MODES (names of `warp.JaxCallableGraphMode`). The default here is "WARP_STAGED":
    the step is captured once as a CUDA graph that copies its inputs and outputs through fixed
    staging buffers, and that graph is replayed at every step. MJX's own default, "WARP", keys
    its graphs on the buffers' addresses, which in a scan of steps do not repeat within its
    cache of 32, so it captures anew and launches about 117 kernels from Python at every step
    (BENCHMARKS.md measures both). "JAX" leaves the capture to XLA: the step's kernels become
    part of XLA's own CUDA graph of the loop body, which the rollout (`_mjx_fn`) asks for.
    On a CPU Warp takes MJX's choice (JAX's, the only one there).
    """
    mjx = _import_mjx()
    if impl != "warp":
        return mjx.put_model(m, device=device, impl=impl)
    if not warp_available():
        raise ValueError(_WARP_MISSING)
    graph_mode = graph_mode or WARP_GRAPH_MODES[0]
    if graph_mode not in WARP_GRAPH_MODES:
        raise ValueError(f"graph_mode must be one of {WARP_GRAPH_MODES}, got {graph_mode!r}")
    kw = {}
    if (device or jax.devices()[0]).platform != "cpu":
        from mujoco.mjx.warp import types as warp_types

        kw["graph_mode"] = getattr(warp_types.GraphMode, graph_mode)
    return _warp_int32_sensor_masks(mjx.put_model(m, device=device, impl="warp", **kw))


def mjx_data(m: mujoco.MjModel, mx, n: int):
    """One gait's MJX Data for the MJX model mx (`mjx_model(m, impl)`), to be vmapped
    over n gaits. Warp's contact buffer spans the whole batch, so it is sized for n gaits."""
    mjx = _import_mjx()
    if mx.impl != mjx.Impl.WARP:
        return mjx.make_data(mx)
    return mjx.make_data(
        m, impl="warp", naconmax=n * _WARP_CONTACTS_PER_GAIT, njmax=_WARP_ROWS_PER_GAIT
    )


@functools.lru_cache(maxsize=8)
def _mjx_fn(
    m: mujoco.MjModel,
    nsub: int,
    linear: bool,
    with_qpos: bool = False,
    impl: str = "jax",
    graph_mode: str | None = None,
    balance: servo.BalanceGains | None = None,
):
    """jit(vmap(one-gait rollout)) for this model (compiled once per batch shape).

    balance: gains of the torso-attitude feedback added to each tick's commands (None: open
    loop), as the native backend's `_closed_loop`.

    impl: MJX's implementation, "jax" (MJX's own JAX code) or "warp" (MuJoCo Warp's kernels,
    called from JAX; float32, its buffers sized for the batch at trace time).
    graph_mode: Warp's on a GPU (`mjx_model`). With "WARP" and "JAX" XLA's command buffers
    capture the loop's body (CUDA graphs of XLA's); with "WARP", whose own graphs are keyed on
    buffer addresses, a tick's substeps are also unrolled, as MJX's own testspeed unrolls its
    steps, so that the addresses repeat from tick to tick.
    """
    mjx = _import_mjx()
    mx = mjx_model(m, impl, graph_mode)
    on_gpu = impl == "warp" and jax.devices()[0].platform != "cpu"
    xla_graphs = on_gpu and graph_mode in ("WARP", "JAX")
    address_keyed = on_gpu and graph_mode == "WARP"
    lay = _layout(m)
    act = nm.actuator_indices(m)
    sagittal = np.zeros(12, bool)
    sagittal[SAGITTAL] = True
    frac = np.arange(nsub) / nsub if linear else np.zeros(nsub)

    def to_ctrl(u12: jnp.ndarray) -> jnp.ndarray:
        return jnp.zeros(m.nu, u12.dtype).at[act].set(u12)

    def one(qpos0: jnp.ndarray, ctrl: jnp.ndarray, steady: jnp.ndarray, n: int):
        d = mjx_data(m, mx, n)
        dtype = d.qpos.dtype
        d = d.replace(qpos=qpos0.astype(dtype))  # time 0, at rest
        acc0 = dict(
            energy=jnp.zeros((), dtype),
            energy_steady=jnp.zeros((), dtype),
            peak_torque=jnp.zeros(12, dtype),
        )

        def substep(carry, f):
            d, acc, u0, u1 = carry
            d = d.replace(ctrl=to_ctrl(u0 + (u1 - u0) * f))
            qvel_pre, t_pre = d.qvel, d.time
            d = mjx.step(mx, d)
            power, tau_abs = _step_terms(jnp, d.sensordata, qvel_pre, lay)
            in_win = (t_pre >= steady[0]) & (t_pre < steady[1])
            acc = dict(
                energy=acc["energy"] + power.sum() * lay.dt,
                energy_steady=acc["energy_steady"]
                + jnp.where(in_win, power[sagittal].sum(), 0.0) * lay.dt,
                peak_torque=jnp.maximum(acc["peak_torque"], tau_abs),
            )
            return (d, acc, u0, u1), None

        def tick(carry, u01):
            d, acc = carry
            if balance is not None:
                r, v = lay.root, lay.root_dof
                off = servo.balance_offsets(
                    jnp, d.qpos[r + 3 : r + 7], d.qvel[v + 3 : v + 6], balance
                )
                u01 = tuple(u + off.astype(u.dtype) for u in u01)
            (d, acc, _, _), _ = jax.lax.scan(
                substep,
                (d, acc, u01[0], u01[1]),
                jnp.asarray(frac, dtype),
                unroll=nsub if address_keyed else 1,
            )
            return (d, acc), _observe(jnp, d.qpos, d.sensordata, lay, with_qpos)

        ctrl = ctrl.astype(dtype)
        (_, acc), obs = jax.lax.scan(tick, (d, acc0), (ctrl[:-1], ctrl[1:]))
        return obs, acc

    def batch(qpos0: jnp.ndarray, ctrl: jnp.ndarray, steady: jnp.ndarray):
        one_n = functools.partial(one, n=qpos0.shape[0])
        return jax.vmap(one_n)(qpos0, ctrl, steady)

    options = {"xla_gpu_graph_min_graph_size": 1} if xla_graphs else None
    return jax.jit(batch, compiler_options=options)


def _mjx_rollout(
    m: mujoco.MjModel,
    qpos0: np.ndarray,
    ctrl: np.ndarray,
    nsub: int,
    linear: bool,
    steady: np.ndarray,
    with_qpos: bool = False,
    sharding=None,
    impl: str = "jax",
    graph_mode: str | None = None,
    balance: servo.BalanceGains | None = None,
) -> tuple[dict, dict]:
    x64 = jax.config.jax_enable_x64 and impl == "jax"  # Warp computes in float32 only
    dtype = jnp.float64 if x64 else jnp.float32
    fn = _mjx_fn(m, nsub, linear, with_qpos, impl, graph_mode, balance)
    args = tuple(np.asarray(a, dtype) for a in (qpos0, ctrl, steady))
    if sharding is not None:
        # Each device rolls out its own gaits (the vmapped rollout partitions along the batch).
        args = shd.shard_population(args, sharding)
    obs, acc = fn(*args)
    to_np = lambda tree: {k: np.asarray(v, float) for k, v in shd.to_host(tree).items()}
    return to_np(obs), to_np(acc)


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

    q = np.where(np.isfinite(obs["q"]), obs["q"], 0.0)
    joint_rmse = masked_rms(np.mean((q - ref.q) ** 2, axis=-1), alive)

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
    with np.errstate(invalid="ignore"):  # NaN compares False: a NaN metric does not walk
        walks = (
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
        max_tilt=np.where(alive | fell[:, None], tilt, 0.0).max(axis=1),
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


# --- the entry point -----------------------------------------------------------------------------
BACKENDS = ("auto", "mjx", "warp", "native")


def default_backend() -> str:
    """What backend="auto" picks: "native" on a CPU-only JAX, "mjx" with an accelerator.

    Measured (benchmarks/bench_rollout.py, this model, 2-core Xeon): native mujoco.rollout with
    2 threads 42-49k physics steps/s at batch 1-256, MJX on the same CPU 3-10k (batch 1-64),
    so native wins there by 4-15x; MJX on one H100 reaches 2.6M steps/s at batch 8192.
    "warp" (MuJoCo Warp, replayed as one CUDA graph a step) reaches 4.4M there and simulates
    1024 walks 1.3x faster, but is not picked: warp-lang is optional, its kernels take about
    80 s to compile on a fresh machine, and it takes no sharded gaits (BENCHMARKS.md).
    """
    return "native" if jax.default_backend() == "cpu" else "mjx"


def simulate(
    params: GaitParams,
    config: GaitConfig | None = None,
    *,
    controller: str = "feedforward",
    balance_gains: servo.BalanceGains | None = None,
    steady_steps: int | None = None,
    backend: str = "auto",
    control_rate: float = robot.CONTROL_RATE_HZ,
    interpolation: str = "hold",
    settle_time: float = 0.5,
    timestep: float | None = None,
    iterations: int | None = None,
    ls_iterations: int | None = None,
    tolerance: float | None = None,
    kp_scale: float = 1.0,
    model_error: ModelError = NOMINAL,
    nthread: int = 2,
    return_trace: bool = False,
    record_qpos: bool = False,
    warp_graph_mode: str | None = None,
) -> SimMetrics | tuple[SimMetrics, SimTrace]:
    """Simulate the whole walk (start, steady steps, stop) of every gait in MuJoCo.

    Args:
      params: GaitParams with scalar or (N,) fields [SI].
      config: the walk (default DEFAULT_CONFIG with `steady_steps` = 10 steady steps, i.e.
        n_steps = 11); see `sim_config`.
      controller: what the servos are commanded (`naogait_jax.servo`): "feedforward" (default:
        the planned angles plus the lag that makes the planned torques, q + (tau + b qd) / kp,
        with the gains of the model file), "position" (the planned angles alone) or
        "feedforward+balance" (the feed-forward plus torso-attitude feedback at every tick).
      balance_gains: that feedback's `servo.BalanceGains` (default: its defaults).
      steady_steps: override the number of steady steps (n_steps = steady_steps + 1).
      backend: "mjx" (jit + vmap, any JAX device), "warp" (the same through MJX's MuJoCo Warp
        implementation: needs warp-lang; an NVIDIA GPU or the CPU; float32), "native"
        (mujoco.rollout on the CPU) or "auto" (`default_backend()`).
      control_rate: joint command rate [Hz]; 1 / (rate * timestep) must be a whole number of
        physics substeps.
      interpolation: "hold" (zero-order hold of the command at each tick) or "linear".
      settle_time: simulated time after the longest walk of the batch [s] (shorter walks hold
        their final pose from their end on).
      timestep, iterations, ls_iterations, tolerance: solver overrides (default: the model
        file's; see `naogait_jax.model`).
      kp_scale: scale of every simulated position gain (controller and sensitivity studies;
        the feed-forward still assumes the model file's gains, as a robot's commands would).
      model_error: how the simulated robot differs from the planned one (`ModelError`: gains,
        masses, torso CoM, friction); the commands stay those of the nominal robot.
      nthread: threads of the native backend.
      return_trace: also return the per-tick `SimTrace`.
      record_qpos: keep the whole MuJoCo qpos of every tick in the trace (for rendering).
      warp_graph_mode: how backend "warp" launches its step on a GPU, one of WARP_GRAPH_MODES
        (default "WARP_STAGED"; see `mjx_model`).

    Returns:
      SimMetrics of (N,) arrays, or (SimMetrics, SimTrace) with return_trace (numpy, on the
      host). Gaits sharded over several devices
      (:func:`naogait_jax.sharding.shard_population`) are rolled out by MJX on their devices,
      each device its own gaits; the native backend runs on the host's threads.
    """
    sharding = shd.sharding_of(params)
    if sharding is not None:
        params = GaitParams(*shd.to_host(tuple(params)))
    if backend == "auto":
        backend = default_backend()
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    if backend == "warp":
        if not warp_available():
            raise ValueError(_WARP_MISSING)
        if sharding is not None:
            raise ValueError(
                "backend 'warp' rolls out on one device: pass gaits that are not sharded, "
                "or use backend 'mjx'"
            )
    if warp_graph_mode is not None and (
        backend != "warp" or warp_graph_mode not in WARP_GRAPH_MODES
    ):
        raise ValueError(
            f"warp_graph_mode is for backend 'warp', one of {WARP_GRAPH_MODES}; "
            f"got {warp_graph_mode!r} with backend {backend!r}"
        )
    if controller not in servo.CONTROLLERS:
        raise ValueError(f"controller must be one of {servo.CONTROLLERS}, got {controller!r}")
    if interpolation not in ("hold", "linear"):
        raise ValueError(f"interpolation must be 'hold' or 'linear', got {interpolation!r}")
    config = sim_config(config, steady_steps)
    m = sim_model(
        timestep, iterations, ls_iterations, float(kp_scale), tolerance=tolerance,
        model_error=model_error._replace(torso_com=tuple(map(float, model_error.torso_com))),
    )  # fmt: skip
    lay = _layout(m)
    nsub_f = 1.0 / (control_rate * lay.dt)
    nsub = int(round(nsub_f))
    if nsub < 1 or abs(nsub - nsub_f) > 1e-6:
        raise ValueError(
            f"control period 1/{control_rate} s is not a whole number of {lay.dt} s timesteps"
        )
    ref = _reference(params, config, control_rate, settle_time, m, controller)
    balance = None
    if controller == "feedforward+balance":
        balance = servo.BalanceGains(*(balance_gains or servo.BalanceGains()))
    qpos0 = np.stack([initial_state(m, ref.q[i, 0], ref.hip[i, 0]) for i in range(len(ref.q))])
    linear = interpolation == "linear"
    if backend == "native":
        obs, acc = _native_rollout(
            m, qpos0, ref.ctrl, nsub, linear, ref.steady, nthread, record_qpos, balance
        )
    else:
        impl = "warp" if backend == "warp" else "jax"
        obs, acc = _mjx_rollout(
            m,
            qpos0,
            ref.ctrl,
            nsub,
            linear,
            ref.steady,
            record_qpos,
            sharding,
            impl,
            warp_graph_mode,
            balance,
        )
    obs0 = _initial_obs(m, qpos0, ref.ctrl[:, 0], record_qpos)
    obs = {k: np.concatenate([obs0[k][:, None], v], axis=1) for k, v in obs.items()}
    metrics, trace = _metrics(ref, obs, acc, lay, config)
    return (metrics, trace) if return_trace else metrics


def metrics_table(metrics: SimMetrics) -> list[dict]:
    """One dict per gait (plain Python numbers), e.g. for a CSV writer."""
    n = len(metrics.fell)
    return [
        {k: (v[i].item() if hasattr(v[i], "item") else v[i]) for k, v in metrics._asdict().items()}
        for i in range(n)
    ]
