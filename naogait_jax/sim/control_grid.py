"""The planned walks on the control grid: what the servos are commanded and the rollout is scored
against.

`sim_config` gives the walk simulated (n_steps = steady steps + 1); `_reference` plans every gait
of a batch (jit + vmap of `naogait_jax.gait.plan.plan_at`) at the control ticks
t_k = k / control_rate of one common grid, flags the plans that ask the impossible (a leg out of
reach, a joint target outside its range) and turns the planned angles and load into the servo
commands (`naogait_jax.sim.servo`).
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from naogait_jax import xla_options
from naogait_jax.gait import robot
from naogait_jax.gait.params import DEFAULT_CONFIG, GaitConfig, GaitParams
from naogait_jax.gait.plan import plan_at
from naogait_jax.gait.trajectory import timeline
from naogait_jax.sim import model as nm
from naogait_jax.sim import servo

PLAN_REACH_TOL = 1e-3  # [m] a plan whose leg is further out of reach is flagged
PLAN_RANGE_TOL = 1e-3  # [rad] a target further outside the joint range (clipped) is flagged
_SOLE_OFFSET = np.stack([robot.sole_center(s)[:2] for s in robot.SIDES])  # (2, 2) ankle -> sole
DEFAULT_STEADY_STEPS = 10


# --- planning on the control grid ----------------------------------------------------------------
@functools.lru_cache(maxsize=8)
def _plan_fn(config: GaitConfig):
    """jit(vmap(plan_at)) over gaits, keeping what the simulation needs."""

    def one(p: GaitParams, times: jnp.ndarray):
        s = plan_at(p, times, config)
        return s.q, s.qd, s.qdd, s.tau, s.hip, s.ankles, s.zmp, s.contact, s.out_of_reach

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
    qd: np.ndarray | None = None  # (N, K+1, 12) planned joint velocities [rad/s] (0: not finite)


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
    q, qd, qdd, tau, hip, ankles, zmp, contact, miss = (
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
    qd = finite_plan(qd)
    ctrl = servo.commands(q, qd, finite_plan(qdd), finite_plan(tau), controller)
    ctrl = np.clip(ctrl, lo, hi)
    T = np.maximum(np.asarray(p.T, float), 0.05)
    return _Reference(
        t=t,
        q=q,
        qd=qd,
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
