"""Gait timing and the ankle and hip paths of a whole walk (seed sections 2.3, 2.4, 4).

`timeline(params, config)` turns one gait's parameters into knot arrays; `hip_position`,
`ankle_positions`, `load_share` and `contacts` evaluate the walk at one time t [s]. Everything
is for one gait and one time sample (vmap over either); docs/gait_model.md defines the paths.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from naogait_jax.gait import robot
from naogait_jax.gait.params import GaitConfig, GaitParams
from naogait_jax.gait.polynomials import (
    catmull_rom_velocities,
    divided_difference_accelerations,
    piece_index,
    piecewise_quintic,
    smoothstep5,
    swing_height,
    swing_progress,
)
from naogait_jax.gait.preview import (
    LipmPath,
    lipm_omega,
    lipm_path,
    lipm_position,
    zmp_reference_knots,
)

Array = jnp.ndarray
T_MIN = 0.05  # [s] the timeline needs T > 0; out-of-bounds T is flagged, not failed


class Timeline(NamedTuple):
    """Knots of one gait's whole walk (all arrays; shapes fixed by the config)."""

    T: Array  # () step period used [s]
    T1: Array  # () single support [s]
    step_start: Array  # (n+1,) t_k [s], k = 1..n+1 (the last is the closing step)
    t_end: Array  # () end of the walk [s]
    swing_x0: Array  # (n+1,) swing foot start x [m]
    swing_x1: Array  # (n+1,) swing foot end x [m]
    Z1: Array  # () step height [m]
    hip_x: tuple[Array, ...]  # knots (t, p, v, a) of the forward hip path
    hip_y: tuple[Array, ...]  # knots (t, p, v, a) of the lateral hip path
    hip_z: tuple[Array, ...]  # knots (t, p, v, a) of the hip height
    share_t0: Array  # (n+2,) starts of the load-share transitions [s]
    share_t1: Array  # (n+2,) their ends [s]
    hip_lipm: LipmPath | None = None  # hip_path "preview": the (x, y) path; hip_x, hip_y unused
    hip_correction: LipmPath | None = None  # "preview": its multibody correction


def walk_end_time(T: float, config: GaitConfig) -> float:
    """End of the walk [s] of step period ``T`` [s], on the host (``timeline``'s ``t_end``)."""
    T = max(float(T), T_MIN)
    n, beta = config.n_steps, config.beta
    return config.start_duration + n * T + (1.0 - beta) * T + config.stop_duration


def rate_grid_length(T: float, config: GaitConfig, rate_hz: float = robot.CONTROL_RATE_HZ) -> int:
    """Samples of a walk of step period ``T`` [s] on a ``rate_hz`` grid, both ends included."""
    return int(np.floor(walk_end_time(T, config) * rate_hz + 1e-9)) + 1


def swing_is_right(config: GaitConfig) -> np.ndarray:
    """(n+1,) static: True where step k (k = 1..n+1) swings the right foot (odd k)."""
    k = np.arange(1, config.n_steps + 2)
    return k % 2 == 1


def _share_deltas(config: GaitConfig) -> np.ndarray:
    # The left-foot load share starts at 0.5, goes to 1 in the start phase (left stance first),
    # swaps 1 <-> 0 in each double support, and returns to 0.5 in the stop phase.
    n = config.n_steps
    lam = swing_is_right(config).astype(
        float
    )  # step k: the left carries all while the right swings
    deltas = [lam[0] - 0.5]
    deltas += [lam[k + 1] - lam[k] for k in range(n)]
    deltas += [0.5 - lam[n]]
    return np.asarray(deltas)


