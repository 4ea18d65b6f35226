"""NumPy float64 preview hip path ("Preview hip path" of docs/gait_model.md), for the reference.

Independent of `naogait_jax.gait.preview`: where the JAX module sums the closed-form responses
of the bounded pendulum to each ramp of the ZMP reference and adds two rest terms, this one
solves the boundary-value problem itself. On each piece [t_i, t_i+1] of a piecewise-linear
reference p the pendulum x'' = w^2 (x - p) has the solution x = p + A_i cosh(w s) + B_i sinh(w s),
s = t - t_i; the 2M unknowns (A_i, B_i) follow from one dense linear system: x and x'
continuous at the M - 1 inner knots and x' = 0 at both ends of the walk.
"""

from __future__ import annotations

import numpy as np

from naogait_jax.gait import robot

TIME_TOL = 1e-12  # [s] knots closer than this are merged


def lipm_rest_to_rest(knot_t: np.ndarray, knot_p: np.ndarray, omega: float, t: np.ndarray):
    """The pendulum path x'' = w^2 (x - p) at rest at knot_t[0] and knot_t[-1].

    knot_t (M+1,) increasing [s]; knot_p (M+1, d) the reference p at the knots [m] (linear in
    between); omega [1/s]; t (K,) [s] within the knots. Returns x, x', x'' (each (K, d)).
    """
    knot_t = np.asarray(knot_t, np.float64)
    knot_p = np.asarray(knot_p, np.float64).reshape(len(knot_t), -1)
    M = len(knot_t) - 1
    h = np.diff(knot_t)
    m = np.diff(knot_p, axis=0) / h[:, None]  # (M, d) slopes
    C, S = np.cosh(omega * h), np.sinh(omega * h)
    a = np.zeros((2 * M, 2 * M))
    rhs = np.zeros((2 * M, knot_p.shape[1]))
    # Unknowns: A_0, B_0, A_1, B_1, ...; row 0: x'(t_0) = m_0 + w B_0 = 0.
    a[0, 1] = omega
    rhs[0] = -m[0]
    for i in range(M - 1):
        r = 1 + 2 * i
        # value: p_i+1 + A_i C_i + B_i S_i = p_i+1 + A_i+1
        a[r, 2 * i], a[r, 2 * i + 1], a[r, 2 * i + 2] = C[i], S[i], -1.0
        # slope: m_i + w (A_i S_i + B_i C_i) = m_i+1 + w B_i+1
        a[r + 1, 2 * i], a[r + 1, 2 * i + 1], a[r + 1, 2 * i + 3] = (
            omega * S[i],
            omega * C[i],
            -omega,
        )
        rhs[r + 1] = m[i + 1] - m[i]
    a[-1, -2], a[-1, -1] = omega * S[-1], omega * C[-1]  # x'(t_M) = 0
    rhs[-1] = -m[-1]
    coef = np.linalg.solve(a, rhs)
    A, B = coef[0::2], coef[1::2]
    t = np.asarray(t, np.float64)
    i = np.clip(np.searchsorted(knot_t, t, side="right") - 1, 0, M - 1)
    s = (t - knot_t[i])[:, None]
    ch, sh = np.cosh(omega * s), np.sinh(omega * s)
    x = knot_p[i] + m[i] * s + A[i] * ch + B[i] * sh
    xd = m[i] + omega * (A[i] * sh + B[i] * ch)
    xdd = omega**2 * (A[i] * ch + B[i] * sh)
    return x, xd, xdd


def zmp_reference_knots(params: np.ndarray, tl, cfg) -> tuple[np.ndarray, np.ndarray]:
    """Knots (times (M+1,), points (M+1, 2)) of the doc's piecewise-linear ZMP reference.

    Standing between the ankles until half the start phase, then onto the first stance sole;
    in each single support from Y1/2 behind that sole's centre to Y1/2 ahead of it, Y/2 towards
    its side; in each double support across to the next stance sole; after the closing step
    back between the ankles in the first half of the stop phase, then still.
    """
    _, H, _, _, Y, Y1 = (float(v) for v in params)
    n = tl.n
    centre_x = float(robot.sole_center("left")[0])
    kt = [0.0, tl.Ts / 2.0]
    kp = [(0.0, 0.0), (0.0, 0.0)]
    for k in range(1, n + 2):
        stance = "left" if k % 2 == 1 else "right"
        # The stance foot's place: both feet start at 0; step k - 1 put this one at (k - 1) H.
        x_c = (k - 1) * H + centre_x
        y = robot.side_sign(stance) * Y / 2.0
        t0 = tl.t_step[k - 1]
        kt += [t0, t0 + tl.T1]
        kp += [(x_c - Y1 / 2.0, y), (x_c + Y1 / 2.0, y)]
    t_stop = tl.t_step[n] + tl.T1 + float(cfg.stop_duration) / 2.0
    kt += [t_stop, tl.t_end]
    kp += [(n * H, 0.0), (n * H, 0.0)]
    return np.asarray(kt), np.asarray(kp)


def lipm_omega(Z2: float, cfg) -> float:
    """sqrt(g / z_c), z_c = FOOT_HEIGHT + Z2 + COM_ABOVE_HIP [1/s]."""
    return float(np.sqrt(float(cfg.gravity) / (robot.FOOT_HEIGHT + Z2 + robot.COM_ABOVE_HIP)))


def merge_knots(ta, pa, tb, pb) -> tuple[np.ndarray, np.ndarray]:
    """The sum of two piecewise-linear functions (knots ta, pa and tb, pb, each held constant
    outside its knots) as one, on the union of the knots."""
    t = np.unique(np.concatenate([ta, tb]))
    t = t[np.concatenate([[True], np.diff(t) > TIME_TOL])]
    interp = lambda tk, pk: np.stack([np.interp(t, tk, pk[:, j]) for j in range(pk.shape[1])], -1)
    return t, interp(ta, pa) + interp(tb, pb)


def preview_hip_xy(t: np.ndarray, params: np.ndarray, tl, cfg, correction=None):
    """Hip (x, y) position, velocity and acceleration (each (K, 2)) of the preview path.

    correction: None, or knots (times, (K', 2) points) of a reference added to the ZMP
    reference's (the multibody correction, `reference.gait.plan_one`).
    """
    kt, kp = zmp_reference_knots(params, tl, cfg)
    if correction is not None:
        kt, kp = merge_knots(kt, kp, *correction)
    return lipm_rest_to_rest(kt, kp, lipm_omega(float(params[3]), cfg), t)


def zmp_reference(t: np.ndarray, params: np.ndarray, tl, cfg) -> np.ndarray:
    """(K, 2) the ZMP reference at t (its knots interpolated)."""
    kt, kp = zmp_reference_knots(params, tl, cfg)
    return np.stack([np.interp(t, kt, kp[:, j]) for j in range(2)], -1)
