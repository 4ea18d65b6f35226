"""The GPU's fused evaluation: jaxprs run as scalar lanes, the loop over samples, the kernel."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from naogait_jax.contrib import fused, scalarize
from naogait_jax.gait import objectives, vecmath
from naogait_jax.gait.params import PARAM_BOUNDS, GaitConfig, GaitParams
from naogait_jax.gait.trajectory import is_steady, sample_time, sample_times, steady_mask, timeline

LO, HI = (np.asarray(b.to_array()) for b in PARAM_BOUNDS)
# Few samples: the whole pipeline runs as lanes op by op (jax.disable_jit) in seconds.
TINY = GaitConfig(n_steps=2, samples_per_step=4, start_samples=4, stop_samples=4)
WIDTH = 8


def _lanes(fn, *cols):
    """fn (scalar arguments) on (WIDTH,) columns, as lanes, each output broadcast to lanes."""
    example = [jnp.zeros((), c.dtype) for c in cols]
    outs = scalarize.run_lanes(fn, example, list(cols), WIDTH)
    return [
        np.stack([np.broadcast_to(np.asarray(e), (WIDTH,)) for e in o.flat], -1).reshape(
            (WIDTH, *o.shape)
        )
        for o in outs
    ]


def _check(fn, *cols, rtol=1e-6):
    got = _lanes(fn, *cols)
    want = jax.tree.leaves(jax.vmap(fn)(*cols))
    assert len(got) == len(want)
    for g, w in zip(got, want, strict=True):
        np.testing.assert_allclose(g, np.asarray(w), rtol=rtol, atol=1e-6)


def _cols(seed, n=2, lo=-2.0, hi=2.0):
    rng = np.random.default_rng(seed)
    return [jnp.asarray(rng.uniform(lo, hi, WIDTH), jnp.float32) for _ in range(n)]


def test_moves_and_constant_index_lookups():
    def fn(a, b):
        v = jnp.stack([a, b, a * b])  # (3,)
        m = jnp.concatenate([v[None], (v * 2.0)[None]]).T  # (3, 2) by transpose
        w = jnp.asarray([1.0, 2.0, 3.0], a.dtype).at[1].set(b)  # a constant-index scatter
        g = v[np.array([2, 0, 2])]  # a constant-index gather
        parts = jnp.split(m, [1], axis=0)  # several outputs
        return m.reshape(-1)[1:5], jnp.broadcast_to(a, (2, 2)), w, g, jnp.flip(v), *parts

    _check(fn, *_cols(0))


def test_traced_index_lookup_reductions_and_cumsum():
    def fn(a, b):
        knots = jnp.stack([a, a + 1.0, a + 2.0, a + 3.0])
        i = jnp.sum(knots[1:] <= b, dtype=jnp.int32)  # 0..3, differs per lane
        return (
            knots[i],
            jnp.cumsum(knots),
            jnp.max(knots),
            jnp.min(knots[:0], initial=5.0),  # an empty reduction: the identity
            jnp.any(knots > b),
            knots[jnp.clip(i + 5, 0, 3)],
        )

    _check(fn, *_cols(1, lo=0.0, hi=4.0))


def test_loops_calls_and_forward_derivatives():
    def fn(a, b):
        def step(c, x):
            return c * 0.9 + x * b, c

        carry, ys = jax.lax.scan(step, a, jnp.arange(6.0, dtype=a.dtype))  # unrolled
        long = jax.lax.fori_loop(0, 40, lambda k, c: c + jnp.sin(c) * 0.1 + k, a)  # a loop
        y, dy = jax.jvp(lambda t: vecmath.atan2(t, b + 3.0), (a,), (jnp.ones_like(a),))
        return carry, ys, long, y, dy, jax.jit(lambda u: jnp.sqrt(jnp.abs(u)))(b)

    _check(fn, *_cols(2), rtol=2e-6)


def test_scan_split_from_types_alone_equals_the_named_one():
    # jax versions that do not name a scan's constants and carry counts in its parameters
    # get them from the operands' types: on every scan of the kernel's pipeline the two agree.
    closed, _, _ = fused._traced(TINY)
    scans = [e for e in scalarize._equations(closed.jaxpr) if e.primitive.name == "scan"]
    assert len(scans) >= 2  # the sample loop and the joint chain
    if "num_consts" not in scans[0].params:
        pytest.skip("this jax's scan parameters do not name the split")
    for eqn in scans:
        named = (eqn.params["num_consts"], eqn.params["num_carry"])
        bare = eqn.replace(
            params={k: v for k, v in eqn.params.items() if k not in ("num_consts", "num_carry")}
        )
        assert scalarize._scan_counts(bare) == named


def test_every_primitive_of_the_kernels_pipeline_has_a_rule():
    # The whole list at once (a new jax's primitives, say), before any kernel is built.
    closed, _, _ = fused._traced(TINY)
    assert scalarize.missing_rules(closed) == {}
    # Shape-keeping primitives that are not elementwise are refused, not run element by element.
    odd = jax.make_jaxpr(lambda v, m: (jnp.sort(v), m @ m))(jnp.zeros(3), jnp.zeros((2, 2)))
    assert scalarize.missing_rules(odd) == {"sort": 1, "dot_general": 1}
    with pytest.raises(NotImplementedError, match="sort"):
        _lanes(lambda a, b: jnp.sort(jnp.stack([a, b])), *_cols(3))


def test_only_scalar_inputs_are_accepted():
    with pytest.raises(ValueError, match="scalars"):
        scalarize.run_lanes(lambda v: v * 2.0, [jnp.zeros(3)], [jnp.zeros(WIDTH)], WIDTH)


@pytest.mark.slow
@settings(max_examples=6, deadline=None)
@given(T=st.floats(0.1, 1.5), n=st.integers(2, 6), sps=st.integers(4, 40))
def test_sample_time_is_the_grid(T, n, sps):
    cfg = GaitConfig(n_steps=n, samples_per_step=sps, start_samples=sps + 3, stop_samples=7)
    tl = timeline(GaitParams(*(jnp.float32(v) for v in (T, *LO[1:]))), cfg)
    k = jnp.arange(cfg.n_samples)
    np.testing.assert_array_equal(
        np.asarray(jax.vmap(lambda i: sample_time(tl, i, cfg))(k)),
        np.asarray(sample_times(tl, cfg)),
    )
    np.testing.assert_array_equal(np.asarray(is_steady(k, cfg)), steady_mask(cfg))


def _population(n, seed):
    rng = np.random.default_rng(seed)
    x = 0.5 * (LO + HI) + 0.2 * (HI - LO) * rng.standard_normal((n, 6))
    x[0] = LO + 0.3 * (HI - LO)
    x[1] = HI + 0.1 * (HI - LO)  # out of bounds: flagged by the violation
    return GaitParams(*(jnp.asarray(x[:, i], jnp.float32) for i in range(6)))


@pytest.mark.slow
def test_fused_kernel_scores_equal_evaluate():
    """The kernel (interpreted, op by op) against evaluate's XLA program: the same scores to
    float32 rounding of the sums' order, for 6 gaits padded to a block of 8."""
    p = _population(6, 0)
    with jax.disable_jit():
        got = fused.evaluate_fused(p, TINY, block=WIDTH, interpret=True)
    want = objectives.evaluate(p, TINY)
    assert jax.tree.structure(got) == jax.tree.structure(want)
    np.testing.assert_array_equal(np.asarray(got.violation) == 0, np.asarray(want.violation) == 0)
    for g, w in zip(jax.tree.leaves(got), jax.tree.leaves(want), strict=True):
        assert g.shape == w.shape
        np.testing.assert_allclose(np.asarray(g), np.asarray(w), rtol=2e-5, atol=1e-5)