def timeline(params: GaitParams, config: GaitConfig) -> Timeline:
    """Knots of the walk of one gait; params fields are scalars (SI)."""
    dtype = jnp.result_type(jnp.asarray(params.T), float)
    f = lambda v: jnp.asarray(v, dtype)
    T = jnp.maximum(f(params.T), T_MIN)
    H, Z1, Z2, Y, Y1 = (f(v) for v in params[1:])
    n = config.n_steps
    beta = config.beta
    T1 = (1.0 - beta) * T
    Ts, Tstop = config.start_duration, config.stop_duration
    k = jnp.arange(n + 1, dtype=dtype)
    t_k = Ts + k * T
    t_end = Ts + n * T + T1 + Tstop

    # Swing footholds: step 1 0 -> H, step k (k = 2..n) (k-2)H -> kH, closing (n-1)H -> nH.
    kk = np.arange(1, n + 2)
    x0 = jnp.asarray(np.maximum(kk - 2, 0), dtype) * H
    x1 = jnp.asarray(np.minimum(kk, n), dtype) * H
    x0 = x0.at[n].set((n - 1) * H)

    v = H / T
    x_line = lambda t: config.hip_x_offset + v * (t - t_k[0] - 0.5 * T1)
    zero = jnp.zeros((), dtype)
    # Forward: at rest over the ankles, then one rest-to-speed quintic ending on the steady line
    # at the start of step 2. It starts late enough to cover its distance d at an average speed
    # of v/2 (a monotone S-curve); the closing step's single support brings the hip back to rest.
    d = x_line(t_k[1])
    t_go = jnp.clip(t_k[1] - 2.0 * d / jnp.maximum(v, 1e-6), 0.1 * Ts, t_k[1] - 0.1 * T)
    x_rest = n * H + config.hip_x_offset
    hx_t = jnp.stack([zero, t_go, t_k[1], t_k[n], t_k[n] + T1, t_end])
    hx_p = jnp.stack([zero, zero, d, x_line(t_k[n]), x_rest, x_rest])
    hx_v = jnp.stack([zero, zero, v, v, zero, zero])
    hx_a = jnp.zeros(6, dtype)

    # Lateral: sigma_k y_b at each single-support start and end, sigma_k Y/2 at its middle
    # (sigma_k = +1 when the left foot is the stance foot).
    sigma = jnp.asarray(np.where(swing_is_right(config), 1.0, -1.0), dtype)
    y_b, y_m = 0.5 * (Y + Y1), 0.5 * Y
    ss_t = jnp.stack([t_k, t_k + 0.5 * T1, t_k + T1], axis=1).reshape(-1)
    ss_p = jnp.stack([sigma * y_b, sigma * y_m, sigma * y_b], axis=1).reshape(-1)
    # After the closing step the hip returns to the centre line within one step period.
    t_centre = t_k[n] + T
    hy_t = jnp.concatenate([zero[None], ss_t, t_centre[None], t_end[None]])
    hy_p = jnp.concatenate([zero[None], ss_p, zero[None], zero[None]])
    hy_v = catmull_rom_velocities(hy_t, hy_p)
    hy_a = divided_difference_accelerations(hy_t, hy_p)

    hz_t = jnp.stack([zero, t_k[0], t_end])
    hz_p = jnp.stack([f(config.stand_height), Z2, Z2])
    hz_v = jnp.zeros(3, dtype)
    hz_a = jnp.zeros(3, dtype)

    share_t0 = jnp.concatenate([zero[None], t_k[:n] + T1, (t_k[n] + T1)[None]])
    share_t1 = jnp.concatenate([f(Ts)[None], t_k[1:], t_end[None]])
    hip_lipm = None
    if config.hip_path == "preview":
        knots = zmp_reference_knots(t_k, T1, t_end, x1, Y, Y1, config)
        hip_lipm = lipm_path(*knots, lipm_omega(Z2, config.gravity))
    return Timeline(
        T=T,
        T1=T1,
        step_start=t_k,
        t_end=t_end,
        swing_x0=x0,
        swing_x1=x1,
        Z1=Z1,
        hip_x=(hx_t, hx_p, hx_v, hx_a),
        hip_y=(hy_t, hy_p, hy_v, hy_a),
        hip_z=(hz_t, hz_p, hz_v, hz_a),
        share_t0=share_t0,
        share_t1=share_t1,
        hip_lipm=hip_lipm,
    )


