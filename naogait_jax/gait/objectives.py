"""The three objectives and the constraint violation of a gait (seed section 3.2).

`evaluate_one` scores one gait from its plan; `evaluate` is its jitted vmap over a population.
Definitions: docs/gait_model.md. Infeasible gaits are flagged by a positive violation, never by
NaN: parameters outside the model's domain (non-finite, or finite but absurd) score +inf.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from naogait_jax import sharding as shd
from naogait_jax import xla_options
from naogait_jax.gait import robot
from naogait_jax.gait.params import (
    DEFAULT_CONFIG,
    GaitConfig,
    GaitParams,
    bounds_arrays,
    param_bounds,
)
from naogait_jax.gait.plan import GaitPlan, _plan, gait_timeline, walk_state_on
from naogait_jax.gait.trajectory import is_steady, sample_time, steady_mask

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
    "clearance",
    "walk_speed",
)
SAGITTAL = robot.SAGITTAL


def _sagittal(x: Array) -> Array:
    # (12,) -> (6,). Static slices rather than an index array: robust to switching x64 on and off.
    return jnp.concatenate([x[2:5], x[8:11]])


H_MIN = 1e-3  # [m] F_v = T / max(H, H_MIN) keeps H = 0 finite
_LENGTH_SCALE = 0.01  # [m] violation lengths are counted in centimetres
_SPEED_SCALE = 0.01  # [m/s] and walking speeds in centimetres a second


def reference_point(config: GaitConfig = DEFAULT_CONFIG) -> np.ndarray:
    """(3,) [S m, E J, F_v s/m] the gait problem's hypervolume reference point, fixed by its
    bounds and constraints, so that the hypervolumes of runs (other seeds, other optimisers)
    compare. Every feasible gait lies below it in each objective:

    - S: the planned and the ideal ZMP both lie in the support polygon (the zmp constraint;
      the ideal ZMP is a blend of the sole centres), so each sample's distance is at most the
      polygon's diameter: both soles, the feet `foot_separation` apart and up to 2 H_max in x;
      S sums `samples_per_step` samples a step;
    - E: every sagittal joint within its torque and speed limits (the torque and speed
      constraints) for a whole step of the longest period;
    - F_v = T / H <= 1 / min_speed (the walk_speed constraint), else T_max / H_MIN.
    """
    lo, hi = param_bounds(config)
    length = 2.0 * hi.H + robot.SOLE_LENGTH
    width = config.foot_separation + robot.SOLE_WIDTH
    S = config.samples_per_step * float(np.hypot(length, width))
    work = np.tile(robot.JOINT_STALL_TORQUE * robot.JOINT_MAX_SPEED, 2)[SAGITTAL]
    E = float(np.sum(work)) * hi.T
    F_v = 1.0 / config.min_speed if config.min_speed > 0 else hi.T / H_MIN
    return np.array([S, E, min(F_v, hi.T / H_MIN)])


class Evaluation(NamedTuple):
    """Scores of a gait (or, from `evaluate`, of a population with a leading N axis).

    objectives: (..., 3) [S m, E J, F_v s/m]; violation: (...) >= 0, 0 = feasible;
    diagnostics: dict of (...) arrays: S_mean [m], E_torque [N m] (the seed's averaged-torque
    index), speed [m/s] and every violation term by name (VIOLATION_TERMS).
    """

    objectives: Array
    violation: Array
    diagnostics: dict


class SampleTerms(NamedTuple):
    """One sample's share of a gait's scores (scalars): the objectives' sums over the steady
    samples and the constraint terms' maxima over the walk (all >= 0, so 0 starts both)."""

    sums: tuple  # steady * (ZMP error [m], sagittal power [W], sagittal |torque| sum [N m])
    maxima: tuple  # 12 joint-limit overshoots [rad], then reach, zmp, speed, torque, ground


