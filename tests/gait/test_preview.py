"""The preview hip path (hip_path "preview"): the pendulum's closed form, its multibody
correction, the NumPy reference, gradients and bad input."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import naogait_jax as ng
from naogait_jax.gait import preview as PV
from naogait_jax.gait import robot
from naogait_jax.gait.params import PREVIEW_BOUNDS, check_params, param_bounds
from naogait_jax.gait.plan import gait_timeline
from naogait_jax.gait.trajectory import hip_position, sample_times, timeline

LIPM_TOL = 1e-9  # [m] float64: the path's own ZMP against its reference, and the reference impl.
SMALL = ng.GaitConfig(
    n_steps=3, samples_per_step=16, start_samples=16, stop_samples=16, hip_path="preview"
)
FAST = ng.GaitParams(T=0.3, H=0.075, Z1=0.015, Z2=0.17, Y=0.11, Y1=0.0)
QUARTER = ng.GaitParams(T=0.25, H=0.0625, Z1=0.015, Z2=0.14, Y=0.111, Y1=0.0)  # 0.25 m/s
unit = st.floats(0.0, 1.0)


@functools.partial(jax.jit, static_argnums=2)
def _hip_on_grid(p: ng.GaitParams, extra: jnp.ndarray, config: ng.GaitConfig):
    """Compiled (eager, the passes dispatch op by op for a minute): the gait's timeline, its
    sample times (K,), the hip at them and at `extra` times, (K, 3) and (E, 3), and the pendulum's
    reference at the samples (K, 2)."""
    tl = gait_timeline(p, config)
    t = sample_times(tl, config)
    hip = lambda ts: jax.vmap(hip_position, in_axes=(None, 0, None))(tl, ts, config)
    ref = jax.vmap(PV.zmp_reference, in_axes=(None, 0))(tl.hip_lipm, t)
    return tl, t, hip(t), hip(extra), ref


def _jet(f, t):
    """(f, f', f'') at the times t (K,) by forward-mode autodiff (each (K, ...))."""
    one = jnp.ones(())
    first = lambda s: jax.jvp(f, (s,), (one,))
    jet = lambda ti: (lambda r: (r[0][0], r[0][1], r[1][1]))(jax.jvp(first, (ti,), (one,)))
    return jax.vmap(jet)(t)


@jax.jit
def _lipm_jets(path: PV.LipmPath, t: jnp.ndarray):
    """`_jet` of a pendulum path's position, compiled: a property test's examples reuse it
    (eager, the jets dispatch op by op for about a second an example)."""
    return _jet(lambda s: PV.lipm_position(path, s), t)


_timeline = jax.jit(timeline, static_argnums=1)
_lipm_path = jax.jit(PV.lipm_path)


def _jets(path: PV.LipmPath, t) -> list[np.ndarray]:
    """[x, x', x''] of a pendulum path at the times t (K,), host arrays (each (K, 2))."""
    return [np.asarray(a) for a in _lipm_jets(path, jnp.asarray(t))]


def _gait(u) -> ng.GaitParams:
    lo, hi = (np.asarray(b.to_array()) for b in PREVIEW_BOUNDS)
    return ng.GaitParams(*(lo + np.asarray(u) * (hi - lo)))


@settings(max_examples=20, deadline=None)
@given(st.tuples(*[unit] * 6), st.lists(unit, min_size=6, max_size=6))
def test_pendulum_path_puts_its_zmp_on_the_reference_and_rests_at_both_ends(u, fracs):
    """x - x''/w^2 = p(t) at any time (the cart-table ZMP is the reference), the path is at rest
    at the walk's start and end, and C2 at the reference's knots (sample times fall on them);
    the reference is on the doc's points: step 2's stance sole (the right, at x = H) at its mid
    single support, between the ankles at the start and the end."""
    with jax.enable_x64(True):
        p = _gait(u)
        tl = _timeline(p, SMALL.replace(preview_passes=0))
        lr = tl.hip_lipm
        t = jnp.concatenate([jnp.asarray(fracs) * tl.t_end, lr.t[1:6], jnp.stack([0.0, tl.t_end])])
        x, _, xdd = _jets(lr, t)
        p_ref = np.asarray(jax.vmap(lambda s: PV.zmp_reference(lr, s))(t))
        np.testing.assert_allclose(x - xdd / float(lr.omega) ** 2, p_ref, atol=LIPM_TOL)
        _, v_ends, _ = _jets(lr, jnp.stack([0.0, tl.t_end]))
        np.testing.assert_allclose(v_ends, 0.0, atol=LIPM_TOL)
        # Left limits at the knots equal the values there (the evaluation takes the right side).
        knots = lr.t[1:6]
        left = _jets(lr, knots - 1e-9)
        at = _jets(lr, knots)
        for order, tol in enumerate((1e-9, 1e-7, 1e-3)):
            np.testing.assert_allclose(left[order], at[order], atol=tol, err_msg=str(order))
        mid2 = tl.step_start[1] + 0.5 * tl.T1
        want = [float(p.H) + robot.sole_center("right")[0], -0.5 * float(p.Y)]
        np.testing.assert_allclose(PV.zmp_reference(lr, mid2), want, atol=1e-12)
        np.testing.assert_allclose(PV.zmp_reference(lr, jnp.asarray(0.0)), [0.0, 0.0], atol=1e-12)
        end = PV.zmp_reference(lr, tl.t_end)
        np.testing.assert_allclose(end, [SMALL.n_steps * float(p.H), 0.0], atol=1e-12)


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_correction_is_the_rest_to_rest_pendulum_of_its_reference(seed):
    """`lipm_path` of any piecewise-linear reference u: c - c''/w^2 = u between and at its
    knots, c' = 0 at both ends, and c continuous with its first two derivatives at the knots."""
    rng = np.random.default_rng(seed)
    with jax.enable_x64(True):
        knots = jnp.asarray(np.cumsum(rng.uniform(0.005, 0.3, 30)))
        u = jnp.asarray(rng.normal(0.0, 0.01, (30, 2)))
        w = float(rng.uniform(4.0, 9.0))
        c = _lipm_path(knots, u, jnp.asarray(w))
        t = jnp.asarray(np.sort(rng.uniform(float(knots[0]), float(knots[-1]), 20)))
        t = jnp.concatenate([t, knots])
        x, _, xdd = _jets(c, t)
        u_t = np.stack([np.interp(t, knots, u[:, j]) for j in range(2)], -1)
        np.testing.assert_allclose(x - xdd / w**2, u_t, atol=LIPM_TOL)
        _, v_ends, _ = _jets(c, knots[jnp.asarray([0, -1])])
        np.testing.assert_allclose(v_ends, 0.0, atol=LIPM_TOL)
        left, at = _jets(c, knots[1:-1] - 1e-9), _jets(c, knots[1:-1])
        for order, tol in enumerate((1e-9, 1e-7, 1e-3)):
            np.testing.assert_allclose(left[order], at[order], atol=tol, err_msg=str(order))


@pytest.mark.slow  # compiles the whole preview plan (10-60 s on one core)
@pytest.mark.parametrize("passes", [0, 1])
def test_hip_path_matches_the_numpy_reference(passes):
    """The hip's path at every sample, and the scores, against `naogait_jax.reference`, whose
    pendulum is a boundary-value solve (not the JAX closed form) and whose correction uses its
    own multibody ZMP."""
    from naogait_jax.reference import gait as ref

    cfg = SMALL.replace(preview_passes=passes)
    for p in (FAST, ng.GaitParams(0.6, 0.05, 0.02, 0.18, 0.095, 0.015)):
        want = ref.plan_one(tuple(p), cfg)
        with jax.enable_x64(True):
            p64 = ng.GaitParams(*(jnp.asarray(v) for v in p))
            _, t, got, _, _ = _hip_on_grid(p64, jnp.zeros((0,)), cfg)
            np.testing.assert_allclose(t, want["t"], atol=1e-12)
            ev = ng.evaluate_one(p64, cfg)
        np.testing.assert_allclose(got, want["hip"], atol=LIPM_TOL)
        objectives, violation = ref.evaluate_one(tuple(p), cfg)
        np.testing.assert_allclose(np.asarray(ev.objectives), objectives, rtol=1e-6)
        assert float(ev.violation) == pytest.approx(violation, rel=1e-6, abs=1e-9)


@pytest.mark.slow  # compiles the whole preview plan (10-60 s on one core)
def test_correction_brings_the_multibody_zmp_onto_the_reference():
    """The legs are 43% of the mass: the pendulum's path leaves the multibody ZMP over 10 mm off
    the reference on a fast gait (the family's cruise swing; over 20 mm with the thesis' swing);
    the default two correction passes bring it within 6 mm, a third of that or less."""
    errors = {}
    for passes in (0, 2):
        cfg = SMALL.replace(preview_passes=passes)
        ref = _hip_on_grid(FAST, jnp.zeros((0,)), cfg)[4]
        plan = ng.plan_gait(FAST, cfg)
        err = np.linalg.norm(np.asarray(plan.zmp - ref), axis=-1)[np.asarray(plan.steady)]
        errors[passes] = err.mean()
    assert errors[0] > 0.01
    assert errors[2] < 0.006 and errors[2] < errors[0] / 3


@pytest.mark.slow  # compiles the whole preview plan (10-60 s on one core)
def test_gradients_match_central_differences():
    """d(S + E / 10 J/m)/d(T, H, Z2, Y, Y1) through the pendulum and the multibody scores, and
    d(path)/d(reference, w) through the correction's solve, against central differences
    (float64; the scores on a coarse grid, without a pass, to compile in seconds)."""
    cfg = SMALL.replace(samples_per_step=8, start_samples=8, stop_samples=8, preview_passes=0)
    x0 = np.asarray(FAST.to_array(), np.float64)
    h = 1e-6
    with jax.enable_x64(True):
        obj = lambda x: ng.evaluate_one(ng.GaitParams.from_array(x), cfg).objectives
        f = jax.jit(lambda x: obj(x)[0] + 0.1 * obj(x)[1])
        grad = np.asarray(jax.jit(jax.grad(f))(jnp.asarray(x0)))
        for i in (0, 1, 3, 4, 5):
            e = np.zeros(6)
            e[i] = h
            fd = (float(f(jnp.asarray(x0 + e))) - float(f(jnp.asarray(x0 - e)))) / (2 * h)
            assert grad[i] == pytest.approx(fd, rel=1e-4, abs=1e-6), i
        rng = np.random.default_rng(1)
        knots = jnp.asarray(np.cumsum(rng.uniform(0.01, 0.1, 12)))
        times = jnp.asarray(np.sort(rng.uniform(float(knots[0]), float(knots[-1]), 7)))
        at = lambda u, w: jax.vmap(PV.lipm_position, in_axes=(None, 0))(
            PV.lipm_path(knots, u, w), times
        )
        g = jax.jit(lambda z: jnp.sum(jnp.sin(at(z[:24].reshape(12, 2), z[24]))))
        z0 = np.concatenate([rng.normal(0.0, 0.02, 24), [6.5]])
        dg = np.asarray(jax.grad(g)(jnp.asarray(z0)))
        for i in (0, 5, 13, 23, 24):
            e = np.zeros(25)
            e[i] = h
            fd = (float(g(jnp.asarray(z0 + e))) - float(g(jnp.asarray(z0 - e)))) / (2 * h)
            assert dg[i] == pytest.approx(fd, rel=1e-5, abs=1e-9), i


@pytest.mark.slow  # compiles a whole float64 plan (about 13 s on one core)
def test_com_above_hip_is_the_standing_robots():
    """robot.COM_ABOVE_HIP, the pendulum's height above the hip, against the whole-body centre
    of mass of the model standing with its ankles under the hips at Z2 = 0.180 m."""
    # A seed-path gait that stands still: no step length, lift or sway, Z2 = 0.180 m.
    standing = ng.GaitParams(T=0.7, H=0.0, Z1=0.0, Z2=0.18, Y=0.0, Y1=0.0)
    with jax.enable_x64(True):
        plan = ng.plan_gait(standing, SMALL.replace(hip_path="seed"))
    k = int(np.flatnonzero(np.asarray(plan.steady))[0])
    m = ng.BODY_MASSES
    com = (m[:, None] * np.asarray(plan.com[k])).sum(0) / m.sum() - np.asarray(plan.hip[k])
    assert abs(com[0]) < 0.01 and abs(com[1]) < 1e-9
    assert com[2] == pytest.approx(robot.COM_ABOVE_HIP, abs=5e-4)


@pytest.mark.slow  # compiles the whole preview plan (10-60 s on one core)
def test_float32_population_is_finite_and_preview_bounds_apply():
    """A float32 population over the preview bounds scores without NaN; a gait just outside
    them is flagged by the bounds term, one inside is not."""
    rng = np.random.default_rng(0)
    lo, hi = (np.asarray(b.to_array()) for b in PREVIEW_BOUNDS)
    x = rng.uniform(lo, hi, (16, 6)).astype(np.float32)
    x[0] = lo
    x[1] = hi
    x[2] = np.asarray(FAST.to_array())
    x[3] = np.asarray(FAST._replace(T=0.2).to_array())
    x[4] = np.asarray(QUARTER.to_array())
    ev = ng.evaluate(ng.GaitParams.from_array(jnp.asarray(x)), SMALL)
    assert np.all(np.isfinite(np.asarray(ev.objectives))) and not np.any(np.isnan(ev.violation))
    bounds = np.asarray(ev.diagnostics["bounds"])
    assert bounds[0] == 0.0 and bounds[1] == 0.0 and bounds[2] == 0.0 and bounds[3] > 0.0
    # The family's cruise swing and beta = 0.1 plan 0.25 m/s within NAO's joint speeds.
    assert float(ev.violation[4]) == 0.0


@pytest.mark.slow  # compiles the whole preview plan (10-60 s on one core)
def test_thesis_swing_plans_a_quarter_metre_a_second_over_the_joint_speeds():
    """The doc's table: at 0.25 m/s the quintic swings with the thesis' beta plan the joints over
    NAO's 6.40 rad/s (by 58% and more for "seed"), which is why the family cruises."""
    x = jnp.asarray(np.asarray(QUARTER.to_array())[None], jnp.float32)
    for swing, least in (("seed", 0.5), ("smooth", 0.3)):
        config = SMALL.replace(swing_profile=swing, double_support_fraction=0.2)
        speed = float(ng.evaluate(ng.GaitParams.from_array(x), config).diagnostics["speed"][0])
        assert speed > least, swing


def test_family_defaults_and_their_overrides():
    """None fields take the hip path family's swing and double support (FAMILY_DEFAULTS);
    explicit ones win, and a config moved to the other family takes that family's."""
    seed, fast = ng.GaitConfig(), ng.GaitConfig(hip_path="preview")
    assert (seed.beta, seed.swing) == (0.2, "seed")
    assert (fast.beta, fast.swing) == (0.1, "cruise")
    own = fast.replace(swing_profile="smooth", double_support_fraction=0.2)
    assert (own.beta, own.swing) == (0.2, "smooth")
    assert seed.replace(hip_path="preview").swing == "cruise"
    assert ng.GaitConfig(**fast.to_dict()) == fast  # saved configs keep the None
    with pytest.raises(ValueError, match="swing_profile"):
        ng.GaitConfig(hip_path="preview", swing_profile="trapezoid")
    with pytest.raises(ValueError, match="double_support_fraction"):
        ng.GaitConfig(hip_path="preview", double_support_fraction=1.0)


def test_bad_configs_and_parameters_raise():
    with pytest.raises(ValueError, match="hip_path"):
        ng.GaitConfig(hip_path="lipm")
    with pytest.raises(ValueError, match="preview_passes"):
        ng.GaitConfig(hip_path="preview", preview_passes=-1)
    with pytest.raises(ValueError, match="hip_x_offset"):  # the preview path has no use for it
        ng.GaitConfig(hip_path="preview", hip_x_offset=-0.005)
    for share in (0.0, 1.5):
        with pytest.raises(ValueError, match="motor_torque_share"):
            ng.GaitConfig(motor_torque_share=share)
    with pytest.raises(ValueError, match="T = "):
        check_params(FAST._replace(T=0.2), SMALL)
    check_params(FAST, SMALL)
    with pytest.raises(ValueError, match="T = "):
        check_params(FAST, SMALL.replace(hip_path="seed"))  # T = 0.3 s: the thesis' T >= 0.5
    assert param_bounds(SMALL) is PREVIEW_BOUNDS


# The fastest gait of `run_ga.py --pop 100 --hip-path preview --seed 0`'s front (0.284 m/s): its
# knee runs at 0.98 of its top speed, where the motor's back-EMF takes nearly all its torque.
FASTEST = [0.274, 0.0777, 0.0153, 0.140, 0.1164, 0.0160]


@pytest.mark.slow  # compiles the whole preview plan (10-60 s on one core)
def test_motor_torque_share_counts_the_back_emf_and_the_rotor(monkeypatch):
    """With motor_torque_share the torque constraint bounds |tau + J qdd + b qd| (J the geared
    rotor's inertia, b = stall / top speed) by a share of stall: the front's fastest gait and
    the 0.25 m/s gait, within |tau| <= stall, exceed the motor at share 1 (by 10.5% and 4.1%);
    JAX against the NumPy reference. Without the rotor the 0.25 m/s gait would fit."""
    from naogait_jax.reference import gait as ref

    X = np.array([FASTEST, np.asarray(QUARTER)], np.float32)
    assert [ref.evaluate_details(x, SMALL)["torque"] for x in X] == [0.0, 0.0]  # |tau| alone
    cfg = SMALL.replace(motor_torque_share=1.0)
    ev = ng.evaluate(ng.GaitParams.from_array(jnp.asarray(X)), cfg)
    got = np.asarray(ev.diagnostics["torque"])
    want = [ref.evaluate_details(x.astype(float), cfg)["torque"] for x in X]
    np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-6)
    assert got[0] > 0.08 and got[1] > 0.03
    monkeypatch.setattr(ref, "ROTOR", 0.0 * ref.ROTOR)  # the rotor's share of it
    assert ref.evaluate_details(X[1].astype(float), cfg)["torque"] == 0.0
    # at 0.8 of stall the 0.25 m/s gait's knee (0.95 of stall with its back-EMF) is over too
    assert (
        ref.evaluate_details(X[1].astype(float), SMALL.replace(motor_torque_share=0.8))["torque"]
        > 0.1
    )


@pytest.mark.slow  # compiles the whole preview plan (10-60 s on one core)
def test_path_holds_its_final_pose_after_the_walk():
    """The simulator plans past t_end (shorter walks of a batch hold their final pose): the hip
    stays where the walk ended, it does not follow the rest terms' growing exponential."""
    tl, _, hip, _, _ = _hip_on_grid(FAST, jnp.zeros((0,)), SMALL)
    later = _hip_on_grid(FAST, tl.t_end + jnp.arange(1.0, 4.0), SMALL)[3]
    end = np.asarray(hip[-1])
    np.testing.assert_allclose(np.asarray(later), np.broadcast_to(end, later.shape), atol=1e-6)
