"""The MuJoCo model of the NAO lower body: MJCF generator, loader and name/index helpers.

`mjcf_text()` writes `models/nao_lower.xml` from the constants in `naogait_jax.gait.robot` (run
`python scripts/make_model.py` after changing them; `--check` tells whether the committed file is
current). `load_model()` reads the committed file. The helpers map NAO's joint order
(`robot.JOINTS`) to MuJoCo's qpos/qvel/ctrl layout, so callers never hard-code indices.

Actuation, one NAO motor per joint (Aldebaran's motor pages): the
motor board runs a proportional position loop on the PWM voltage of a geared DC motor, so the
torque at the joint is

    tau = clip(kp (q_ref - q), -tau_stall, tau_stall) - (tau_stall / omega_max) qdot

The first term is a MuJoCo `<position>` actuator with `forcerange = robot.JOINT_STALL_TORQUE`; the
second, the motor's back-EMF (the slope of its torque-speed line), is joint `damping`, outside the
clip. With both, the saturated motor reproduces the published torque-speed line: full stall torque
at rest and zero torque at `robot.JOINT_MAX_SPEED`. The geared rotor adds `armature` =
(gear ratio)^2 x rotor inertia to each joint.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from naogait_jax.gait import robot

# --- where the model lives -----------------------------------------------------------------------
MODEL_ENV_VAR = "NAOGAIT_MODEL"
"""Environment variable that, when set, overrides the model file path."""

DEFAULT_MODEL_PATH = Path(__file__).resolve().parents[2] / "models" / "nao_lower.xml"
"""The repository's committed model, found relative to this package (a source checkout)."""


def model_path() -> Path:
    """The model file to load: `$NAOGAIT_MODEL` if set, else the repo's models/nao_lower.xml
    (which an installed wheel does not have: `model_file` then says to build it in memory)."""
    override = os.environ.get(MODEL_ENV_VAR)
    return Path(override) if override else DEFAULT_MODEL_PATH


def model_file(path: str | os.PathLike[str] | None = None) -> Path | None:
    """The model file to read: `path` (default `model_path()`), or None where there is none to
    read and the model is built in memory from `mjcf_text()`: no path given, no
    `$NAOGAIT_MODEL`, and no source tree's models/nao_lower.xml (an installed wheel). The built
    text is the file's (`make_model.py --check` keeps the two equal).

    Raises:
      FileNotFoundError: with the path, if a given or `$NAOGAIT_MODEL` file does not exist.
    """
    p = Path(path) if path is not None else model_path()
    if path is None and p == DEFAULT_MODEL_PATH and not p.is_file():
        return None
    if not p.is_file():
        raise FileNotFoundError(
            f"NAO model file not found: {p} (generate it with `python scripts/make_model.py`, "
            f"or point ${MODEL_ENV_VAR} at an existing file)"
        )
    return p


# --- actuator and simulation constants (not robot geometry, so they live here) -------------------
SOLE_SOLREF = (0.005, 1.0)
"""MuJoCo solref of the sole-floor contact: a 5 ms time constant, critically damped (MuJoCo's
default is 20 ms). The soft default lets a walking sole sink and rock on its edges; with the
feed-forward servo at friction 1.2 it made 4 of 8 Pareto gaits yaw round and fall, where 5 ms
keeps all 8 walking and changes no nominal verdict (docs/simulation.md). Twice the 2 ms
timestep or more, as MuJoCo needs for a stable contact."""

POSITION_GAIN_SATURATION = 0.25
"""Position error [rad] at which the P loop reaches stall torque: kp = tau_stall / 0.25, i.e. 48 and
31 N m/rad (type A, B). One voltage gain for all joints makes kp proportional to the motor's stall
torque. A NAO-like few tens of N m/rad: HULKs' MuJoCo NAO (identified on the robot) uses 21.1."""

TIMESTEP = 0.002
"""Integration step [s]: 5 steps per NAO control cycle of 10 ms (robot.CONTROL_RATE_HZ)."""

SOLVER_ITERATIONS = 8
"""Newton iterations (standing converges in 1-2); MJX pays for the batch's maximum count."""

SOLVER_LS_ITERATIONS = 4
"""Line-search iterations per Newton step (MuJoCo's default is 50). The walks' line searches end
within 4: native MuJoCo gives the same verification metrics as with 16 (96 Pareto gaits, largest
difference 5 mJ of energy). Under vmap MJX runs every one of them for every batch member, so 16
cost it much of its speed (bench_solver.py, bench_rollout.py; BENCHMARKS.md, 'Solver
settings' and 'Rollouts')."""

