"""Objectives and violation: finite everywhere, differentiable, and equal to the NumPy reference."""

from __future__ import annotations

import dataclasses
import runpy
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from naogait_jax.gait import objectives
from naogait_jax.gait.params import PARAM_BOUNDS, SEED_TABLE5, GaitConfig, GaitParams
from naogait_jax.reference import gait as reference

REF_RTOL = 1e-3  # float32 JAX against the float64 reference, relative to each quantity's scale
SMALL = GaitConfig(n_steps=3, samples_per_step=16, start_samples=16, stop_samples=16)
LO, HI = (np.asarray(b.to_array()) for b in PARAM_BOUNDS)


def _reachable_gaits(n, seed):
    """Random gaits within the bounds whose legs reach everywhere (the reference's IK does not
    share our clamp margin at full stretch, so stretched legs differ by design, by 1.4 mrad)."""
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        x = rng.uniform(LO, HI)
        x[1] *= 0.4  # steps up to 125 mm
        x[3] = min(x[3], 0.195)
        if float(reference.evaluate_details(x, SMALL)["reach"]) == 0.0:
            out.append(x)
    return np.asarray(out)


@pytest.mark.slow
def test_population_shapes_finite_and_compiled_once():
    rng = np.random.default_rng(0)
    x = rng.uniform(LO, HI, size=(16, 6)).astype(np.float32)
    ev = objectives.evaluate(GaitParams.from_array(x), SMALL)
    assert ev.objectives.shape == (16, 3) and ev.violation.shape == (16,)
    assert np.all(np.isfinite(ev.objectives)) and np.all(np.isfinite(ev.violation))
    assert np.all(np.asarray(ev.violation) >= 0.0)
    for name in objectives.VIOLATION_TERMS:
        assert ev.diagnostics[name].shape == (16,)
    before = objectives._evaluate_batch._cache_size()
    objectives.evaluate(GaitParams.from_array(x + 1e-4), SMALL)
    assert objectives._evaluate_batch._cache_size() == before


