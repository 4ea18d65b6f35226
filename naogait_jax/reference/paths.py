"""NumPy float64 timeline and polynomial paths of one walk, for `naogait_jax.reference.gait`.

Implements the "Timeline", "Polynomial pieces" and load-share paragraphs of
`docs/gait_model.md` independently of the JAX modules. Every path function takes a time vector
t (K,) [s] and returns the position together with its exact first and second time derivatives
(the polynomials are differentiated analytically), so that the reference can build jets without
differentiating across the C2 knots.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from naogait_jax.gait import robot

# Touchdown/lift-off samples fall exactly on phase boundaries; floating-point sample times may
# miss them by an ulp, so the open swing interval is shrunk by this much [s].
TIME_TOL = 1e-9

# The doc's defaults of a hip path family, for config fields left None (its "Preview hip path").
FAMILY_BETA = {"seed": 0.2, "preview": 0.1}
FAMILY_SWING = {"seed": "seed", "preview": "cruise"}
CRUISE_BLEND = 0.2  # the doc's fraction of the swing the "cruise" profile takes to reach speed


def double_support(cfg) -> float:
    """beta of a config: its double_support_fraction, or its hip path family's if None."""
    v = getattr(cfg, "double_support_fraction", None)
    return FAMILY_BETA[str(getattr(cfg, "hip_path", "seed"))] if v is None else float(v)


def swing_profile(cfg) -> str:
    """The horizontal swing profile of a config: its swing_profile, or its family's if None."""
    v = getattr(cfg, "swing_profile", None)
    return FAMILY_SWING[str(getattr(cfg, "hip_path", "seed"))] if v is None else str(v)