SOLE_THICKNESS = 0.012
"""Thickness of the sole box [m]; only its bottom face touches the floor (visual otherwise)."""

_PREFIX = {"left": "l_", "right": "r_"}
_JOINT_PREFIX = {"left": "L", "right": "R"}


def joint_armature() -> np.ndarray:
    """(6,) reflected rotor inertia of one leg's joints [kg m^2]: `robot.JOINT_ARMATURE`."""
    return robot.JOINT_ARMATURE.copy()


def joint_damping() -> np.ndarray:
    """(6,) back-EMF damping of one leg's joints [N m s/rad]: stall torque / no-load speed."""
    return robot.JOINT_STALL_TORQUE / robot.JOINT_MAX_SPEED


def position_gain() -> np.ndarray:
    """(6,) position-actuator stiffness kp of one leg's joints [N m/rad]."""
    return robot.JOINT_STALL_TORQUE / POSITION_GAIN_SATURATION


def motor_share(side: str) -> np.ndarray:
    """(6,) share of a motor each joint of a leg carries: 0.5 for HipYawPitch, 1 elsewhere.

    Both HipYawPitch joints are driven by one motor (the equality ties them), so each gets half
    of that motor's kp, force range, damping and armature: the coupled degree of freedom then sees
    exactly one motor. `side` is only validated: the split is symmetric.
    """
    robot.side_sign(side)
    share = np.ones(6)
    share[0] = 0.5
    return share


# --- MJCF text -----------------------------------------------------------------------------------
def _num(x: float) -> str:
    """Shortest round-tripping text for a float (MuJoCo parses it back to the same double)."""
    x = float(x)
    if x == 0.0:
        return "0"  # also turns -0.0 into 0
    if x == int(x) and abs(x) < 1e15:
        return str(int(x))
    return repr(x)


def _vec(v: Any) -> str:
    """Space-separated `_num` of each element."""
    return " ".join(_num(x) for x in np.ravel(v))