def hip_position(tl: Timeline, t: Array, config: GaitConfig | None = None) -> Array:
    """(3,) world position of the hip midpoint at time t [m] (config: needed with a preview
    path's correction, whose knots are on the sample grid)."""
    z = piecewise_quintic(t, *tl.hip_z) + robot.FOOT_HEIGHT
    if tl.hip_lipm is not None:
        xy = lipm_position(tl.hip_lipm, t)
        if tl.hip_correction is not None:
            if config is None:
                raise ValueError("hip_position: a corrected preview path needs its GaitConfig")
            # Its interval from the sample grid's arithmetic, not a search of its K/2 knots
            # (a compare per knot and sample would cost more than the rest of the hip path).
            table = jnp.asarray(_knot_of_sample(config))
            i = table[sample_index(tl, t, config)]
            xy = xy + lipm_position(tl.hip_correction, t, i)
        return jnp.stack([xy[0], xy[1], z])
    x = piecewise_quintic(t, *tl.hip_x)
    y = piecewise_quintic(t, *tl.hip_y)
    return jnp.stack([x, y, z])


def ankle_positions(tl: Timeline, t: Array, config: GaitConfig) -> Array:
    """(2, 3) world positions of the left and right ankle centres at time t [m].

    A foot is at the sum of its finished steps' lengths plus the share its latest started
    step has covered (its height comes from that step alone), so one swing is evaluated per
    foot, not one per step of the walk.
    """
    dx = tl.swing_x1 - tl.swing_x0  # (n+1,) each step's length
    inv_T1 = 1.0 / tl.T1
    right = swing_is_right(config)
    w = 0.5 * config.foot_separation
    fh = robot.FOOT_HEIGHT
    rows = []
    for steps, y in ((np.flatnonzero(~right), w), (np.flatnonzero(right), -w)):  # left, right
        # The foot's latest started step j (its first, before the foot starts) and the length
        # of its steps before j: both are constant between step starts, so the time
        # derivatives pass through the swing alone.
        t_steps, dx_steps = tl.step_start[steps], dx[steps]
        before = jnp.concatenate([jnp.zeros_like(dx_steps[:1]), jnp.cumsum(dx_steps)[:-1]])
        j = piece_index(t_steps, t)
        s = (t - t_steps[j]) * inv_T1
        x = before[j] + dx_steps[j] * swing_progress(s, config.swing)
        rows.append(jnp.stack([x, y + 0.0 * x, fh + swing_height(s, tl.Z1)]))
    return jnp.stack(rows)


def contacts(tl: Timeline, t: Array, config: GaitConfig) -> Array:
    """(2,) bool: left, right foot on the ground (not inside its open swing interval)."""
    swinging = (t > tl.step_start) & (t < tl.step_start + tl.T1)  # (n+1,)
    right = swing_is_right(config)
    return jnp.stack([~jnp.any(swinging & ~right), ~jnp.any(swinging & right)])


def load_share(tl: Timeline, t: Array, config: GaitConfig) -> Array:
    """() share of the ground wrench carried by the left foot, in [0, 1]."""
    deltas = jnp.asarray(_share_deltas(config), tl.T.dtype)
    inv_len = 1.0 / (tl.share_t1 - tl.share_t0)  # per gait, not per sample under a vmap over t
    return 0.5 + jnp.sum(deltas * smoothstep5((t - tl.share_t0) * inv_len))


def sample_times(tl: Timeline, config: GaitConfig) -> Array:
    """(K,) sample times of the whole walk [s] (grid of docs/gait_model.md)."""
    dtype = tl.T.dtype
    u_start = jnp.arange(config.start_samples, dtype=dtype) / config.start_samples
    start = u_start * config.start_duration
    u_step = jnp.arange(config.samples_per_step, dtype=dtype) / config.samples_per_step
    steps = (tl.step_start[: config.n_steps, None] + u_step[None, :] * tl.T).reshape(-1)
    u_stop = jnp.arange(config.stop_samples + 1, dtype=dtype) / config.stop_samples
    stop = tl.step_start[config.n_steps] + u_stop * (tl.t_end - tl.step_start[config.n_steps])
    return jnp.concatenate([start, steps, stop])


