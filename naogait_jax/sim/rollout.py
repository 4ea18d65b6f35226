"""Dynamic verification of planned gaits in MuJoCo: batched MJX rollouts and a native CPU path.

`simulate(params)` walks every gait of a batch in the MuJoCo model (models/nao_lower.xml), from
the planned initial pose, with servo commands at the NAO control rate (100 Hz): by default the
planned angles with the planned load fed forward (`naogait_jax.sim.servo`; docs/simulation.md), and
scores the rollout (`SimMetrics`, with the "walks" verdict). Three backends run the same physics:

- "mjx": one jit-compiled function, `jax.vmap` over gaits of a `lax.scan` over control ticks with
  an inner `lax.scan` over the physics substeps of a tick (float32 unless x64 is on);
- "warp": the same function with MJX's MuJoCo Warp implementation of the physics step (NVIDIA
  Warp kernels called from JAX; float32; on a GPU each step replays one staged CUDA graph,
  `mjx_model`; needs `pip install 'naogait_jax[warp]'`);
- "native": `mujoco.rollout` (C, multithreaded, float64) on the CPU.

Both return the same per-tick observations (`layout._observe`) and per-substep accumulators
(of `layout._step_terms`), and one NumPy function (`metrics._metrics`) scores them, so the metric
definitions are shared exactly. What is read from the physics comes from MuJoCo sensors added to
the model by `sim_model` (actuator forces, sole positions, the sole-floor contacts), which both
backends compute alike.

Control: the reference is the plan's servo commands sampled at the control ticks
t_k = k / control_rate (with controller "feedforward+balance" moved at each tick by the
feedback of `servo.feedback_step`).
interpolation="hold" (default) keeps ctrl = q_plan(t_k) over [t_k, t_k+1) (zero-order hold, as
NAO's 10 ms joint command cycle does); "linear" interpolates q_plan(t_k) -> q_plan(t_k+1) over
the physics substeps of the tick.

This module holds `simulate` and takes the rest from the modules of naogait_jax.sim, by topic
(their public names are importable from here as well): `layout` (the simulation model,
`ModelError`, what is read from its physics, the initial state), `control_grid` (the planned walks
on the control grid, `sim_config`), `native` and `mjx` (the backends; `mjx_model`, `mjx_data`,
`warp_available`) and `metrics` (`SimMetrics`, `SimTrace`, the verdict's thresholds).
"""

from __future__ import annotations

import jax
import numpy as np

from naogait_jax import sharding as shd
from naogait_jax.gait import robot
from naogait_jax.gait.params import GaitConfig, GaitParams
from naogait_jax.sim import servo
from naogait_jax.sim.control_grid import (
    DEFAULT_STEADY_STEPS,
    PLAN_RANGE_TOL,
    PLAN_REACH_TOL,
    _reference,
    sim_config,
)
from naogait_jax.sim.layout import (
    CONTACT_SLOTS,
    NOMINAL,
    SAGITTAL,
    ModelError,
    _initial_obs,
    _layout,
    initial_state,
    sim_model,
)
from naogait_jax.sim.metrics import (
    COP_MIN_LOAD,
    FALL_HEIGHT_FRACTION,
    FALL_TILT_DEG,
    WALK_NET_SLIP,
    WALK_SPEED_TOL,
    WALK_SWING_LOAD,
    SimMetrics,
    SimTrace,
    _metrics,
    metrics_table,
)
from naogait_jax.sim.mjx import (
    _WARP_MISSING,
    WARP_GRAPH_MODES,
    _mjx_rollout,
    mjx_data,
    mjx_model,
    warp_available,
)
from naogait_jax.sim.native import NATIVE_CHUNK_BYTES, Disturbance, _native_rollout

# The public names of the simulation, this module's and those it takes from the others.
__all__ = [
    "BACKENDS",
    "CONTACT_SLOTS",
    "Disturbance",
    "COP_MIN_LOAD",
    "DEFAULT_STEADY_STEPS",
    "FALL_HEIGHT_FRACTION",
    "FALL_TILT_DEG",
    "NATIVE_CHUNK_BYTES",
    "NOMINAL",
    "PLAN_RANGE_TOL",
    "PLAN_REACH_TOL",
    "SAGITTAL",
    "WALK_NET_SLIP",
    "WALK_SPEED_TOL",
    "WALK_SWING_LOAD",
    "WARP_GRAPH_MODES",
    "ModelError",
    "SimMetrics",
    "SimTrace",
    "default_backend",
    "initial_state",
    "metrics_table",
    "mjx_data",
    "mjx_model",
    "sim_config",
    "sim_model",
    "simulate",
    "warp_available",
]