def _header() -> str:
    """The XML header comment: where every number comes from."""
    share = motor_share("left")
    kp, fr = position_gain(), robot.JOINT_STALL_TORQUE
    arm, damp = joint_armature(), joint_damping()
    rows = "\n".join(
        f"    {name:<12} kp {_num(round(kp[i] * share[i], 3)):>7}  force +-{fr[i] * share[i]:<6.4g}"
        f" damping {damp[i] * share[i]:.4g}  armature {arm[i] * share[i]:.4g}"
        for i, name in enumerate(robot.LEG_JOINTS)
    )
    thigh, tibia, foot_h = (
        _num(x) for x in (robot.THIGH_LENGTH, robot.TIBIA_LENGTH, robot.FOOT_HEIGHT)
    )
    sole_l, sole_w, mu = (
        _num(x) for x in (robot.SOLE_LENGTH, robot.SOLE_WIDTH, robot.FOOT_FRICTION)
    )
    effort, e_sat = _vec(robot.JOINT_MAX_TORQUE[[0, 2]]), _num(POSITION_GAIN_SATURATION)
    return f"""<!--
  NAO H25 lower body (torso + 2 x 6-joint legs) for naogait_jax.
  GENERATED by scripts/make_model.py from naogait_jax/gait/robot.py and naogait_jax/sim/model.py:
  do not edit by hand; rerun `python scripts/make_model.py` (its check option tells if stale).

  Sources of the numbers (robot.py or model.py constant [source]):
    frames       torso frame x forward, y left, z up; every link frame at its joint centre and
                 aligned with the torso at q = 0, so joint axes and CoMs read in the torso frame.
    body pos     robot.joint_offsets(side) [H25 links]: hips at
                 (0, +-HIP_OFFSET_Y, -HIP_OFFSET_Z), THIGH_LENGTH {thigh},
                 TIBIA_LENGTH {tibia} [seed Tables 1, 3].
    joint axis   robot.joint_axes(side) [H25, URDF]; HipYawPitch tilted 45 deg, the two legs'
                 tied by the equality below (one motor, URDF mimic).
    range        robot.joint_limits(side) [seed Table 2 and URDF V5, their intersection;
                 right roll mirrored].
    inertial     masses robot.TORSO_MASS, LINK_MASSES [seed Table 1, thigh lump split by URDF
                 V4]; CoMs robot.TORSO_COM, link_coms(side) [URDF V5, V4]; diagonal inertias
                 TORSO_INERTIA, LINK_INERTIAS [URDF; mass-scaled for torso and pelvis].
                 Total mass {robot.TOTAL_MASS:.5f} kg.
    sole box     SOLE_LENGTH x SOLE_WIDTH = {sole_l} x {sole_w} [B-Human], bottom face at
                 z = -FOOT_HEIGHT = -{foot_h} [seed Table 1], centred at robot.sole_center(side);
                 friction FOOT_FRICTION = {mu} (priority 1: the sole's friction rules the contact);
                 solref model.SOLE_SOLREF = {_vec(SOLE_SOLREF)} (stiffer than MuJoCo's 0.02).
                 Only the soles collide, and only with the floor; every other geom is visual
                 (contype = conaffinity = 0).
    actuators    <position>, one per joint, ctrl = joint angle, ctrlrange = joint range.
                 forcerange = robot.JOINT_STALL_TORQUE [Aldebaran motor pages: 59.5 mN m x gear
                 ratio]: the physical peak after the gears, which the planner's torque
                 constraint uses too. The URDF's effort figures robot.JOINT_MAX_TORQUE
                 ({effort} N m) are continuous ratings, kept for reference.
                 kp = JOINT_STALL_TORQUE / {e_sat} rad (model.POSITION_GAIN_SATURATION); no kv.
    joints       damping = JOINT_STALL_TORQUE / JOINT_MAX_SPEED: the motor's back-EMF, the slope
                 of its torque-speed line; outside the force clip, so a saturated joint tops out
                 at JOINT_MAX_SPEED as the real motor does.
                 armature = GEAR_RATIO^2 x {robot.ROTOR_INERTIA:g} kg m^2 (robot.JOINT_ARMATURE:
                 maxon RE-max 24 rotor, estimate; ratios 201.3 / 130.85 [Aldebaran]).
                 HipYawPitch: one motor drives both joints, so each carries half its kp, force,
                 damping and armature (the tied pair sees one motor). RHipYawPitch keeps its own
                 actuator: give it the same ctrl as LHipYawPitch.
                 For scale: HULKs' RoboCup MuJoCo NAO uses kp 21.1, damping 1.084 and
                 armature 0.045 on every joint.
{rows}
    option       timestep {_num(TIMESTEP)} s (5 steps per 10 ms NAO control cycle,
                 robot.CONTROL_RATE_HZ); integrator implicitfast (it integrates the joint
                 damping, large against the light links, implicitly); Newton solver,
                 {SOLVER_ITERATIONS} iterations, {SOLVER_LS_ITERATIONS} line-search iterations
                 (standing converges in 1-2, a walk's line searches in 4; MJX runs the fixed
                 loops whole); pyramidal cone, condim 3. All MJX-supported.
-->"""


def _capsule(length: float) -> str:
    """fromto of a link capsule hanging from the joint, 12 mm clear of both joint centres."""
    return _vec((0.0, 0.0, -0.012, 0.0, 0.0, -length + 0.012))


