"""Polynomial pieces, their boundary conditions, and continuity of a whole walk."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from naogait_jax.gait import polynomials as P
from naogait_jax.gait import trajectory as TR
from naogait_jax.gait.params import SEED_TABLE5, GaitConfig, GaitParams

BC_TOL = 1e-9  # float64 boundary conditions
SMALL = GaitConfig(n_steps=3, samples_per_step=16, start_samples=16, stop_samples=16)


def _derivs(f, t):
    """f, f', f'' at t by forward-mode autodiff."""
    one = jnp.ones_like(t)
    first = lambda s: jax.jvp(f, (s,), (one,))
    (y, dy), (_, ddy) = jax.jvp(first, (t,), (one,))
    return np.asarray(y), np.asarray(dy), np.asarray(ddy)


finite = st.floats(-2.0, 2.0)


@settings(max_examples=40, deadline=None)
@given(finite, finite, finite, finite, finite, finite, st.floats(0.1, 3.0))
def test_quintic_hermite_boundary_conditions(p0, v0, a0, p1, v1, a1, D):
    with jax.enable_x64(True):
        f = lambda t: P.quintic_hermite(t, 0.0, D, p0, v0, a0, p1, v1, a1)
        for t, want in [(0.0, (p0, v0, a0)), (D, (p1, v1, a1))]:
            np.testing.assert_allclose(_derivs(f, jnp.asarray(t)), want, atol=1e-8)


def test_general_bvp_solver_agrees_with_closed_forms():
    with jax.enable_x64(True):
        # A quintic with six end conditions equals the Hermite form.
        D = 0.7
        vals = jnp.asarray([0.1, -0.3, 2.0, 0.5, 0.2, -1.0])
        c = P.solve_poly_bvp(jnp.asarray([0.0, 0.0, 0.0, D, D, D]), (0, 1, 2, 0, 1, 2), vals)
        ts = jnp.linspace(0.0, D, 7)
        herm = P.quintic_hermite(ts, 0.0, D, *vals)
        np.testing.assert_allclose(P.poly_eval(c, ts), herm, atol=1e-12)
        # The swing's seven conditions give the sixth-order 64 Z1 s^3 (1 - s)^3.
        Z1, T1 = 0.02, 0.56
        times = jnp.asarray([0.0, 0.0, 0.0, T1, T1, T1, T1 / 2])
        c6 = P.solve_poly_bvp(times, (0, 1, 2, 0, 1, 2, 0), jnp.asarray([0, 0, 0, 0, 0, 0, Z1]))
        ts = jnp.linspace(0.0, T1, 11)
        np.testing.assert_allclose(P.poly_eval(c6, ts), P.swing_height(ts / T1, Z1), atol=1e-12)
        # Differentiable: d/dZ1 of the mid-swing height is 1.
        g = jax.grad(
            lambda z: P.poly_eval(
                P.solve_poly_bvp(times, (0, 1, 2, 0, 1, 2, 0), jnp.zeros(7).at[6].set(z)), T1 / 2
            )
        )(Z1)
        assert float(g) == pytest.approx(1.0)


@pytest.mark.parametrize("profile", ["seed", "smooth", "cruise"])
def test_swing_profiles(profile):
    with jax.enable_x64(True):
        sig = lambda s: P.swing_progress(s, profile)
        for s, value in [(0.0, 0.0), (1.0, 1.0), (0.5, 0.5)]:
            y, dy, ddy = _derivs(sig, jnp.asarray(s))
            assert y == pytest.approx(value, abs=BC_TOL)
            if s != 0.5 or profile == "seed":  # the seed's halves stop at mid-swing
                assert dy == pytest.approx(0.0, abs=BC_TOL)
                assert ddy == pytest.approx(0.0, abs=BC_TOL)
        if profile == "cruise":  # constant speed 1 / (1 - b) between its ramps, at rest outside
            b = P.CRUISE_BLEND
            for s in np.linspace(b, 1.0 - b, 7):
                y, dy, ddy = _derivs(sig, jnp.asarray(s))
                assert dy == pytest.approx(1.0 / (1.0 - b), abs=BC_TOL)
                assert y == pytest.approx((s - b / 2) / (1.0 - b), abs=BC_TOL)
            assert _derivs(sig, jnp.asarray(b / 2))[1] == pytest.approx(0.5 / (1.0 - b))
        z, dz, ddz = _derivs(lambda s: P.swing_height(s, 0.02), jnp.asarray(0.5))
        assert z == pytest.approx(0.02) and dz == pytest.approx(0.0, abs=BC_TOL)


def _walk_signals(params, config):
    tl = TR.timeline(params, config)

    def f(t):
        return jnp.concatenate(
            [TR.hip_position(tl, t), TR.ankle_positions(tl, t, config).reshape(-1)]
        )

    return tl, f