# --- the entry point -----------------------------------------------------------------------------
BACKENDS = ("auto", "mjx", "warp", "native")


def default_backend() -> str:
    """What backend="auto" picks: "native" on a CPU-only JAX, "mjx" with an accelerator.

    On a CPU native mujoco.rollout (multithreaded C) steps this model far faster than MJX
    does; on a GPU MJX's large batches step it faster than native MuJoCo on a CPU. "warp"
    (MuJoCo Warp, replayed as one CUDA graph a step) is faster than MJX on a GPU, in steps and
    in whole walks, but is not picked: warp-lang is optional, its kernels take long to compile
    on a fresh machine, and it takes no sharded gaits (measured with
    benchmarks/bench_rollout.py: BENCHMARKS.md, 'Rollouts'; benchmarks/HISTORY.md, 'MJX and
    native MuJoCo rollouts').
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
    disturbance: Disturbance | None = None,
) -> SimMetrics | tuple[SimMetrics, SimTrace]:
    """Simulate the whole walk (start, steady steps, stop) of every gait in MuJoCo.

    Args:
      params: GaitParams with scalar or (N,) fields [SI].
      config: the walk (default DEFAULT_CONFIG with `steady_steps` = 10 steady steps, i.e.
        n_steps = 11); see `sim_config`.
      controller: what the servos are commanded (`naogait_jax.sim.servo`): "feedforward" (default:
        the planned angles plus the lag that makes the planned torques,
        q + (tau + J qdd + b qd) / kp, with the gains of the model file), "position" (the
        planned angles alone) or "feedforward+balance" (the feed-forward plus torso-attitude
        feedback, joint tracking, the lean's integral and an adaptive feed-forward scale at
        every tick: `servo.feedback_step`).
      balance_gains: that feedback's `servo.BalanceGains` (default: the gait family's,
        `servo.family_gains(config)`).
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
        file's; see `naogait_jax.sim.model`).
      kp_scale: scale of every simulated position gain (controller and sensitivity studies;
        the feed-forward still assumes the model file's gains, as a robot's commands would).
      model_error: how the simulated robot differs from the planned one (`ModelError`: gains,
        masses, torso CoM, friction); the commands stay those of the nominal robot.
      nthread: threads of the native backend.
      return_trace: also return the per-tick `SimTrace`.
      record_qpos: keep the whole MuJoCo qpos of every tick in the trace (for rendering).
      warp_graph_mode: how backend "warp" launches its step on a GPU, one of WARP_GRAPH_MODES
        (default "WARP_STAGED"; see `mjx_model`).
      disturbance: per-gait models, pushes and sensor noise (`native.Disturbance`; backends
        "native" and "mjx"): what `naogait_jax.sim.robustness` randomises.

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
    if disturbance is not None and backend not in ("native", "mjx"):
        raise ValueError(f"backends 'native' and 'mjx' simulate a disturbance, not {backend!r}")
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
    if disturbance is not None and backend not in ("native", "mjx"):
        raise ValueError(
            f"a disturbance is simulated by backends 'native' and 'mjx', not {backend!r}"
        )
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
        balance = servo.BalanceGains(*(balance_gains or servo.family_gains(config)))
    qpos0 = np.stack([initial_state(m, ref.q[i, 0], ref.hip[i, 0]) for i in range(len(ref.q))])
    linear = interpolation == "linear"
    plan = (ref.q, ref.qd, ref.contact.astype(float))  # what the feedback tracks, and where
    if backend == "native":
        obs, acc = _native_rollout(
            m, qpos0, ref.ctrl, nsub, linear, ref.steady, nthread, record_qpos, balance,
            plan, disturbance,
        )  # fmt: skip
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
            plan,
            disturbance,
        )
    obs0 = _initial_obs(m, qpos0, ref.ctrl[:, 0], record_qpos)
    obs = {k: np.concatenate([obs0[k][:, None], v], axis=1) for k, v in obs.items()}
    metrics, trace = _metrics(ref, obs, acc, lay, config)
    return (metrics, trace) if return_trace else metrics