def _leg_xml(side: str, indent: str) -> str:
    """MJCF of one leg: nested bodies pelvis -> foot, each with its hinge, inertial and visuals."""
    p, jp_ = _PREFIX[side], _JOINT_PREFIX[side]
    sgn = robot.side_sign(side)
    offsets, axes = robot.joint_offsets(side), robot.joint_axes(side)
    limits, coms = robot.joint_limits(side), robot.link_coms(side)
    share = motor_share(side)
    damping, armature = joint_damping() * share, joint_armature() * share
    # Visual shapes per link (frame-local), only for rendering.
    visuals = {
        "pelvis": f'type="cylinder" size="0.016" fromto="{_vec(-0.02 * axes[0])} '
        f'{_vec(0.02 * axes[0])}" material="joint"',
        "hip": 'type="sphere" size="0.022" material="joint"',
        "thigh": f'type="capsule" size="0.025" fromto="{_capsule(robot.THIGH_LENGTH)}"',
        "tibia": f'type="capsule" size="0.022" fromto="{_capsule(robot.TIBIA_LENGTH)}"',
        "ankle": 'type="sphere" size="0.02" material="joint"',
        "foot": f'type="box" size="0.045 0.03 0.014" pos="0.015 {_num(sgn * 0.004)} -0.022"',
    }
    lines: list[str] = []
    ind = indent
    for i, link in enumerate(robot.LINK_NAMES):
        lines.append(f'{ind}<body name="{p}{link}" pos="{_vec(offsets[i])}">')
        inner = ind + "  "
        lines.append(
            f'{inner}<inertial pos="{_vec(coms[i])}" mass="{_num(robot.LINK_MASSES[i])}" '
            f'diaginertia="{_vec(robot.LINK_INERTIAS[i])}"/>'
        )
        lines.append(
            f'{inner}<joint name="{jp_}{robot.LEG_JOINTS[i]}" axis="{_vec(axes[i])}" '
            f'range="{_vec(limits[i])}" damping="{_num(damping[i])}" '
            f'armature="{_num(armature[i])}"/>'
        )
        lines.append(f'{inner}<geom name="{p}{link}_visual" class="visual" {visuals[link]}/>')
        ind = inner
    # Foot extras: the sole box (the only colliding geom) and the ankle/sole sites.
    c = robot.sole_center(side)
    half = (robot.SOLE_LENGTH / 2, robot.SOLE_WIDTH / 2, SOLE_THICKNESS / 2)
    box_pos = (c[0], c[1], c[2] + SOLE_THICKNESS / 2)
    lines.append(
        f'{ind}<geom name="{p}sole" class="sole" type="box" size="{_vec(half)}" '
        f'pos="{_vec(box_pos)}"/>'
    )
    lines.append(f'{ind}<site name="{p}ankle" pos="0 0 0" size="0.01"/>')
    lines.append(f'{ind}<site name="{p}sole" pos="{_vec(c)}" size="0.01"/>')
    for i in reversed(range(len(robot.LINK_NAMES))):
        ind = indent + "  " * i
        lines.append(f"{ind}</body>")
    return "\n".join(lines)


def _actuator_xml(indent: str) -> str:
    """One <position> actuator per joint, in robot.JOINTS order (so ctrl = q12)."""
    lines = []
    for side in robot.SIDES:
        share = motor_share(side)
        kp = position_gain() * share
        force = robot.JOINT_STALL_TORQUE * share
        limits = robot.joint_limits(side)
        for i, j in enumerate(robot.LEG_JOINTS):
            name = _JOINT_PREFIX[side] + j
            lines.append(
                f'{indent}<position name="{name}" joint="{name}" kp="{_num(kp[i])}" '
                f'ctrlrange="{_vec(limits[i])}" forcerange="{_num(-force[i])} {_num(force[i])}"/>'
            )
    return "\n".join(lines)