@pytest.mark.slow
def test_fused_kernel_lowers_for_triton():
    """Every operation the kernel emits has a Triton lowering (checked without a GPU)."""
    p = _population(200, 1)
    lowered = (
        jax.jit(lambda q: fused.evaluate_fused(q)).trace(p).lower(lowering_platforms=("cuda",))
    )
    assert "__gpu$xla.gpu.triton" in lowered.as_text()


def test_fused_kernel_rejects_a_block_not_a_power_of_two():
    with pytest.raises(ValueError, match="power of two"):
        fused.evaluate_fused(_population(4, 2), TINY, block=12)


def test_evaluate_uses_the_kernel_only_on_a_gpu_for_large_float32_populations():
    big = fused.MIN_BATCH
    assert not fused.available(jnp.float32, big) or jax.default_backend() == "gpu"
    assert not fused.available(jnp.float64, big)
    assert not fused.available(jnp.float32, big - 1)


def test_a_jax_whose_pipeline_lacks_a_rule_keeps_xlas_program(monkeypatch):
    """Where scalarize lacks a rule under the installed jax, the kernel is not taken (with a
    warning naming the primitives) instead of failing at the first evaluate."""
    monkeypatch.setattr(scalarize, "missing_rules", lambda closed: {"new_primitive": 2})
    fused._supported.cache_clear()
    try:
        with pytest.warns(RuntimeWarning, match="new_primitive.*XLA's program"):
            assert not fused._supported(TINY)
    finally:
        fused._supported.cache_clear()
    monkeypatch.undo()
    assert fused._supported(TINY)
