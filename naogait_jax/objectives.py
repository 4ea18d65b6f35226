"""The three objectives and the constraint violation of a gait (seed section 3.2).

`evaluate_one` scores one gait from its plan; `evaluate` is its jitted vmap over a population.
Definitions: docs/gait_model.md. Everything stays finite for any finite parameters: infeasible
gaits are flagged by a positive violation, never by NaN.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from naogait_jax import robot, xla_options
from naogait_jax import sharding as shd
from naogait_jax.params import DEFAULT_CONFIG, GaitConfig, GaitParams, bounds_arrays
from naogait_jax.plan import GaitPlan, _plan

Array = jnp.ndarray

OBJECTIVE_NAMES: tuple[str, ...] = ("S", "E", "F_v")
OBJECTIVE_UNITS: tuple[str, ...] = ("m", "J", "s/m")
VIOLATION_TERMS: tuple[str, ...] = (
    "bounds",
    "joint_limits",
    "reach",
    "zmp",
    "speed",
    "torque",
    "ground",
)
SAGITTAL = np.array([2, 3, 4, 8, 9, 10])  # HipPitch, KneePitch, AnklePitch of both legs


def _sagittal(x: Array) -> Array:
    # Static slices rather than an index array: robust to switching x64 on and off.
    return jnp.concatenate([x[:, 2:5], x[:, 8:11]], axis=1)


H_MIN = 1e-3  # [m] F_v = T / max(H, H_MIN) keeps H = 0 finite
_LENGTH_SCALE = 0.01  # [m] violation lengths are counted in centimetres


class Evaluation(NamedTuple):
    """Scores of a gait (or, from `evaluate`, of a population with a leading N axis).

    objectives: (..., 3) [S m, E J, F_v s/m]; violation: (...) >= 0, 0 = feasible;
    diagnostics: dict of (...) arrays: S_mean [m], E_torque [N m] (the seed's averaged-torque
    index), speed [m/s] and every violation term by name (VIOLATION_TERMS).
    """

    objectives: Array
    violation: Array
    diagnostics: dict


def score_plan(params: GaitParams, plan: GaitPlan, config: GaitConfig) -> Evaluation:
    """Objectives and violation of one gait from its plan."""
    dtype = plan.q.dtype
    steady = jnp.asarray(plan.steady, dtype)
    n_steady = config.n_steps - 1
    T = jnp.maximum(jnp.asarray(params.T, dtype), 0.05)
    H = jnp.asarray(params.H, dtype)

    dist = jnp.sqrt(jnp.sum((plan.zmp - plan.zmp_ref) ** 2, -1) + 1e-18)
    S = jnp.sum(steady * dist) / n_steady
    S_mean = jnp.sum(steady * dist) / jnp.sum(steady)

    dt = T / config.samples_per_step
    power = jnp.abs(_sagittal(plan.tau) * _sagittal(plan.qd))  # (K, 6) [W]
    E = dt * jnp.sum(steady[:, None] * power) / n_steady
    E_torque = jnp.sum(steady * jnp.sum(jnp.abs(_sagittal(plan.tau)), -1)) / jnp.sum(steady)
    F_v = T / jnp.maximum(H, H_MIN)

    lo, hi = bounds_arrays(dtype)
    x = jnp.stack([jnp.asarray(v, dtype) for v in params])
    bounds = jnp.sum((jnp.maximum(lo - x, 0.0) + jnp.maximum(x - hi, 0.0)) / (hi - lo))
    lim = jnp.asarray(robot.JOINT_LIMITS, dtype)
    over = jnp.maximum(plan.q - lim[:, 1], 0.0) + jnp.maximum(lim[:, 0] - plan.q, 0.0)
    joint_limits = jnp.sum(jnp.max(over, axis=0))
    reach = jnp.max(jnp.sum(plan.out_of_reach, -1)) / _LENGTH_SCALE
    zmp = jnp.max(jnp.maximum(config.zmp_margin - plan.margin, 0.0)) / _LENGTH_SCALE
    vmax = jnp.asarray(np.tile(robot.JOINT_MAX_SPEED, 2), dtype)
    speed = jnp.max(jnp.maximum(jnp.abs(plan.qd) / vmax - 1.0, 0.0))
    tmax = jnp.asarray(np.tile(robot.JOINT_STALL_TORQUE, 2), dtype)
    torque = jnp.max(jnp.maximum(jnp.abs(plan.tau) / tmax - 1.0, 0.0))
    sole_low = jnp.minimum(plan.left_ankle[:, 2], plan.right_ankle[:, 2]) - robot.FOOT_HEIGHT
    ground = jnp.max(jnp.maximum(-sole_low, 0.0)) / _LENGTH_SCALE

    terms = dict(
        bounds=bounds,
        joint_limits=joint_limits,
        reach=reach,
        zmp=zmp,
        speed=speed,
        torque=torque,
        ground=ground,
    )
    violation = sum(terms.values())
    diagnostics = dict(S_mean=S_mean, E_torque=E_torque, speed_mps=H / T, **terms)
    return Evaluation(jnp.stack([S, E, F_v]), violation, diagnostics)


def _evaluate_one(params: GaitParams, config: GaitConfig) -> Evaluation:
    return score_plan(params, _plan(params, config), config)


# One gait, jitted: tracing the pipeline takes seconds of Python, and vmap of a jitted function
# batches its cached trace, so every batch size (and every device's share) reuses one trace.
# Called outside a jit it runs as one compiled program, not op by op (under a top-level
# jax.grad too, there with XLA's default options: see xla_options._Jit).
_evaluate_one_jit = xla_options.jit(_evaluate_one, static_argnames=("config",))


def evaluate_one(params: GaitParams, config: GaitConfig = DEFAULT_CONFIG) -> Evaluation:
    """Scores of one gait (scalar fields): objectives (3,), violation (), diagnostics.

    Jitted (config static); differentiable; usable inside a user's jit, vmap or grad.
    """
    return _evaluate_one_jit(params, config)


CPU_CHUNK = 64  # gaits per vectorised chunk on the CPU: keeps a chunk's samples in cache


def _cpu_chunk(n: int) -> int | None:
    """Gaits per vectorised chunk for n gaits on the CPU, None for one vmap of all n.

    A chunk size that divides n (between CPU_CHUNK / 2 and CPU_CHUNK) leaves no remainder, whose
    separate vmap would be a second copy of the pipeline to compile; above 2 CPU_CHUNK gaits
    CPU_CHUNK is taken anyway.
    """
    if n <= CPU_CHUNK:
        return None
    for d in range(CPU_CHUNK, CPU_CHUNK // 2 - 1, -1):
        if n % d == 0:
            return d
    return CPU_CHUNK if n > 2 * CPU_CHUNK else None


def _evaluate_local(params: GaitParams, config: GaitConfig) -> Evaluation:
    """Scores of the (n,) population held on one device (traced; no jit of its own)."""
    one = lambda p: _evaluate_one_jit(p, config)
    chunk = _cpu_chunk(params.T.shape[0]) if jax.default_backend() == "cpu" else None
    if chunk is not None:
        # On the CPU a whole large population in one vmap spills the caches (throughput falls
        # by half from 64 to 4096 gaits, and the main job's 100 gaits run 12% faster as two
        # chunks of 50); lax.map over vmapped chunks keeps the best rate.
        return jax.lax.map(one, params, batch_size=chunk)
    return jax.vmap(one)(params)


_evaluate_batch = xla_options.jit(_evaluate_local, static_argnames=("config",))


@xla_options.jit(static_argnames=("config", "sharding"))
def _evaluate_sharded(params: GaitParams, config: GaitConfig, sharding) -> Evaluation:
    # Each device scores its own rows: no communication, scores stay where the gaits are.
    return shd.map_rows(lambda p: _evaluate_local(p, config), sharding)(params)


def evaluate(params: GaitParams, config: GaitConfig = DEFAULT_CONFIG) -> Evaluation:
    """Scores of a population: params fields (N,) -> objectives (N, 3), violation (N,).

    Scalar fields are treated as a population of one (the result keeps a leading axis of 1).
    jit-compiled once per population size and config; differentiable in the parameters.
    A population sharded over several devices (:func:`naogait_jax.sharding.shard_population`)
    is scored where it lies, each device its own rows, and the scores come back sharded alike.
    """
    p = GaitParams(*(jnp.atleast_1d(jnp.asarray(v, dtype=jnp.result_type(float))) for v in params))
    shapes = {v.shape for v in p}
    if len(shapes) != 1 or len(next(iter(shapes))) != 1:
        raise ValueError(f"evaluate: all GaitParams fields need the same (N,) shape, got {shapes}")
    sharding = shd.sharding_of(p)  # asarray keeps a sharded population where it is
    if sharding is not None:
        return _evaluate_sharded(p, config, sharding)
    return _evaluate_batch(p, config)


@xla_options.jit(static_argnames=("config",))
def evaluate_array(x: Array, config: GaitConfig = DEFAULT_CONFIG) -> tuple[Array, Array]:
    """Optimiser-facing form: x (N, 6) in GaitParams field order -> (F (N, 3), violation (N,))."""
    ev = jax.vmap(lambda row: _evaluate_one_jit(GaitParams.from_array(row), config))(x)
    return ev.objectives, ev.violation
