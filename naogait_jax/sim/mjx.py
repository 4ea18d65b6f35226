"""The MJX backends "mjx" and "warp": one jit-compiled function (`_mjx_fn`), `jax.vmap` over gaits
of a `lax.scan` over control ticks with an inner `lax.scan` over the physics substeps of a tick.

"mjx" steps the physics with MJX's JAX implementation (float32 unless x64 is on), "warp" with
MuJoCo Warp's (NVIDIA Warp kernels called from JAX; float32; needs warp-lang). Here also what they
need: `mjx_model` (with Warp's CUDA-graph mode, WARP_GRAPH_MODES), `mjx_data` (Warp's buffers
sized for the batch), `warp_available` and the fix of Warp's int32 sensor-type bitmasks.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from naogait_jax import sharding as shd
from naogait_jax.sim import model as nm
from naogait_jax.sim import servo
from naogait_jax.sim.layout import SAGITTAL, _layout, _observe, _step_terms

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


# The model fields a randomised rollout changes (`layout.ModelError`): servo gains, masses and
# inertias, the torso's centre of mass, sole friction and contact softness.
RANDOMIZED_FIELDS = (
    "actuator_gainprm", "actuator_biasprm", "body_mass", "body_inertia", "body_ipos",
    "geom_friction", "geom_solref",
)  # fmt: skip


@functools.lru_cache(maxsize=8)
def _mjx_fn(
    m: mujoco.MjModel,
    nsub: int,
    linear: bool,
    with_qpos: bool = False,
    impl: str = "jax",
    graph_mode: str | None = None,
    balance: servo.BalanceGains | None = None,
    randomized: bool = False,
):
    """jit(vmap(one-gait rollout)) for this model (compiled once per batch shape).

    balance: gains of the feedback added to each tick's commands (None: open loop), as the
    native backend's `_closed_loop`. randomized: each rollout also takes its own model fields
    (RANDOMIZED_FIELDS), a push on the torso and the noise on the feedback's readings, as the
    native backend's `Disturbance`.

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

    torso = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "torso")

    def one(qpos0, ctrl, steady, q_plan, qd_plan, stance, fields, push, noise, n: int):
        mx_i = mx.replace(**fields) if randomized else mx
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
            if randomized:  # the push: impulse / duration over [start, start + duration)
                on = (t_pre >= push[2]) & (t_pre < push[2] + push[3])
                force = jnp.where(on, push[:2] / push[3], 0.0)
                d = d.replace(xfrc_applied=d.xfrc_applied.at[torso, :2].set(force))
            d = mjx.step(mx_i, d)
            power, tau_abs = _step_terms(jnp, d.sensordata, qvel_pre, lay)
            in_win = (t_pre >= steady[0]) & (t_pre < steady[1])
            acc = dict(
                energy=acc["energy"] + power.sum() * lay.dt,
                energy_steady=acc["energy_steady"]
                + jnp.where(in_win, power[sagittal].sum(), 0.0) * lay.dt,
                peak_torque=jnp.maximum(acc["peak_torque"], tau_abs),
            )
            return (d, acc, u0, u1), None

        def tick(carry, xs):
            d, acc, fb = carry
            u01, (q, qd, c, z) = xs[:2], xs[2:]
            if balance is not None:
                r, v = lay.root, lay.root_dof
                quat, angvel = d.qpos[r + 3 : r + 7], d.qvel[v + 3 : v + 6]
                q_meas = d.qpos[lay.qpos_joints]
                if randomized:  # what the readings are off by (as native's _closed_loop)
                    quat = quat.at[1:3].add(quat[0] * z[:2] / 2)
                    angvel, q_meas = angvel + z[2:5], q_meas + z[5:]
                err = q - q_meas, qd - d.qvel[lay.dof_joints]
                att = quat, angvel
                ff = u01[0] - q  # this tick's fed-forward lag
                dt = nsub * lay.dt
                off, fb = servo.feedback_step(jnp, fb, *att, *err, ff, c, balance, dt)
                u01 = tuple(u + off.astype(u.dtype) for u in u01)
            (d, acc, _, _), _ = jax.lax.scan(
                substep,
                (d, acc, u01[0], u01[1]),
                jnp.asarray(frac, dtype),
                unroll=nsub if address_keyed else 1,
            )
            return (d, acc, fb), _observe(jnp, d.qpos, d.sensordata, lay, with_qpos)

        ctrl = ctrl.astype(dtype)
        xs = (ctrl[:-1], ctrl[1:], q_plan[:-1].astype(dtype), qd_plan[:-1].astype(dtype),
              stance[:-1].astype(dtype), noise.astype(dtype))  # fmt: skip
        fb0 = servo.feedback_init(jnp, (), dtype)
        (_, acc, _), obs = jax.lax.scan(tick, (d, acc0, fb0), xs)
        return obs, acc

    def batch(qpos0, ctrl, steady, q_plan, qd_plan, stance, fields, push, noise):
        one_n = functools.partial(one, n=qpos0.shape[0])
        return jax.vmap(one_n)(qpos0, ctrl, steady, q_plan, qd_plan, stance, fields, push, noise)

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
    plan: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
    disturbance=None,
) -> tuple[dict, dict]:
    """The MJX (or Warp) rollout of `_native_rollout`'s arguments (plan: the planned joint
    angles and velocities the feedback tracks, each (N, K+1, 12), and the planned sole contacts
    (N, K+1, 2); disturbance: a `native.Disturbance`, backend "mjx" only)."""
    x64 = jax.config.jax_enable_x64 and impl == "jax"  # Warp computes in float32 only
    dtype = jnp.float64 if x64 else jnp.float32
    randomized = disturbance is not None
    fn = _mjx_fn(m, nsub, linear, with_qpos, impl, graph_mode, balance, randomized)
    zeros = np.zeros_like(ctrl)
    q, qd, stance = plan if plan is not None else (zeros, zeros, zeros[..., :2])
    n, n_ticks = ctrl.shape[0], ctrl.shape[1] - 1
    if randomized:
        models = disturbance.models or [m] * n
        fields = {f: np.stack([getattr(mi, f) for mi in models]) for f in RANDOMIZED_FIELDS}
        push, noise = disturbance.push, disturbance.noise_draws(n_ticks)
    else:  # placeholders the compiled function ignores
        fields, push, noise = {}, np.zeros((n, 4)), np.zeros((n, n_ticks, 17))
    fields = {f: np.asarray(v, dtype) for f, v in fields.items()}  # all float fields
    args = tuple(np.asarray(a, dtype) for a in (qpos0, ctrl, steady, q, qd, stance))
    args = (*args, fields, np.asarray(push, dtype), np.asarray(noise, dtype))
    if sharding is not None:
        # Each device rolls out its own gaits (the vmapped rollout partitions along the batch).
        args = shd.shard_population(args, sharding)
    obs, acc = fn(*args)
    to_np = lambda tree: {k: np.asarray(v, float) for k, v in shd.to_host(tree).items()}
    return to_np(obs), to_np(acc)