def mjcf_text() -> str:
    """The MJCF of the NAO lower body, generated from `naogait_jax.gait.robot` (deterministic)."""
    stand_z = robot.HIP_OFFSET_Z + robot.LEG_LENGTH + robot.FOOT_HEIGHT  # soles on the floor at q=0
    legs = "\n".join(_leg_xml(side, "      ") for side in robot.SIDES)
    return f"""{_header()}
<mujoco model="nao_lower">
  <compiler angle="radian" autolimits="true" inertiafromgeom="false"/>
  <option timestep="{_num(TIMESTEP)}" integrator="implicitfast" solver="Newton" cone="pyramidal"
          iterations="{SOLVER_ITERATIONS}" ls_iterations="{SOLVER_LS_ITERATIONS}"/>
  <statistic center="0 0 0.25" extent="0.6"/>

  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <global azimuth="135" elevation="-20" offwidth="1280" offheight="720"/>
    <quality shadowsize="4096"/>
  </visual>

  <asset>
    <texture name="skybox" type="skybox" builtin="gradient" rgb1="0.3 0.5 0.7" rgb2="0 0 0"
             width="512" height="3072"/>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.2 0.3 0.4" rgb2="0.1 0.2 0.3"
             mark="edge" markrgb="0.8 0.8 0.8" width="300" height="300"/>
    <material name="grid" texture="grid" texrepeat="10 10" texuniform="true" reflectance="0.2"/>
    <material name="shell" rgba="0.85 0.85 0.88 1"/>
    <material name="joint" rgba="0.35 0.35 0.4 1"/>
    <material name="sole" rgba="0.15 0.15 0.15 1"/>
  </asset>

  <default>
    <geom contype="0" conaffinity="0"/>
    <default class="visual">
      <geom group="2" material="shell"/>
    </default>
    <default class="sole">
      <!-- the soles collide with the floor only: contype 1 meets the floor's conaffinity 1, and
           two soles never meet (conaffinity 0) -->
      <geom group="0" contype="1" conaffinity="0" condim="3" priority="1" material="sole"
            friction="{_num(robot.FOOT_FRICTION)} 0.005 0.0001" solref="{_vec(SOLE_SOLREF)}"/>
    </default>
    <joint type="hinge" limited="true"/>
    <position ctrllimited="true" forcelimited="true"/>
  </default>

  <worldbody>
    <light name="sun" directional="true" pos="0 0 3" dir="-0.3 0.3 -1" diffuse="0.6 0.6 0.6"
           castshadow="true"/>
    <geom name="floor" type="plane" size="0 0 0.05" material="grid" contype="0" conaffinity="1"
          condim="3"/>
    <camera name="side" pos="0 -1.1 0.26" xyaxes="1 0 0 0 0 1"/>
    <body name="torso" pos="0 0 {_num(round(stand_z, 6))}">
      <freejoint name="root"/>
      <inertial pos="{_vec(robot.TORSO_COM)}" mass="{_num(robot.TORSO_MASS)}"
                diaginertia="{_vec(robot.TORSO_INERTIA)}"/>
      <geom name="torso_visual" class="visual" type="box" size="0.045 0.07 0.08"
            pos="-0.01 0 0.02"/>
      <geom name="head_visual" class="visual" type="sphere" size="0.06" pos="0 0 0.19"/>
      <camera name="track" mode="trackcom" pos="0.3 -1.0 -0.07" xyaxes="0.96 0.29 0 0 0 1"/>
      <light name="spot" mode="trackcom" pos="0 0 2" dir="0 0 -1" diffuse="0.4 0.4 0.4"/>
      <site name="torso" pos="0 0 0" size="0.01"/>
{legs}
    </body>
  </worldbody>

  <equality>
    <!-- one motor drives both HipYawPitch joints: RHipYawPitch = LHipYawPitch -->
    <joint name="hip_yaw_pitch" joint1="RHipYawPitch" joint2="LHipYawPitch" polycoef="0 1 0 0 0"/>
  </equality>

  <actuator>
{_actuator_xml("    ")}
  </actuator>

  <keyframe>
    <!-- stretched legs, soles on the floor -->
    <key name="zero" qpos="0 0 {_num(round(stand_z, 6))} 1 0 0 0 {" ".join(["0"] * 12)}"/>
  </keyframe>
</mujoco>
"""


# --- loading -------------------------------------------------------------------------------------
def load_model(path: str | os.PathLike[str] | None = None) -> mujoco.MjModel:
    """Load the NAO lower-body model.

    Args:
      path: model file; default `model_path()` (`$NAOGAIT_MODEL` or models/nao_lower.xml, or
        on an installed wheel the same model built in memory: `model_file`).

    Raises:
      FileNotFoundError: with the path, if the file does not exist.
    """
    f = model_file(path)
    if f is None:
        return mujoco.MjModel.from_xml_string(mjcf_text())
    return mujoco.MjModel.from_xml_path(str(f))


# --- name lookups --------------------------------------------------------------------------------
def _id(model: mujoco.MjModel, objtype: mujoco.mjtObj, name: str, what: str) -> int:
    i = mujoco.mj_name2id(model, objtype, name)
    if i < 0:
        raise KeyError(f"no {what} named {name!r} in the model")
    return int(i)


def body_id(model: mujoco.MjModel, name: str) -> int:
    """Index of the body `name` (KeyError if absent)."""
    return _id(model, mujoco.mjtObj.mjOBJ_BODY, name, "body")


def joint_id(model: mujoco.MjModel, name: str) -> int:
    """Index of the joint `name` (KeyError if absent)."""
    return _id(model, mujoco.mjtObj.mjOBJ_JOINT, name, "joint")


def site_id(model: mujoco.MjModel, name: str) -> int:
    """Index of the site `name` (KeyError if absent)."""
    return _id(model, mujoco.mjtObj.mjOBJ_SITE, name, "site")


def geom_id(model: mujoco.MjModel, name: str) -> int:
    """Index of the geom `name` (KeyError if absent)."""
    return _id(model, mujoco.mjtObj.mjOBJ_GEOM, name, "geom")


def actuator_id(model: mujoco.MjModel, name: str) -> int:
    """Index of the actuator `name` (KeyError if absent)."""
    return _id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, name, "actuator")