def rest_quintic(s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """h(s) = 10 s^3 - 15 s^4 + 6 s^5 and its first two s-derivatives, s clipped to [0, 1]."""
    s = np.clip(s, 0.0, 1.0)
    h = s**3 * (10.0 - 15.0 * s + 6.0 * s**2)
    dh = 30.0 * s**2 * (1.0 - s) ** 2
    ddh = 60.0 * s * (1.0 - s) * (1.0 - 2.0 * s)
    return h, dh, ddh


def quintic_hermite(
    t: np.ndarray,
    t0: float,
    t1: float,
    start: tuple[float, float, float],
    end: tuple[float, float, float],
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The quintic on [t0, t1] from (p0, v0, a0) to (p1, v1, a1): (p, pdot, pddot) at t (K,).

    Solved as a 6x6 linear system in the monomial basis of s = (t - t0) / D (rather than quoting
    Hermite basis functions), then differentiated analytically.
    """
    d = t1 - t0
    p0, v0, a0 = start
    p1, v1, a1 = end
    # Rows: value, d/ds, d2/ds2 of sum c_k s^k at s = 0 and s = 1.
    m = np.zeros((6, 6))
    k = np.arange(6)
    m[0, 0] = 1.0
    m[1, 1] = 1.0
    m[2, 2] = 2.0
    m[3] = 1.0
    m[4] = k
    m[5] = k * (k - 1)
    rhs = np.array([p0, v0 * d, a0 * d * d, p1, v1 * d, a1 * d * d])
    c = np.linalg.solve(m, rhs)
    s = (np.asarray(t, dtype=np.float64) - t0) / d
    p = np.polynomial.polynomial.polyval(s, c)
    dp = np.polynomial.polynomial.polyval(s, np.polynomial.polynomial.polyder(c, 1)) / d
    ddp = np.polynomial.polynomial.polyval(s, np.polynomial.polynomial.polyder(c, 2)) / d**2
    return p, dp, ddp


def piecewise_hermite(
    t: np.ndarray,
    knot_t: np.ndarray,
    knot_p: np.ndarray,
    knot_v: np.ndarray,
    knot_a: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Piecewise quintic through knots (time, position, velocity, acceleration; zero if None).

    t (K,) [s] inside [knot_t[0], knot_t[-1]]; returns (p, pdot, pddot), each (K,).
    """
    t = np.asarray(t, dtype=np.float64)
    knot_a = np.zeros_like(knot_p) if knot_a is None else knot_a
    seg = np.clip(np.searchsorted(knot_t, t, side="right") - 1, 0, len(knot_t) - 2)
    p, v, a = np.zeros_like(t), np.zeros_like(t), np.zeros_like(t)
    for i in range(len(knot_t) - 1):  # a loop over knots, not samples
        sel = seg == i
        if not np.any(sel):
            continue
        pi, vi, ai = quintic_hermite(
            t[sel],
            knot_t[i],
            knot_t[i + 1],
            (knot_p[i], knot_v[i], knot_a[i]),
            (knot_p[i + 1], knot_v[i + 1], knot_a[i + 1]),
        )
        p[sel], v[sel], a[sel] = pi, vi, ai
    return p, v, a


@dataclass(frozen=True)
class Timeline:
    """Phase times and the sample grid of one walk (all times in s)."""

    T: float  # step period (clamped >= 0.05 s)
    T1: float  # single support
    T2: float  # double support
    Ts: float  # start phase duration
    n: int  # walking steps
    t_step: np.ndarray  # (n+1,) start times t_k of steps k = 1 .. n+1
    t_end: float
    t: np.ndarray  # (K,) sample times
    dt: np.ndarray  # (K,) left-rectangle weights (sum = t_end)
    steady: np.ndarray  # (K,) bool, samples of steps 2 .. n

    def swing_side(self, k: int) -> str:
        """The foot swung in step k (1-based): the right foot for odd k (the seed starts right)."""
        return "right" if k % 2 == 1 else "left"

    def stance_load(self, k: int) -> float:
        """Left-foot load share in the single support of step k: 1 if left is stance."""
        return 1.0 if k % 2 == 1 else 0.0


def make_timeline(T: float, cfg) -> Timeline:
    """Sample grid of the doc: start, n steps of N samples, stop phase with its end included."""
    beta = double_support(cfg)
    n, N = int(cfg.n_steps), int(cfg.samples_per_step)
    Ts = float(cfg.start_duration)
    T1, T2 = (1.0 - beta) * T, beta * T
    t_step = Ts + np.arange(n + 1) * T
    t_end = Ts + n * T + T1 + float(cfg.stop_duration)
    ns, nstop = int(cfg.start_samples), int(cfg.stop_samples)
    t_start = Ts * np.arange(ns) / ns
    t_walk = (t_step[:n, None] + T * np.arange(N)[None, :] / N).ravel()
    t_stop = np.linspace(t_step[n], t_end, nstop + 1)
    t = np.concatenate([t_start, t_walk, t_stop])
    dt_stop = np.full(nstop + 1, (t_end - t_step[n]) / nstop)
    dt_stop[-1] = 0.0  # the end sample closes the last interval and carries no weight
    dt = np.concatenate([np.full(ns, Ts / ns), np.full(n * N, T / N), dt_stop])
    steady = np.zeros(t.shape, dtype=bool)
    steady[ns + N : ns + n * N] = True
    return Timeline(T, T1, T2, Ts, n, t_step, t_end, t, dt, steady)


def hip_path(t: np.ndarray, params: np.ndarray, tl: Timeline, cfg) -> tuple[np.ndarray, ...]:
    """Hip-midpoint position, velocity, acceleration in the world, each (K, 3)."""
    _, H, _, Z2, Y, Y1 = (float(x) for x in params)
    T, T1, n, t1, tn1, te = tl.T, tl.T1, tl.n, tl.t_step[0], tl.t_step[-1], tl.t_end
    v = H / T
    x0 = float(cfg.hip_x_offset)

    def x_line(tt: float) -> float:
        return x0 + v * (tt - t1 - T1 / 2.0)

    # Forward: rest over the ankles, then a rest-to-speed quintic reaching the steady line at the
    # start of step 2, starting when an average speed of v/2 covers the distance; the closing
    # step's single support brings the hip to rest.
    t2 = tl.t_step[1]
    d = x_line(t2)
    t_go = float(np.clip(t2 - 2.0 * d / max(v, 1e-6), 0.1 * tl.Ts, t2 - 0.1 * T))
    x_end = n * H + x0
    xs = piecewise_hermite(
        t,
        np.array([0.0, t_go, t2, tn1, tn1 + T1, te]),
        np.array([0.0, 0.0, d, x_line(tn1), x_end, x_end]),
        np.array([0.0, 0.0, v, v, 0.0, 0.0]),
    )
    zs = piecewise_hermite(
        t,
        np.array([0.0, t1, te]),
        np.array([float(cfg.stand_height), Z2, Z2]) + robot.FOOT_HEIGHT,
        np.zeros(3),
    )
    # (Y + Y1)/2 towards the stance foot at lift-off and touchdown, Y/2 at mid single support.
    yb_, ym_ = (Y + Y1) / 2.0, Y / 2.0
    kt, ky = [0.0], [0.0]
    for k in range(1, n + 2):
        sign = 1.0 if k % 2 == 1 else -1.0  # +1 when the left foot is the stance foot
        tk = tl.t_step[k - 1]
        kt += [tk, tk + T1 / 2.0, tk + T1]
        ky += [sign * yb_, sign * ym_, sign * yb_]
    kt += [tn1 + T, te]  # back on the centre line one step period after the closing step
    ky += [0.0, 0.0]
    kt, ky = np.array(kt), np.array(ky)
    kv = np.zeros_like(ky)
    kv[1:-1] = (ky[2:] - ky[:-2]) / (kt[2:] - kt[:-2])  # Catmull-Rom slopes, ends at rest
    ka = np.zeros_like(ky)  # second divided differences, ends at rest
    ka[1:-1] = (
        2.0
        * ((ky[2:] - ky[1:-1]) / (kt[2:] - kt[1:-1]) - (ky[1:-1] - ky[:-2]) / (kt[1:-1] - kt[:-2]))
        / (kt[2:] - kt[:-2])
    )
    yy = piecewise_hermite(t, kt, ky, kv, ka)
    return tuple(np.stack([xs[i], yy[i], zs[i]], -1) for i in range(3))


def swing_sigma(s: np.ndarray, profile: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Horizontal swing fraction sigma(s) and its s-derivatives, s in [0, 1]."""
    s = np.clip(s, 0.0, 1.0)
    if profile == "smooth":
        return rest_quintic(s)
    if profile == "cruise":
        # Three pieces: the speed rises as a quintic over [0, b], holds its peak 1 / (1 - b),
        # and falls back symmetrically (sigma(1 - s) = 1 - sigma(s)).
        b = CRUISE_BLEND
        peak = 1.0 / (1.0 - b)
        late = s > 0.5
        m = np.minimum(s, 1.0 - s)  # distance to the nearer end of the swing
        u = np.clip(m / b, 0.0, 1.0)
        h, dh, _ = rest_quintic(u)
        ramp = peak * b * u**4 * (2.5 - 3.0 * u + u**2)  # the area under peak * h over [0, u b]
        near = np.where(m < b, ramp, peak * (m - b / 2))
        sig = np.where(late, 1.0 - near, near)
        return sig, peak * h, np.where(late, -1.0, 1.0) * peak * dh / b
    if profile != "seed":
        raise ValueError(f"swing_profile must be 'seed', 'smooth' or 'cruise', got {profile!r}")
    first = s < 0.5
    u = np.where(first, 2.0 * s, 2.0 * s - 1.0)
    h, dh, ddh = rest_quintic(u)
    return np.where(first, 0.5 * h, 0.5 + 0.5 * h), dh, 2.0 * ddh


def swing_height(s: np.ndarray, Z1: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """z(s) = 64 Z1 s^3 (1 - s)^3 and its s-derivatives (zero outside [0, 1])."""
    s = np.clip(s, 0.0, 1.0)
    z = 64.0 * Z1 * s**3 * (1.0 - s) ** 3
    dz = 64.0 * Z1 * 3.0 * s**2 * (1.0 - s) ** 2 * (1.0 - 2.0 * s)
    ddz = 64.0 * Z1 * 6.0 * s * (1.0 - s) * (1.0 - 5.0 * s + 5.0 * s**2)
    return z, dz, ddz


def swing_x_targets(k: int, n: int, H: float) -> tuple[float, float]:
    """Swing-foot x before and after step k (1-based)."""
    if k == 1:
        return 0.0, H
    if k <= n:
        return (k - 2) * H, k * H
    return (n - 1) * H, n * H  # closing step: feet side by side


def foot_path(
    t: np.ndarray, side: str, params: np.ndarray, tl: Timeline, cfg
) -> tuple[np.ndarray, ...]:
    """Ankle-centre position, velocity, acceleration of one foot in the world, each (K, 3)."""
    H, Z1 = float(params[1]), float(params[2])
    T1 = tl.T1
    y = robot.side_sign(side) * float(cfg.foot_separation) / 2.0
    p = np.zeros(t.shape + (3,))
    v = np.zeros_like(p)
    a = np.zeros_like(p)
    p[:, 1] = y
    p[:, 2] = robot.FOOT_HEIGHT
    for k in range(1, tl.n + 2):  # steps in time order: later swings overwrite x
        if tl.swing_side(k) != side:
            continue
        tk = tl.t_step[k - 1]
        x0, x1 = swing_x_targets(k, tl.n, H)
        s = (t - tk) / T1
        sig, dsig, ddsig = swing_sigma(s, swing_profile(cfg))
        started = t >= tk
        p[:, 0] = np.where(started, x0 + (x1 - x0) * sig, p[:, 0])
        inside = (s > 0.0) & (s < 1.0)
        v[:, 0] += np.where(inside, (x1 - x0) * dsig / T1, 0.0)
        a[:, 0] += np.where(inside, (x1 - x0) * ddsig / T1**2, 0.0)
        z, dz, ddz = swing_height(s, Z1)
        p[:, 2] += z
        v[:, 2] += np.where(inside, dz / T1, 0.0)
        a[:, 2] += np.where(inside, ddz / T1**2, 0.0)
    return p, v, a


def contact(t: np.ndarray, tl: Timeline) -> np.ndarray:
    """(K, 2) bool: (left, right) in contact, i.e. not inside its open swing interval."""
    c = np.ones(t.shape + (2,), dtype=bool)
    for k in range(1, tl.n + 2):
        tk = tl.t_step[k - 1]
        swinging = (t > tk + TIME_TOL) & (t < tk + tl.T1 - TIME_TOL)
        col = 0 if tl.swing_side(k) == "left" else 1
        c[:, col] &= ~swinging
    return c


def load_share(t: np.ndarray, tl: Timeline) -> np.ndarray:
    """(K,) left-foot load share lambda in [0, 1] (the doc's piecewise h(s) transfers)."""
    n, T1, T = tl.n, tl.T1, tl.T
    lam = 0.5 + 0.5 * rest_quintic(t / tl.Ts)[0]  # start phase: 0.5 -> 1
    for k in range(1, n + 2):
        tk = tl.t_step[k - 1]
        old = tl.stance_load(k)
        lam = np.where(t >= tk, old, lam)  # single support of step k
        if k <= n:
            new = tl.stance_load(k + 1)
            s = (t - tk - T1) / (T - T1)
        else:
            new = 0.5  # stop phase: back to an even share
            s = (t - tk - T1) / (tl.t_end - tk - T1)
        lam = np.where(t >= tk + T1, old + (new - old) * rest_quintic(s)[0], lam)
    return lam
