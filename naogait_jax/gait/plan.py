"""The whole-walk plan of one gait: paths, IK joint angles, ZMP, torques per time sample.

`walk_state(params, t, config)` is the per-sample function: it evaluates the paths, solves the
IK, and differentiates the body motion in time exactly (nested forward-mode autodiff through
paths and IK) for the ZMP and the inverse dynamics. `plan_gait` vmaps it over the walk's sample
grid. Both are for one gait; vmap over gaits at the edges.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from naogait_jax import xla_options
from naogait_jax.gait import robot
from naogait_jax.gait.dynamics import walk_dynamics
from naogait_jax.gait.kinematics import _leg_ik_core
from naogait_jax.gait.params import DEFAULT_CONFIG, GaitConfig, GaitParams, check_params
from naogait_jax.gait.preview import lipm_path, zmp_reference
from naogait_jax.gait.trajectory import (
    Timeline,
    ankle_positions,
    contacts,
    correction_knots,
    hip_position,
    load_share,
    rate_grid_length,
    sample_times,
    steady_mask,
    timeline,
)
from naogait_jax.gait.zmp import sole_center_xy, support_signed_distance

Array = jnp.ndarray


class WalkState(NamedTuple):
    """Everything the planner knows at one time sample (shapes for one gait, one sample)."""

    t: Array  # () [s]
    hip: Array  # (3,) hip midpoint, world [m]
    ankles: Array  # (2, 3) left, right ankle centres, world [m]
    q: Array  # (12,) joint angles [rad], JOINTS order
    qd: Array  # (12,) joint velocities [rad/s]
    qdd: Array  # (12,) joint accelerations [rad/s^2]
    torso_acc: Array  # (3,) torso-origin acceleration, world [m/s^2]
    out_of_reach: Array  # (2,) left, right [m]
    com: Array  # (13, 3) body centres of mass, world [m]
    com_acc: Array  # (13, 3) [m/s^2]
    zmp: Array  # (2,) planned ZMP [m]
    zmp_ref: Array  # (2,) ideal ZMP [m]
    load_left: Array  # () left-foot share of the ground wrench
    contact: Array  # (2,) bool, left and right foot on the ground
    margin: Array  # () signed distance of the ZMP inside the support polygon [m]
    tau: Array  # (12,) joint torques [N m]


def _joint_path(tl: Timeline, t: Array, config: GaitConfig):
    """Joint angles (12,) and torso origin (3,) at time t; aux: reach (2,), hip, ankles."""
    hip = hip_position(tl, t, config)
    ankles = ankle_positions(tl, t, config)
    torso = hip + jnp.asarray([0.0, 0.0, robot.HIP_OFFSET_Z], hip.dtype)
    qs, miss = [], []
    for i, side in enumerate(robot.SIDES):
        # Parallel gait: torso and feet upright, so the target is a pure translation.
        rel = tuple(ankles[i, k] - torso[k] for k in range(3))
        q_leg, m = _leg_ik_core(rel, None, side, 0.0)
        qs += q_leg
        miss.append(m)
    return (jnp.stack(qs), torso), (jnp.stack(miss), hip, ankles)


def gait_timeline(params: GaitParams, config: GaitConfig = DEFAULT_CONFIG) -> Timeline:
    """`trajectory.timeline` of one gait, with hip_path "preview" its multibody correction.

    The pendulum's hip path puts the cart-table ZMP on the reference, not the multibody ZMP of
    the 13 bodies (the legs carry 43% of the mass). Each of `config.preview_passes` passes plans
    the walk on every other sample (`trajectory.correction_knots`), takes the multibody ZMP's
    error against the reference there, and adds the LIPM response to minus that error (summed
    over the passes) to the hip's path: Kajita's dynamics filter, in closed form
    (docs/gait_model.md, "Preview hip path").
    """
    tl = timeline(params, config)
    if tl.hip_lipm is None or config.preview_passes == 0:
        return tl
    times = sample_times(tl, config)[correction_knots(config)]
    u = jnp.zeros(times.shape + (2,), tl.T.dtype)
    pendulum = jax.vmap(lambda t: zmp_reference(tl.hip_lipm, t))(times)
    for _ in range(config.preview_passes):
        zmp = jax.vmap(walk_state_on, in_axes=(None, 0, None))(tl, times, config).zmp
        u = u - (zmp - pendulum)
        # Held from the end on (`trajectory.sample_index` is K after it).
        tl = tl._replace(hip_correction=lipm_path(times, u, tl.hip_lipm.omega, 0.0))
    return tl


def walk_state(params: GaitParams, t: Array, config: GaitConfig = DEFAULT_CONFIG) -> WalkState:
    """The plan of one gait (scalar fields) at one time t [s].

    Joint velocities and accelerations are exact time derivatives of paths + IK (nested
    forward-mode autodiff); body motion follows from them by exact rigid-body kinematics.
    """
    return walk_state_on(gait_timeline(params, config), t, config)


def walk_state_on(tl: Timeline, t: Array, config: GaitConfig = DEFAULT_CONFIG) -> WalkState:
    """`walk_state` from the gait's `Timeline` (computed once per gait by a caller that loops
    over the samples)."""
    t = jnp.asarray(t, tl.T.dtype)
    one = jnp.ones_like(t)

    def first(tt):
        p, dp, aux = jax.jvp(lambda s: _joint_path(tl, s, config), (tt,), (one,), has_aux=True)
        return (p, dp), aux

    ((q, torso), (qd, _)), (_, (qdd, torso_acc)), (miss, hip, ankles) = jax.jvp(
        first, (t,), (one,), has_aux=True
    )
    lam = load_share(tl, t, config)
    dyn = walk_dynamics(q, qd, qdd, torso, torso_acc, lam, config.gravity)
    zmp = jnp.stack(dyn.zmp)
    c_left = sole_center_xy(ankles[0], "left")
    c_right = sole_center_xy(ankles[1], "right")
    zmp_ref = lam * c_left + (1.0 - lam) * c_right
    contact = contacts(tl, t, config)
    margin = support_signed_distance(zmp, c_left, c_right, contact)
    stack_vecs = lambda vs: jnp.stack([jnp.stack(v) for v in vs])  # 13 tuples -> (13, 3)
    com, com_acc = stack_vecs(dyn.com), stack_vecs(dyn.com_acc)
    return WalkState(
        t=t,
        hip=hip,
        ankles=ankles,
        q=q,
        qd=qd,
        qdd=qdd,
        torso_acc=torso_acc,
        out_of_reach=miss,
        com=com,
        com_acc=com_acc,
        zmp=zmp,
        zmp_ref=zmp_ref,
        load_left=lam,
        contact=contact,
        margin=margin,
        tau=dyn.tau,
    )


class GaitPlan(NamedTuple):
    """A whole walk of one gait sampled on its grid; K = config.n_samples.

    t (K,) [s]; q, qd, qdd (K, 12) [rad, rad/s, rad/s^2] in JOINTS order; left_ankle,
    right_ankle, hip (K, 3) world [m]; zmp, zmp_ref (K, 2) [m]; load_left (K,); contact (K, 2)
    bool; margin (K,) [m]; tau (K, 12) [N m]; out_of_reach (K, 2) [m]; com, com_acc (K, 13, 3);
    steady (K,) bool mask of the steady steps; left_sole, right_sole (K, 2) sole centres
    (support polygon) [m].
    """

    t: Array
    q: Array
    qd: Array
    qdd: Array
    left_ankle: Array
    right_ankle: Array
    hip: Array
    zmp: Array
    zmp_ref: Array
    load_left: Array
    contact: Array
    margin: Array
    tau: Array
    out_of_reach: Array
    com: Array
    com_acc: Array
    steady: Array
    left_sole: Array
    right_sole: Array


def plan_at(params: GaitParams, times: Array, config: GaitConfig = DEFAULT_CONFIG) -> WalkState:
    """`walk_state` of one gait at (K,) times: every field gains a leading K axis."""
    return jax.vmap(lambda t: walk_state(params, t, config))(times)


def gait_plan_from_states(s: WalkState, config: GaitConfig) -> GaitPlan:
    """Assemble a `GaitPlan` from `plan_at` output on the walk's own sample grid."""
    return GaitPlan(
        t=s.t,
        q=s.q,
        qd=s.qd,
        qdd=s.qdd,
        left_ankle=s.ankles[:, 0],
        right_ankle=s.ankles[:, 1],
        hip=s.hip,
        zmp=s.zmp,
        zmp_ref=s.zmp_ref,
        load_left=s.load_left,
        contact=s.contact,
        margin=s.margin,
        tau=s.tau,
        out_of_reach=s.out_of_reach,
        com=s.com,
        com_acc=s.com_acc,
        steady=jnp.asarray(steady_mask(config)),
        left_sole=jax.vmap(lambda a: sole_center_xy(a, "left"))(s.ankles[:, 0]),
        right_sole=jax.vmap(lambda a: sole_center_xy(a, "right"))(s.ankles[:, 1]),
    )