@pytest.mark.slow
def test_cpu_chunks_divide_the_population_and_score_alike():
    c = objectives.CPU_CHUNK
    for n in range(1, 5 * c):
        k = objectives._cpu_chunk(n)
        if k is None:
            assert n <= 2 * c
        else:
            assert c // 2 <= k <= c and (n % k == 0 or n > 2 * c)
    # 100 gaits: two chunks of 50 on the CPU, against one vmap of every gait (float32 sums over
    # the samples, fused differently).
    x = np.random.default_rng(3).uniform(LO, HI, size=(100, 6)).astype(np.float32)
    p = GaitParams.from_array(x)
    ev = objectives.evaluate(p, SMALL)
    one = jax.jit(jax.vmap(lambda q: objectives.evaluate_one(q, SMALL)))(p)
    np.testing.assert_allclose(ev.objectives, one.objectives, rtol=1e-4, atol=1e-6)
    v, v1 = np.asarray(ev.violation), np.asarray(one.violation)
    near = v1 < 10.0  # far-off gaits' violations (hundreds) are ill-conditioned in float32
    assert near.sum() > 20
    np.testing.assert_allclose(v[near], v1[near], rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(v, v1, rtol=1e-2)


def test_matches_reference_on_random_gaits():
    xs = _reachable_gaits(6, seed=1)
    ev = objectives.evaluate(GaitParams.from_array(jnp.asarray(xs, jnp.float32)), SMALL)
    for i, x in enumerate(xs):
        d = reference.evaluate_details(x, SMALL)
        ref_obj = np.array([d["S"], d["E"], d["F_v"]])
        np.testing.assert_allclose(np.asarray(ev.objectives[i]), ref_obj, rtol=REF_RTOL)
        for name in objectives.VIOLATION_TERMS:
            # Terms are maxima of hinges: compare on the scale of the whole violation.
            scale = max(1.0, d["violation"])
            assert abs(float(ev.diagnostics[name][i]) - d[name]) <= REF_RTOL * scale, name
        assert float(ev.diagnostics["S_mean"][i]) == pytest.approx(d["S_mean"], rel=REF_RTOL)
        assert float(ev.diagnostics["E_torque"][i]) == pytest.approx(d["E_torque"], rel=REF_RTOL)


@pytest.mark.slow
def test_plan_matches_reference_in_float64():
    with jax.enable_x64(True):
        from naogait_jax.gait.plan import plan_gait

        x = np.asarray(SEED_TABLE5._replace(Z1=0.02).to_array())
        pl = plan_gait(GaitParams.from_array(jnp.asarray(x)), SMALL)
        r = reference.plan_one(x, SMALL)
        for key, tol in [
            ("q", 1e-10),
            ("qd", 1e-8),
            ("zmp", 1e-8),
            ("tau", 1e-6),
            ("margin", 1e-8),
        ]:
            np.testing.assert_allclose(np.asarray(getattr(pl, key)), r[key], atol=tol, err_msg=key)


@pytest.mark.slow
def test_report_matches_evaluate():
    """The results' report program, compiled without XLA's backend optimisations, scores a gait
    as the optimiser's program does, and samples the walk at 100 Hz over its whole length."""
    from naogait_jax.app import io
    from naogait_jax.gait.trajectory import walk_end_time

    xs = np.concatenate([_reachable_gaits(2, seed=5), [[0.5, 0.3, 0.02, 0.2029, 0.1, 0.05]]])
    ev = objectives.evaluate(GaitParams.from_array(jnp.asarray(xs, jnp.float32)), SMALL)
    for i, x in enumerate(xs.astype(np.float32)):
        rep = io.gait_report(x, SMALL)
        np.testing.assert_allclose(rep["objectives"], np.asarray(ev.objectives[i]), rtol=1e-5)
        assert rep["violation"] == pytest.approx(float(ev.violation[i]), rel=1e-5, abs=1e-7)
        for name, value in rep["diagnostics"].items():
            assert value == pytest.approx(float(ev.diagnostics[name][i]), rel=1e-5, abs=1e-7)
        t = rep["traj"]["t"]
        assert t[0] == 0.0 and 0.0 <= walk_end_time(float(x[0]), SMALL) - t[-1] < 0.01
        np.testing.assert_allclose(np.diff(t), 0.01, atol=1e-9)
        assert rep["traj"]["q"].shape == (len(t), 12) and np.all(np.isfinite(rep["traj"]["q"]))
    assert rep["violation"] > 0.0  # the last gait is out of reach


@pytest.mark.slow
def test_out_of_bounds_and_unreachable_are_flagged_not_nan():
    cases = {
        "bounds": GaitParams(T=1.4, H=-0.05, Z1=0.03, Z2=0.25, Y=0.2, Y1=0.09),
        "reach": GaitParams(T=0.5, H=0.3, Z1=0.02, Z2=0.2029, Y=0.1, Y1=0.05),
        "zero step": GaitParams(T=0.5, H=0.0, Z1=0.0, Z2=0.18, Y=0.0, Y1=-0.05),
        "zero period": GaitParams(T=0.0, H=0.05, Z1=0.01, Z2=0.19, Y=0.05, Y1=0.0),
    }
    for name, p in cases.items():
        ev = objectives.evaluate_one(GaitParams(*(jnp.asarray(v, jnp.float32) for v in p)), SMALL)
        assert np.all(np.isfinite(np.asarray(ev.objectives))), name
        assert np.isfinite(float(ev.violation)) and float(ev.violation) > 0.0, name
    ev = objectives.evaluate_one(GaitParams(*(jnp.asarray(v) for v in cases["bounds"])), SMALL)
    assert float(ev.diagnostics["bounds"]) > 0.0
    ev = objectives.evaluate_one(GaitParams(*(jnp.asarray(v) for v in cases["reach"])), SMALL)
    assert float(ev.diagnostics["reach"]) > 0.0


@pytest.mark.slow
def test_gradient_matches_finite_differences():
    with jax.enable_x64(True):
        x = jnp.asarray(np.asarray(SEED_TABLE5._replace(Z1=0.018).to_array()))

        def f(x):
            ev = objectives.evaluate_one(GaitParams.from_array(x), SMALL)
            return ev.objectives[0] + ev.objectives[1]

        g = np.asarray(jax.grad(f)(x))
        h = 1e-6
        for i in range(6):
            e = jnp.zeros(6).at[i].set(h)
            fd = (float(f(x + e)) - float(f(x - e))) / (2 * h)
            assert g[i] == pytest.approx(fd, rel=1e-4, abs=1e-6), i


@pytest.mark.slow
def test_research_example_runs():
    path = Path(__file__).resolve().parents[2] / "docs" / "examples" / "research_api.py"
    runpy.run_path(str(path), run_name="__main__")


@pytest.mark.slow
def test_violation_positive_never_nan_outside_the_domain():
    """Absurd finite parameters and non-finite ones are infeasible: a positive violation (or
    +inf), never NaN, so that both `v <= 0` and `v > 0` answer."""
    base = np.asarray(SEED_TABLE5._replace(Z1=0.02).to_array(), np.float32)
    rows = []
    for i, v in ((0, 3e6), (1, 3e11), (2, 6e12), (4, 6e12), (5, 6e12)):
        x = base.copy()
        x[i] = v
        rows.append(x)
    rows.append(np.full(6, 1e30, np.float32))
    for v in (np.nan, np.inf, -np.inf):
        x = base.copy()
        x[0] = v
        rows.append(x)
        x = base.copy()
        x[3] = v
        rows.append(x)
    ev = objectives.evaluate(GaitParams.from_array(np.stack(rows)), SMALL)
    v = np.asarray(ev.violation)
    assert not np.any(np.isnan(v)), v
    assert np.all(v > 0), v


@pytest.mark.parametrize(
    "field, value",
    [("zmp_margin", float("nan")), ("gravity", float("inf")), ("min_speed", float("nan")),
     ("min_clearance", -0.001), ("min_clearance", 0.021)],
)  # fmt: skip
def test_config_rejects_non_finite_and_unreachable_values(field, value):
    with pytest.raises(ValueError, match=field):
        GaitConfig(**{field: value})


@pytest.mark.slow
def test_clearance_and_speed_floors_match_the_reference():
    """A gait that lifts its foot 5 mm and walks at 0.014 m/s: the JAX terms against the
    reference's (which measures the swing foot's path at mid-swing), and 0 under SEED_CONFIG."""
    from naogait_jax.gait.params import SEED_CONFIG

    g = SEED_TABLE5._replace(Z1=0.005, H=0.01)
    ev = objectives.evaluate(g, SMALL)
    ref = reference.evaluate_details(np.asarray(g), dataclasses.asdict(SMALL))
    assert float(ev.diagnostics["clearance"][0]) == pytest.approx(ref["clearance"], rel=1e-5)
    assert float(ev.diagnostics["walk_speed"][0]) == pytest.approx(ref["walk_speed"], rel=1e-5)
    assert ref["clearance"] == pytest.approx((0.015 - 0.005) / 0.01)
    assert ref["walk_speed"] == pytest.approx((0.03 - 0.01 / 0.7) / 0.01)
    seed = objectives.evaluate(g, SEED_CONFIG)
    assert float(seed.diagnostics["clearance"][0]) == 0.0
    assert float(seed.diagnostics["walk_speed"][0]) == 0.0


@pytest.mark.slow
def test_reference_point_bounds_every_feasible_gait(front_sample):
    """The problem's hypervolume reference point lies beyond every feasible gait's objectives
    (so it is one point for all runs): 20 gaits of a default front and the fastest of the
    bounds' corners that stay feasible."""
    from naogait_jax.gait.params import DEFAULT_CONFIG

    x = front_sample.astype(np.float32)
    ev = objectives.evaluate(GaitParams.from_array(x), DEFAULT_CONFIG)
    feasible = np.asarray(ev.violation) <= 0
    assert feasible.sum() >= 15
    ref = objectives.reference_point(DEFAULT_CONFIG)
    F = np.asarray(ev.objectives)[feasible]
    assert np.all(F < ref)
    assert ref[2] == pytest.approx(1.0 / DEFAULT_CONFIG.min_speed)
    np.testing.assert_array_equal(ref, objectives.reference_point(DEFAULT_CONFIG))  # fixed