@pytest.mark.slow
@pytest.mark.parametrize("profile", ["seed", "smooth", "cruise"])
def test_whole_walk_is_continuous_at_every_phase_boundary(profile):
    """Position, velocity and acceleration of hip and ankles match on both sides of each knot."""
    with jax.enable_x64(True):
        cfg = SMALL.replace(swing_profile=profile)
        params = GaitParams(*(jnp.asarray(float(v)) for v in SEED_TABLE5._replace(Z1=0.02)))
        tl, f = _walk_signals(params, cfg)
        knots = np.concatenate(
            [
                np.asarray(tl.step_start),
                np.asarray(tl.step_start + tl.T1),
                np.asarray(tl.hip_y[0]),
                [float(tl.t_end)],
            ]
        )
        eps = 1e-7
        for t in knots:
            lo = _derivs(f, jnp.asarray(t - eps))
            hi = _derivs(f, jnp.asarray(t + eps))
            for a, b, scale in zip(lo, hi, (1e-6, 1e-5, 1e-4), strict=True):
                np.testing.assert_allclose(a, b, atol=scale)


def test_walk_geometry():
    with jax.enable_x64(True):
        cfg = SMALL
        p = GaitParams(T=0.8, H=0.05, Z1=0.015, Z2=0.19, Y=0.06, Y1=-0.02)
        tl = TR.timeline(GaitParams(*(jnp.asarray(v) for v in p)), cfg)
        n = cfg.n_steps
        t_ss = float(tl.step_start[1]) + 0.5 * float(tl.T1)  # mid single support of step 2
        hip = np.asarray(TR.hip_position(tl, t_ss))
        ankles = np.asarray(TR.ankle_positions(tl, t_ss, cfg))
        # Step 2 swings the left foot at Z1 over its ground height; the hip is Y/2 to the right.
        assert ankles[0, 2] - ankles[1, 2] == pytest.approx(p.Z1)
        assert hip[1] == pytest.approx(-p.Y / 2)
        assert hip[2] - ankles[1, 2] == pytest.approx(p.Z2)
        assert hip[0] - ankles[1, 0] == pytest.approx(cfg.hip_x_offset)
        end = np.asarray(TR.ankle_positions(tl, float(tl.t_end), cfg))
        np.testing.assert_allclose(end[:, 0], [n * p.H, n * p.H])  # feet together at the end
        hip_end = np.asarray(TR.hip_position(tl, float(tl.t_end)))
        assert hip_end[1] == pytest.approx(0.0) and hip_end[0] == pytest.approx(n * p.H)
        # The load share is 1 (left) or 0 (right) in single support, 0.5 at start and end.
        assert float(TR.load_share(tl, 0.0, cfg)) == pytest.approx(0.5)
        assert float(TR.load_share(tl, t_ss, cfg)) == pytest.approx(0.0)
        assert float(TR.load_share(tl, float(tl.t_end), cfg)) == pytest.approx(0.5)
        c = np.asarray(TR.contacts(tl, t_ss, cfg))
        assert not c[0] and c[1]
        times = np.asarray(TR.sample_times(tl, cfg))
        assert times.shape == (cfg.n_samples,) and np.all(np.diff(times) > 0)


unit = st.floats(0.0, 1.0)


@functools.partial(jax.jit, static_argnums=2)
def _path_jets(x, t, profile):
    """Hip and ankle positions (9,) and their first two time derivatives at times t (K,)."""
    cfg = SMALL.replace(swing_profile=profile)
    _, f = _walk_signals(GaitParams(*x), cfg)
    one = jnp.ones(())
    first = lambda s: jax.jvp(f, (s,), (one,))
    jet = lambda ti: (lambda r: (r[0][0], r[0][1], r[1][1]))(jax.jvp(first, (ti,), (one,)))
    return jax.vmap(jet)(t)


@settings(max_examples=25, deadline=None)
@given(
    st.tuples(*[unit] * 6),
    st.lists(unit, min_size=8, max_size=8),
    st.sampled_from(["seed", "smooth", "cruise"]),
)
def test_paths_match_the_numpy_reference_at_any_time(u, fracs, profile):
    """Hip and ankle positions with their first two time derivatives equal the independent NumPy
    paths (analytic derivatives there) for any gait within bounds, at any time of the walk."""
    from naogait_jax.gait.params import PARAM_BOUNDS
    from naogait_jax.reference import paths as RP

    lo, hi = (np.asarray(b.to_array()) for b in PARAM_BOUNDS)
    x = lo + np.asarray(u) * (hi - lo)
    cfg = SMALL.replace(swing_profile=profile)
    rtl = RP.make_timeline(float(x[0]), cfg)
    t = np.asarray(fracs) * rtl.t_end
    want = [RP.hip_path(t, x, rtl, cfg)]
    want += [RP.foot_path(t, side, x, rtl, cfg) for side in ("left", "right")]
    with jax.enable_x64(True):
        got = _path_jets(tuple(jnp.asarray(v) for v in x), jnp.asarray(t), profile)
    for order, tol in enumerate((1e-12, 1e-10, 1e-8)):
        g = np.asarray(got[order]).reshape(len(t), 3, 3)  # (K, hip / left / right, xyz)
        for i in range(3):
            np.testing.assert_allclose(g[:, i], want[i][order], atol=tol, err_msg=f"{i} {order}")
