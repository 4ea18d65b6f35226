"""Exact hypervolume: the JAX 2-D / 3-D versions against moocore, and the host wrapper."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import moocore
import numpy as np
import pytest

from naogait_jax.optim.hypervolume import (
    default_ref_point,
    hypervolume_2d,
    hypervolume_3d,
    hypervolume_history_host,
    hypervolume_host,
    hypervolume_jax,
)
from naogait_jax.optim.pareto import nondominated_mask

HV_RTOL_F32 = 2e-6  # float32 JAX vs float64 moocore: a few ulps of the summed slabs
HV_ATOL = 1e-7  # absolute slack for volumes near 0

# Jitted once per shape: eager dispatch of the many small ops would compile each one.
_hv_jit = jax.jit(hypervolume_jax)
_hv2 = jax.jit(hypervolume_2d)
_hv3 = jax.jit(hypervolume_3d)


def _moocore_hv(F: np.ndarray, ref: np.ndarray, mask: np.ndarray | None = None) -> float:
    """Reference: moocore on the masked, finite points strictly inside the reference box."""
    keep = np.all(np.isfinite(F), axis=1) & np.all(F < ref, axis=1)
    if mask is not None:
        keep &= mask
    P = F[keep].astype(np.float64)
    return 0.0 if P.shape[0] == 0 else float(moocore.hypervolume(P, ref=ref))


def _random_set(rng: np.random.Generator, n: int, m: int, kind: str) -> np.ndarray:
    if kind == "uniform":
        return rng.random((n, m))
    if kind == "front":  # mutually non-dominated points on a sphere octant
        P = np.abs(rng.normal(size=(n, m)))
        return P / np.linalg.norm(P, axis=1, keepdims=True)
    # "grid": many ties and duplicates
    return rng.integers(0, 4, size=(n, m)) / 4.0


@pytest.mark.parametrize("m", [2, 3])
@pytest.mark.parametrize("kind", ["uniform", "front", "grid"])
@pytest.mark.parametrize("n", [1, 2, 17, 128])
def test_jax_matches_moocore(m: int, kind: str, n: int) -> None:
    rng = np.random.default_rng(1000 * m + n + len(kind))
    for trial in range(3):
        F = _random_set(rng, n, m, kind).astype(np.float32)
        # Some points fall outside the reference box in some objective.
        ref = np.full(m, 0.9 if trial == 2 else 1.1)
        mask = rng.random(n) < 0.8 if trial >= 1 else np.ones(n, bool)
        got = float(_hv_jit(jnp.asarray(F), jnp.asarray(ref), jnp.asarray(mask)))
        want = _moocore_hv(F, ref, mask)
        assert got == pytest.approx(want, rel=HV_RTOL_F32, abs=HV_ATOL)


def test_dispatch_and_dimension_error() -> None:
    F = jnp.asarray([[0.2, 0.5], [0.5, 0.2]])
    assert float(_hv_jit(F, jnp.ones(2))) == pytest.approx(float(_hv2(F, jnp.ones(2))))
    F3 = jnp.asarray([[0.5, 0.5, 0.5]])
    assert float(_hv3(F3, jnp.ones(3))) == pytest.approx(0.125)
    with pytest.raises(ValueError, match="2 or 3 objectives"):
        hypervolume_jax(jnp.zeros((3, 4)), jnp.ones(4))


def test_jax_edge_cases() -> None:
    ref = jnp.ones(2)
    # Single point: the box volume.
    assert float(_hv2(jnp.asarray([[0.25, 0.5]]), ref)) == pytest.approx(0.375)
    # Empty mask, NaN and inf rows, points outside the box: zero volume.
    F = jnp.asarray([[0.1, 0.1], [jnp.nan, 0.0], [0.0, jnp.inf], [2.0, 0.0]])
    assert float(_hv2(F, ref, jnp.zeros(4, bool))) == 0.0
    assert float(_hv2(F[1:], ref)) == 0.0
    # A dominated point and a duplicate change nothing.
    G = jnp.asarray([[0.2, 0.2], [0.5, 0.5], [0.2, 0.2]])
    assert float(_hv2(G, ref)) == pytest.approx(0.64)
    assert float(_hv3(jnp.c_[G, jnp.zeros(3)], jnp.ones(3))) == pytest.approx(0.64)


def test_jax_float64() -> None:
    """Under x64 the JAX result is float64 and matches moocore to float64 precision."""
    rng = np.random.default_rng(7)
    F = _random_set(rng, 60, 3, "front")
    with jax.enable_x64(True):
        got = jax.jit(hypervolume_jax)(jnp.asarray(F, jnp.float64), jnp.full(3, 1.1, jnp.float64))
        assert got.dtype == jnp.float64
        assert float(got) == pytest.approx(_moocore_hv(F, np.full(3, 1.1)), rel=1e-12)


def test_host_filters_infeasible_nonfinite_dominated() -> None:
    ref = np.array([1.0, 1.0])
    F = np.array([[0.2, 0.6], [0.6, 0.2], [0.7, 0.7], [0.0, 0.0], [np.nan, 0.1], [0.1, 2.0]])
    v = np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0])  # the ideal point is infeasible
    want = 0.32 + 0.32 - 0.16  # union of the two boxes
    assert hypervolume_host(F, ref, violation=v) == pytest.approx(want)
    assert hypervolume_host(F, ref, violation=v, mask=np.array([1, 0, 1, 1, 1, 1], bool)) == (
        pytest.approx(0.8 * 0.4)
    )
    assert hypervolume_host(np.zeros((0, 2)), ref) == 0.0
    assert hypervolume_host(F[:3], ref, violation=np.array([np.nan, 1.0, 2.0])) == 0.0
    with pytest.raises(ValueError, match="ref"):
        hypervolume_host(F, np.ones(3))


def test_host_any_dimension_and_history() -> None:
    rng = np.random.default_rng(3)
    F = _random_set(rng, 40, 4, "front")
    ref = np.full(4, 1.1)
    assert hypervolume_host(F, ref) == pytest.approx(float(moocore.hypervolume(F, ref=ref)))
    stack = np.stack([F, F * 0.9])
    masks = np.ones((2, 40), bool)
    hv = hypervolume_history_host(stack, masks, ref)
    assert hv.shape == (2,) and hv[1] > hv[0]


def test_nondominated_mask() -> None:
    F = np.array([[0.0, 1.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    assert nondominated_mask(F).tolist() == [True, True, False, True]


def test_default_ref_point() -> None:
    F = np.array([[0.0, 10.0], [1.0, 20.0], [5.0, 5.0], [np.nan, 0.0]])
    v = np.array([0.0, 0.0, 1.0, 0.0])
    np.testing.assert_allclose(default_ref_point(F, v), [1.1, 21.0])
    # No feasible row: all finite rows. Constant objective: 10% of |worst|.
    np.testing.assert_allclose(default_ref_point(F[:3], np.ones(3)), [5.5, 21.5])
    np.testing.assert_allclose(default_ref_point(np.array([[2.0, 0.0]])), [2.2, 0.1])
    with pytest.raises(ValueError, match="reference point"):
        default_ref_point(np.full((2, 2), np.nan))
