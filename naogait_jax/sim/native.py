"""The native backend: `mujoco.rollout` (C, multithreaded, float64) on the CPU.

`_native_rollout` rolls out a batch of gaits in chunks that fit NATIVE_CHUNK_BYTES of host
memory, open loop in one call per chunk, or tick by tick with the torso-attitude feedback
(`_closed_loop`).
"""

from __future__ import annotations

from typing import NamedTuple

import mujoco
import numpy as np

from naogait_jax.sim import model as nm
from naogait_jax.sim import servo
from naogait_jax.sim.layout import SAGITTAL, _Layout, _layout, _observe, _step_terms

NATIVE_CHUNK_BYTES = 256 * 2**20  # host memory for one chunk of native rollout output
_PUSH_SPEC = mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_XFRC_APPLIED


class Disturbance(NamedTuple):
    """What randomised rollouts add to the closed loop, one row a rollout (robustness).

    models: N models (each `layout.perturbed_model` of the simulated one; same sizes), or None;
    push: (N, 4) a horizontal force on the torso's centre of mass: impulse (px, py) [N s], start
    [s], duration [s] (force = impulse / duration over [start, start + duration));
    noise: (3,) standard deviations of what the feedback reads: torso tilt [rad] (about x and
    y), gyro [rad/s] and joint encoders [rad]; seed: (N,) ints, each rollout's noise stream.
    """

    models: list | None
    push: np.ndarray
    noise: np.ndarray
    seed: np.ndarray

    def rows(self, a: int, b: int) -> Disturbance:
        models = None if self.models is None else self.models[a:b]
        return Disturbance(models, self.push[a:b], self.noise, self.seed[a:b])

    def noise_draws(self, n_ticks: int) -> np.ndarray:
        """(N, n_ticks, 17) what the feedback's readings are off by each tick: tilt about x and
        y [rad], gyro (3) [rad/s], joint encoders (12) [rad]; each rollout its own stream."""
        sd = np.repeat(np.asarray(self.noise, float), [2, 3, 12])
        rng = [np.random.default_rng(int(z)) for z in self.seed]
        return np.stack([r.standard_normal((n_ticks, 17)) for r in rng]) * sd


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
    plan: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
    disturbance: Disturbance | None = None,
) -> tuple[dict, dict]:
    """Roll out N gaits with mujoco.rollout from rest at qpos0 (N, nq).

    ctrl (N, K+1, 12) reference at the ticks; steady (N, 2) energy window [s]; balance: the
    feedback's gains (None: open loop); plan: the planned joint angles and velocities (each
    (N, K+1, 12)) the feedback tracks and the planned sole contacts (N, K+1, 2), 0 or 1;
    disturbance:
    per-rollout models, pushes and sensor noise (closed loop). Returns (observations
    (N, K, ...) at the end of every tick, accumulators (N, ...)).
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
            if balance is None and disturbance is None:  # open loop: one call for the walk
                state, sens = pool.rollout(m, datas, state0, cmd)
            else:
                ref = tuple(x[a:b] for x in plan)
                dist = None if disturbance is None else disturbance.rows(a, b)
                state, sens = _closed_loop(
                    pool, m, datas, state0, cmd, nsub, balance, lay, ref, dist
                )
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


def _closed_loop(pool, m, datas, state0, cmd, nsub: int, gains, lay: _Layout, plan, dist=None):
    """mujoco.rollout tick by tick: before each control tick the feedback reads the torso's
    attitude and rate and the joints' angles and velocities off the state (with the
    disturbance's sensor noise) and moves that tick's commands; the disturbance's pushes act
    on the torso. state0 (c, nstate), cmd (c, S, nu) the open-loop commands, plan (q, qd)
    each (c, K+1, 12) and the sole contacts (c, K+1, 2) at the ticks; gains None: no feedback
    (a disturbed open loop); returns (state (c, S, nstate), sens (c, S, ns))."""
    c, n_step, _ = cmd.shape
    act = nm.actuator_indices(m)
    q0 = 1 + lay.root + 3  # the quaternion in the state vector (after time)
    w0 = 1 + m.nq + lay.root_dof + 3  # the angular velocity
    qj, vj = 1 + lay.qpos_joints, 1 + m.nq + lay.dof_joints  # the joints' angles, velocities
    state = np.empty((c, n_step, state0.shape[1]))
    sens = np.empty((c, n_step, m.nsensordata))
    s, fb = state0, servo.feedback_init(np, (c,))
    models, spec, noise, push_force = m, mujoco.mjtState.mjSTATE_CTRL, None, None
    if dist is not None:
        models = m if dist.models is None else list(dist.models)
        spec = _PUSH_SPEC
        noise = dist.noise_draws(n_step // nsub).transpose(1, 0, 2)  # (ticks, c, 17)
        push_force = dist.push[:, :2] / np.maximum(dist.push[:, 3:4], 1e-9)  # (c, 2) [N]
        torso = 6 * mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "torso")
        t_sub = np.arange(nsub) * lay.dt
    for k in range(0, n_step, nsub):
        u = cmd[:, k : k + nsub].copy()
        q_plan, qd_plan, stance = (x[:, k // nsub] for x in plan)
        quat, angvel, q_meas = s[:, q0 : q0 + 4].copy(), s[:, w0 : w0 + 3], s[:, qj]
        if noise is not None:
            z = noise[k // nsub]
            quat[:, 1:3] += quat[:, :1] * z[:, :2] / 2  # a small rotation about x and y
            angvel, q_meas = angvel + z[:, 2:5], q_meas + z[:, 5:]
        if gains is not None:
            err = q_plan - q_meas, qd_plan - s[:, vj]
            ff = cmd[:, k, act] - q_plan  # this tick's fed-forward lag
            off, fb = servo.feedback_step(
                np, fb, quat, angvel, *err, ff, stance, gains, nsub * lay.dt
            )
            u[..., act] += off[:, None]
        if push_force is not None:
            xfrc = np.zeros((c, nsub, 6 * m.nbody))
            t = k * lay.dt + t_sub  # (nsub,)
            on = (t >= dist.push[:, 2:3]) & (t < dist.push[:, 2:3] + dist.push[:, 3:4])  # (c, nsub)
            xfrc[..., torso : torso + 2] = on[..., None] * push_force[:, None, :]
            u = np.concatenate([u, xfrc], axis=-1)
        state[:, k : k + nsub], sens[:, k : k + nsub] = pool.rollout(
            models, datas, s, u, control_spec=spec
        )
        s = state[:, k + nsub - 1]
    return state, sens