def _plan(params: GaitParams, config: GaitConfig) -> GaitPlan:
    tl = gait_timeline(params, config)
    times = sample_times(tl, config)
    states = jax.vmap(lambda t: walk_state_on(tl, t, config))(times)
    return gait_plan_from_states(states, config)


# plan_gait's program: called outside a jit (a user's plan, or jax.grad of one), the planner
# runs as one compiled program instead of op by op (a first call 16 -> 10 s on 2 cores, later
# ones milliseconds); inside another trace it is inlined there (see xla_options._Jit).
_plan_jit = xla_options.jit(_plan, static_argnames=("config",))


def plan_gait(
    params: GaitParams, config: GaitConfig = DEFAULT_CONFIG, *, strict: bool = False
) -> GaitPlan:
    """The whole walk of one gait (scalar fields) on its sample grid; see `GaitPlan`.

    strict=True raises ValueError for parameters outside `param_bounds(config)` (checked on the
    host, so not under jit); otherwise such gaits are planned as given. Jitted (config static);
    differentiable; usable inside a user's jit, vmap or grad.
    """
    if strict:
        check_params(params, config)
    return _plan_jit(params, config)


def sample_rate_times(params: GaitParams, rate_hz: float, config: GaitConfig = DEFAULT_CONFIG):
    """Times [s] of a uniform grid at `rate_hz` over one gait's whole walk (host NumPy array;
    host arithmetic only, so no JAX op is dispatched, nor compiled on a first call)."""
    return np.arange(rate_grid_length(float(params.T), config, rate_hz)) / rate_hz