def sample_time(tl: Timeline, k: Array, config: GaitConfig) -> Array:
    """Time [s] of sample k (int, 0 <= k < K) of the walk's grid: `sample_times(tl)[k]`, by the
    same arithmetic, without building the grid (for a loop over the samples)."""
    dtype = tl.T.dtype
    S0, sps, n = config.start_samples, config.samples_per_step, config.n_steps
    k = jnp.asarray(k, jnp.int32)
    f = lambda i: i.astype(dtype)
    t_start = f(k) / S0 * config.start_duration
    j = jnp.clip((k - S0) // sps, 0, n - 1)
    t_step = (config.start_duration + f(j) * tl.T) + f(k - S0 - j * sps) / sps * tl.T
    t_n = tl.step_start[n]
    t_stop = t_n + f(k - S0 - n * sps) / config.stop_samples * (tl.t_end - t_n)
    return jnp.where(k < S0, t_start, jnp.where(k < S0 + n * sps, t_step, t_stop))


def sample_index(tl: Timeline, t: Array, config: GaitConfig) -> Array:
    """int32 index k of the last sample at or before time t [s] on the walk's grid (0 before
    it; K after its end), by `sample_time`'s arithmetic inverted. A time on a sample may come
    out one below it by rounding: the interval before, whose formula meets the next one there."""
    dtype = tl.T.dtype
    S0, sps, n = config.start_samples, config.samples_per_step, config.n_steps
    t = jnp.asarray(t, dtype)
    t_n = tl.step_start[n]
    f = jnp.where(
        t < config.start_duration,
        t * (S0 / config.start_duration),
        jnp.where(
            t < t_n,
            S0 + (t - config.start_duration) / tl.T * sps,
            S0 + n * sps + (t - t_n) / (tl.t_end - t_n) * config.stop_samples,
        ),
    )
    k = jnp.clip(jnp.floor(f), 0, config.n_samples - 1).astype(jnp.int32)
    return jnp.where(t > tl.t_end, config.n_samples, k)


CORRECTION_STRIDE = 2  # samples from one knot of a preview path's correction to the next


def correction_knots(config: GaitConfig) -> np.ndarray:
    """Indices of the samples a preview path's multibody correction is taken at: every
    CORRECTION_STRIDE-th and the last (the correction rests there). A pass then costs the plan
    of these samples only, for a ZMP error 0.6-1.0 mm larger than with every sample (a
    0.25 m/s gait, one or two passes; docs/gait_model.md)."""
    k = config.n_samples
    return np.unique(np.r_[0:k:CORRECTION_STRIDE, k - 1])


def _knot_of_sample(config: GaitConfig) -> np.ndarray:
    """(K+1,) int32 static: the correction interval that starts at or before each sample, and
    for `sample_index` K its hold."""
    knots = correction_knots(config)
    k = np.searchsorted(knots, np.arange(config.n_samples), side="right") - 1
    return np.append(k, len(knots)).astype(np.int32)


def _steady_samples(config: GaitConfig) -> tuple[int, int]:
    """The steady samples (steps 2..n) as a range [first, end) of sample indices."""
    first = config.start_samples + config.samples_per_step
    return first, config.start_samples + config.n_steps * config.samples_per_step


def is_steady(k: Array, config: GaitConfig) -> Array:
    """bool: sample k (int) lies in the steady steps (`steady_mask(config)[k]`)."""
    first, end = _steady_samples(config)
    k = jnp.asarray(k)
    return (k >= first) & (k < end)


def steady_mask(config: GaitConfig) -> np.ndarray:
    """(K,) static bool mask of the steady samples (steps 2..n)."""
    m = np.zeros(config.n_samples, bool)
    first, end = _steady_samples(config)
    m[first:end] = True
    return m