def _torque_term(tau, qd, qdd, tmax, vmax, arm, share: float | None):
    """How far a sample's torques exceed the motors (>= 0). share None: |tau| <= stall torque
    (the thesis'); else the motor's torque-speed line, |tau + J q̈ + b q̇| <= share x stall: the
    load, the geared rotor's inertia J (`robot.JOINT_ARMATURE`) and the back-EMF b = stall / top
    speed, all of which the motor gives (the simulated motor's: docs/simulation.md, "The
    servos")."""
    if share is None:
        return jnp.max(jnp.maximum(jnp.abs(tau) / tmax - 1.0, 0.0))
    return jnp.max(jnp.maximum(jnp.abs((tau + arm * qdd) / tmax + qd / vmax) - share, 0.0))


def sample_terms(
    q, qd, qdd, tau, zmp, zmp_ref, margin, out_of_reach, ankle_z, steady, config: GaitConfig
) -> SampleTerms:
    """`SampleTerms` of one sample: q, qd, qdd, tau (12,); zmp, zmp_ref (2,); margin ();
    out_of_reach (2,); ankle_z (2,) left and right ankle heights [m]; steady () 0/1 weight of
    the sample."""
    dtype = q.dtype
    dist = jnp.sqrt(jnp.sum((zmp - zmp_ref) ** 2) + 1e-18)
    power = jnp.sum(jnp.abs(_sagittal(tau * qd)))  # [W]
    torque_sum = jnp.sum(jnp.abs(_sagittal(tau)))
    lim = jnp.asarray(robot.JOINT_LIMITS, dtype)
    over = jnp.maximum(q - lim[:, 1], 0.0) + jnp.maximum(lim[:, 0] - q, 0.0)
    vmax = jnp.asarray(np.tile(robot.JOINT_MAX_SPEED, 2), dtype)
    tmax = jnp.asarray(np.tile(robot.JOINT_STALL_TORQUE, 2), dtype)
    arm = jnp.asarray(np.tile(robot.JOINT_ARMATURE, 2), dtype)
    sole_low = jnp.minimum(ankle_z[0], ankle_z[1]) - robot.FOOT_HEIGHT
    maxima = (
        *(over[j] for j in range(12)),
        jnp.sum(out_of_reach) / _LENGTH_SCALE,
        jnp.maximum(config.zmp_margin - margin, 0.0) / _LENGTH_SCALE,
        jnp.max(jnp.maximum(jnp.abs(qd) / vmax - 1.0, 0.0)),
        _torque_term(tau, qd, qdd, tmax, vmax, arm, config.motor_torque_share),
        jnp.maximum(-sole_low, 0.0) / _LENGTH_SCALE,
    )
    return SampleTerms((steady * dist, steady * power, steady * torque_sum), maxima)


def finish_scores(params: GaitParams, terms: SampleTerms, config: GaitConfig) -> Evaluation:
    """Objectives and violation of one gait from its `SampleTerms` summed (sums) and maximised
    (maxima) over the walk's samples."""
    dtype = terms.sums[0].dtype
    n_steady = config.n_steps - 1
    steady_count = float(np.sum(steady_mask(config)))
    T = jnp.maximum(jnp.asarray(params.T, dtype), 0.05)
    H = jnp.asarray(params.H, dtype)
    dist_sum, power_sum, torque_sum = terms.sums
    S = dist_sum / n_steady
    dt = T / config.samples_per_step
    E = dt * power_sum / n_steady
    F_v = T / jnp.maximum(H, H_MIN)

    lo, hi = bounds_arrays(dtype, config)
    x = jnp.stack([jnp.asarray(v, dtype) for v in params])
    bounds = jnp.sum((jnp.maximum(lo - x, 0.0) + jnp.maximum(x - hi, 0.0)) / (hi - lo))
    joint_limits = sum(terms.maxima[1:12], terms.maxima[0])
    reach, zmp, speed, torque, ground = terms.maxima[12:]
    # The swing sole stays parallel to the floor and its lift peaks at mid-swing at Z1, so Z1
    # is the mid-swing clearance of its lowest point; the walking speed is H / T.
    Z1 = jnp.asarray(params.Z1, dtype)
    clearance = jnp.maximum(config.min_clearance - Z1, 0.0) / _LENGTH_SCALE
    walk_speed = jnp.maximum(config.min_speed - H / T, 0.0) / _SPEED_SCALE
    terms_by_name = dict(
        bounds=bounds,
        joint_limits=joint_limits,
        reach=reach,
        zmp=zmp,
        speed=speed,
        torque=torque,
        ground=ground,
        clearance=clearance,
        walk_speed=walk_speed,
    )
    violation = sum(terms_by_name.values())
    # Parameters far outside the model's domain (NaN or inf, or finite but absurd: T ~ 3e6 s,
    # H ~ 3e11 m) overflow somewhere in the plan and leave a NaN term; such a gait is infeasible,
    # and a NaN would compare False both ways (v <= 0 and v > 0), so it is scored +inf.
    violation = jnp.where(jnp.isnan(violation), jnp.inf, violation)
    diagnostics = dict(
        S_mean=dist_sum / steady_count,
        E_torque=torque_sum / steady_count,
        speed_mps=H / T,
        **terms_by_name,
    )
    return Evaluation(jnp.stack([S, E, F_v]), violation, diagnostics)