def joint_qpos_indices(model: mujoco.MjModel) -> np.ndarray:
    """(12,) qpos index of each joint of `robot.JOINTS`."""
    return np.array([model.jnt_qposadr[joint_id(model, j)] for j in robot.JOINTS])


def joint_dof_indices(model: mujoco.MjModel) -> np.ndarray:
    """(12,) qvel / dof index of each joint of `robot.JOINTS`."""
    return np.array([model.jnt_dofadr[joint_id(model, j)] for j in robot.JOINTS])


def actuator_indices(model: mujoco.MjModel) -> np.ndarray:
    """(12,) ctrl index of the actuator of each joint of `robot.JOINTS` (0..11 in this model)."""
    return np.array([actuator_id(model, j) for j in robot.JOINTS])


def root_qpos_index(model: mujoco.MjModel) -> int:
    """qpos index i of the torso free joint: position at [i, i+3), quaternion (w,x,y,z) after."""
    return int(model.jnt_qposadr[joint_id(model, "root")])


def _qpos_gather(model: mujoco.MjModel) -> np.ndarray:
    """(nq,) indices into concat(torso_pos (3), torso_quat (4), q12 (12)) that give qpos."""
    gather = np.full(model.nq, -1)
    r = root_qpos_index(model)
    gather[r : r + 7] = np.arange(7)
    gather[joint_qpos_indices(model)] = 7 + np.arange(12)
    if (gather < 0).any():
        raise ValueError("model has qpos entries outside the root and the 12 NAO joints")
    return gather


def _xp(*arrays: Any) -> Any:
    """jax.numpy if any argument is a JAX array (so the helpers trace under jit), else numpy."""
    for a in arrays:
        if type(a).__module__.startswith("jax"):
            import jax.numpy as jnp

            return jnp
    return np


def qpos_from_joint_angles(
    model: mujoco.MjModel,
    q12: Any,
    torso_pos: Any = (0.0, 0.0, 0.0),
    torso_quat: Any = (1.0, 0.0, 0.0, 0.0),
) -> Any:
    """Assemble MuJoCo qpos from NAO joint angles and the torso pose.

    Args:
      model: this package's model.
      q12: (..., 12) joint angles [rad] in `robot.JOINTS` order.
      torso_pos: (..., 3) torso origin in the world [m].
      torso_quat: (..., 4) torso orientation, unit quaternion (w, x, y, z).

    Returns:
      (..., nq) qpos; a JAX array if any input is one (jit-friendly), else NumPy.
    """
    xp = _xp(q12, torso_pos, torso_quat)
    q12, pos, quat = xp.asarray(q12), xp.asarray(torso_pos), xp.asarray(torso_quat)
    batch = xp.broadcast_shapes(q12.shape[:-1], pos.shape[:-1], quat.shape[:-1])
    parts = [xp.broadcast_to(a, (*batch, a.shape[-1])) for a in (pos, quat, q12)]
    flat = xp.concatenate(parts, axis=-1)
    return flat[..., _qpos_gather(model)]


def joint_angles_from_qpos(model: mujoco.MjModel, qpos: Any) -> tuple[Any, Any, Any]:
    """Split MuJoCo qpos into (q12 (..., 12) [rad], torso_pos (..., 3) [m], torso_quat (..., 4)).

    The inverse of `qpos_from_joint_angles`; q12 in `robot.JOINTS` order.
    """
    r = root_qpos_index(model)
    return qpos[..., joint_qpos_indices(model)], qpos[..., r : r + 3], qpos[..., r + 3 : r + 7]


def crouch_pose(a: float = 0.3) -> np.ndarray:
    """(12,) a symmetric crouch: hip pitch -a, knee 2a, ankle pitch -a [rad], other joints zero.

    The feet stay flat (the pitch angles sum to zero) and the ankles almost under the hips.
    """
    leg = np.array([0.0, 0.0, -a, 2.0 * a, -a, 0.0])
    return np.concatenate([leg, leg])


def crouch_torso_height(a: float = 0.3) -> float:
    """Torso-origin height [m] putting the soles on the floor in `crouch_pose(a)`, torso level."""
    return (
        robot.HIP_OFFSET_Z
        + (robot.THIGH_LENGTH + robot.TIBIA_LENGTH) * math.cos(a)
        + (robot.FOOT_HEIGHT)
    )
