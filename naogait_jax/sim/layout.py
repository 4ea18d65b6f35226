"""The simulation model and what both backends read from its physics (native MuJoCo and MJX).

`sim_model` builds the NAO model (models/nao_lower.xml) with the sensors the metrics read
(actuator forces, sole positions, the sole-floor contacts), with optional solver and gain
overrides and a `ModelError` (how the simulated robot differs from the planned one). `_layout`
gives the static indices into its qpos, qvel and sensordata; `_observe` (per tick) and
`_step_terms` (per physics step) read what the metrics need, with NumPy or JAX alike;
`initial_state` and `_initial_obs` give the planned initial pose and its observation, the first
tick of every backend.
"""

from __future__ import annotations

import functools
from typing import Any, NamedTuple

import mujoco
import numpy as np

from naogait_jax.gait import robot
from naogait_jax.sim import model as nm

SAGITTAL = robot.SAGITTAL
CONTACT_SLOTS = 4  # contacts read per sole (a box on a plane makes at most 4)


# --- the simulation model ------------------------------------------------------------------------
class ModelError(NamedTuple):
    """How the simulated robot differs from the planner's model (sensitivity and robustness
    studies); the commands still assume the nominal robot. Defaults: none.

    kp_scale: every servo's position gain times this; mass_scale: every body's mass and inertia
    times this; torso_com: (3,) [m] shift of the torso's centre of mass (torso frame; x forward);
    friction: the soles' sliding friction coefficient (None: the model's FOOT_FRICTION);
    torso_mass_scale: the torso's mass and inertia times this as well (the upper body's load);
    sole_timeconst: [s] the sole-floor contact's solref time constant, its softness (None: the
    model's SOLE_SOLREF).
    """

    kp_scale: float = 1.0
    mass_scale: float = 1.0
    torso_com: tuple[float, float, float] = (0.0, 0.0, 0.0)
    friction: float | None = None
    torso_mass_scale: float = 1.0
    sole_timeconst: float | None = None


def _apply_model_error(m: mujoco.MjModel, e: ModelError) -> None:
    optional = [v for v in (e.friction, e.sole_timeconst) if v is not None]
    if not all(v > 0 for v in (e.kp_scale, e.mass_scale, e.torso_mass_scale, *optional)):
        raise ValueError(f"model error needs positive scales, friction and time constant, got {e}")
    if e.kp_scale != 1.0:  # position actuator: gain kp, bias -kp q
        m.actuator_gainprm[:, 0] *= e.kp_scale
        m.actuator_biasprm[:, 1] *= e.kp_scale
    if e.mass_scale != 1.0:
        m.body_mass[1:] *= e.mass_scale
        m.body_inertia[1:] *= e.mass_scale
    torso = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "torso")
    if e.torso_mass_scale != 1.0:
        m.body_mass[torso] *= e.torso_mass_scale
        m.body_inertia[torso] *= e.torso_mass_scale
    if any(e.torso_com):
        m.body_ipos[torso] += e.torso_com
    for p in ("l", "r"):
        sole = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"{p}_sole")
        if e.friction is not None:
            m.geom_friction[sole, 0] = e.friction
        if e.sole_timeconst is not None:
            m.geom_solref[sole, 0] = e.sole_timeconst


def perturbed_model(m: mujoco.MjModel, e: ModelError) -> mujoco.MjModel:
    """A copy of `m` with the model error `e` applied on top of whatever `m` has."""
    import copy

    out = copy.copy(m)
    _apply_model_error(out, e)
    return out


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
    f = nm.model_file(path)  # None: no file, the model built in memory (an installed wheel)
    spec = (
        mujoco.MjSpec.from_string(nm.mjcf_text()) if f is None else mujoco.MjSpec.from_file(str(f))
    )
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


# --- the initial state (the first tick of every backend) ------------------------------------------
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