def score_plan(params: GaitParams, plan: GaitPlan, config: GaitConfig) -> Evaluation:
    """Objectives and violation of one gait from its plan."""
    ankle_z = jnp.stack([plan.left_ankle[:, 2], plan.right_ankle[:, 2]], -1)
    per_sample = jax.vmap(lambda *a: sample_terms(*a, config))(
        plan.q,
        plan.qd,
        plan.qdd,
        plan.tau,
        plan.zmp,
        plan.zmp_ref,
        plan.margin,
        plan.out_of_reach,
        ankle_z,
        jnp.asarray(plan.steady, plan.q.dtype),
    )
    reduced = SampleTerms(
        tuple(jnp.sum(v) for v in per_sample.sums), tuple(jnp.max(v) for v in per_sample.maxima)
    )
    return finish_scores(params, reduced, config)


def evaluate_one_by_samples(params: GaitParams, config: GaitConfig = DEFAULT_CONFIG) -> Evaluation:
    """`evaluate_one`'s scores by a loop over the walk's samples, accumulating each sample's
    `SampleTerms`, instead of a plan of the whole walk: the same functions, summed in another
    order. What the GPU's fused kernel runs (`naogait_jax.contrib.fused`); a loop carries 20 numbers
    where the plan holds every sample's."""
    tl = gait_timeline(params, config)
    dtype = tl.T.dtype

    def body(k, acc):
        s = walk_state_on(tl, sample_time(tl, k, config), config)
        steady = is_steady(k, config).astype(dtype)
        st = sample_terms(
            s.q, s.qd, s.qdd, s.tau, s.zmp, s.zmp_ref, s.margin, s.out_of_reach, s.ankles[:, 2],
            steady, config,
        )  # fmt: skip
        return SampleTerms(
            tuple(a + b for a, b in zip(acc.sums, st.sums, strict=True)),
            tuple(jnp.maximum(a, b) for a, b in zip(acc.maxima, st.maxima, strict=True)),
        )

    zero = jnp.zeros((), dtype)
    init = SampleTerms((zero,) * 3, (zero,) * 17)
    return finish_scores(params, jax.lax.fori_loop(0, config.n_samples, body, init), config)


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


# A batch kernel to score populations with instead of XLA's program where it can: a function
# (params, config) -> Evaluation or None (None: XLA's program). None by default; the opt-in GPU
# kernel installs itself (`naogait_jax.contrib.fused.enable`). Read at trace time.
_batch_kernel = None


def _evaluate_local(params: GaitParams, config: GaitConfig) -> Evaluation:
    """Scores of the (n,) population held on one device (traced; no jit of its own)."""
    if _batch_kernel is not None and (ev := _batch_kernel(params, config)) is not None:
        return ev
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
    kernel = None if _batch_kernel is None else _batch_kernel(GaitParams.from_array(x), config)
    if kernel is not None:
        ev = kernel
    else:
        ev = jax.vmap(lambda row: _evaluate_one_jit(GaitParams.from_array(row), config))(x)
    return ev.objectives, ev.violation
