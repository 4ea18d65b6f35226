"""Exact hypervolume (minimisation) against a fixed reference point.

Two implementations, both exact (no Monte Carlo):

* :func:`hypervolume_jax` for 2 and 3 objectives, pure JAX and fixed-shape, so it runs under
  ``jit``/``scan`` with a mask selecting the points that count. 2-D is a sort plus a running
  minimum, ``O(N log N)``. 3-D sweeps the points in ``f3`` order and sums slabs of 2-D areas;
  the 2-D areas of all ``N`` prefixes come from one (N, N) running minimum, so it needs
  ``O(N**2)`` memory and work: meant for small N (up to ~1-2 thousand points).
* :func:`hypervolume_host` wraps ``moocore.hypervolume`` (float64, any number of objectives,
  large N) after filtering to finite, feasible, non-dominated points. moocore is imported on
  first use only (it is a test/analysis dependency, not a core one).

Points that do not dominate the reference point contribute nothing. The JAX versions clip points
to the reference point (``min(p, ref)``), which leaves the dominated region inside the reference
box unchanged, and need no non-dominated filtering: a dominated point adds no area.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from naogait_jax.optim.pareto import nondominated_mask


def _moocore():
    try:
        import moocore
    except ImportError as e:  # pragma: no cover - depends on the environment
        raise ImportError(
            "the host hypervolume needs moocore (pip install moocore); the JAX backend "
            "(2 or 3 objectives) does not"
        ) from e
    return moocore


def _prepare(F: jax.Array, ref: jax.Array, mask: jax.Array | None) -> jax.Array:
    ref = jnp.asarray(ref, F.dtype)
    ok = jnp.all(jnp.isfinite(F), axis=1)
    if mask is not None:
        ok = ok & mask
    # Masked-out points are moved onto the reference point, where they span zero volume.
    return jnp.where(ok[:, None], jnp.minimum(F, ref), ref), ref


def _area_2d_sorted(ys: jax.Array, widths: jax.Array, ry: jax.Array) -> jax.Array:
    """Area dominated by points already sorted by x; ``widths[i] = x[i+1] - x[i]`` (last: to ref).

    ``ys`` may be (..., N): the running minimum is along the last axis.
    """
    run_min = jax.lax.cummin(ys, axis=ys.ndim - 1)
    return jnp.sum(widths * (ry - run_min), axis=-1)


def hypervolume_2d(F: jax.Array, ref: jax.Array, mask: jax.Array | None = None) -> jax.Array:
    """Exact 2-D hypervolume.

    Args:
      F: (N, 2) objective vectors (minimised).
      ref: (2,) reference point.
      mask: optional (N,) bool; False rows are ignored.
    Returns:
      Scalar hypervolume (units: product of the objectives' units), dtype of ``F``.
    """
    P, ref = _prepare(F, ref, mask)
    order = jnp.lexsort((P[:, 1], P[:, 0]))
    x, y = P[order, 0], P[order, 1]
    widths = jnp.diff(jnp.concatenate([x, ref[:1]]))
    return _area_2d_sorted(y, widths, ref[1])


def hypervolume_3d(F: jax.Array, ref: jax.Array, mask: jax.Array | None = None) -> jax.Array:
    """Exact 3-D hypervolume by slicing along ``f3``; ``O(N**2)`` memory and time.

    Args:
      F: (N, 3) objective vectors (minimised).
      ref: (3,) reference point.
      mask: optional (N,) bool; False rows are ignored.
    Returns:
      Scalar hypervolume, dtype of ``F``.
    """
    P, ref = _prepare(F, ref, mask)
    N = P.shape[0]
    # z-rank of every point, and the slab thickness above each z in sorted order.
    z_order = jnp.argsort(P[:, 2], stable=True)
    z_sorted = P[z_order, 2]
    thickness = jnp.diff(jnp.concatenate([z_sorted, ref[2:]]))
    z_rank = jnp.zeros(N, jnp.int32).at[z_order].set(jnp.arange(N, dtype=jnp.int32))
    # One x-sort serves all prefixes: points not yet in prefix k sit at y = ref_y (no area).
    x_order = jnp.lexsort((P[:, 1], P[:, 0]))
    x, y, zr = P[x_order, 0], P[x_order, 1], z_rank[x_order]
    widths = jnp.diff(jnp.concatenate([x, ref[:1]]))
    k = jnp.arange(N, dtype=jnp.int32)[:, None]
    Y = jnp.where(zr[None, :] <= k, y[None, :], ref[1])  # (N prefixes, N points)
    areas = _area_2d_sorted(Y, widths[None, :], ref[1])
    return jnp.sum(thickness * areas)


def hypervolume_jax(F: jax.Array, ref: jax.Array, mask: jax.Array | None = None) -> jax.Array:
    """Exact hypervolume in JAX for 2 or 3 objectives (dispatch on ``F.shape[1]``).

    Args:
      F: (N, m) objectives, m in {2, 3}; ref: (m,); mask: optional (N,) bool.
    Returns:
      Scalar hypervolume.
    """
    m = F.shape[1]
    if m == 2:
        return hypervolume_2d(F, ref, mask)
    if m == 3:
        return hypervolume_3d(F, ref, mask)
    raise ValueError(f"hypervolume_jax supports 2 or 3 objectives, got {m}; use hypervolume_host")


def hypervolume_host(
    F: np.ndarray,
    ref: np.ndarray,
    violation: np.ndarray | None = None,
    mask: np.ndarray | None = None,
) -> float:
    """Exact hypervolume of the feasible non-dominated points of ``F`` via ``moocore``.

    Args:
      F: (N, m) objectives (minimised), any m >= 1.
      ref: (m,) reference point.
      violation: optional (N,) constraint violation; only rows with ``violation == 0`` count.
      mask: optional (N,) bool; only True rows count.
    Returns:
      Hypervolume as a Python float (float64 arithmetic); 0.0 if no point dominates ``ref``.
    """
    F = np.asarray(F, dtype=np.float64)
    ref = np.asarray(ref, dtype=np.float64)
    if F.ndim != 2 or ref.shape != (F.shape[1],):
        raise ValueError(f"F must be (N, m) and ref (m,), got {F.shape} and {ref.shape}")
    keep = np.all(np.isfinite(F), axis=1) & np.all(F < ref, axis=1)
    if violation is not None:
        v = np.asarray(violation, dtype=np.float64)
        keep &= v <= 0  # NaN compares False: infeasible
    if mask is not None:
        keep &= np.asarray(mask, dtype=bool)
    P = F[keep]
    if P.shape[0] == 0:
        return 0.0
    P = P[nondominated_mask(P)]
    return float(_moocore().hypervolume(P, ref=ref))


def hypervolume_history_host(front_F: np.ndarray, front_mask: np.ndarray, ref: np.ndarray):
    """Hypervolume per generation from recorded fronts.

    Args:
      front_F: (G, N, m) objectives per generation; front_mask: (G, N) bool rows that count.
      ref: (m,) reference point.
    Returns:
      (G,) float64 hypervolumes.
    """
    front_F = np.asarray(front_F)
    front_mask = np.asarray(front_mask)
    return np.array(
        [hypervolume_host(front_F[g], ref, mask=front_mask[g]) for g in range(front_F.shape[0])],
        dtype=np.float64,
    )


def default_ref_point(F: np.ndarray, violation: np.ndarray | None = None) -> np.ndarray:
    """A reference point derived from a (typically initial) population.

    The per-objective worst value of the feasible finite rows plus 10% of their range (or of
    ``max(|worst|, 1)`` where the range is 0). Falls back to all finite rows if none is feasible.

    Args:
      F: (N, m) objectives; violation: optional (N,) violation.
    Returns:
      (m,) float64 reference point.
    Raises:
      ValueError: if no row has finite objectives.
    """
    F = np.asarray(F, dtype=np.float64)
    finite = np.all(np.isfinite(F), axis=1)
    rows = finite
    if violation is not None:
        feas = finite & (np.asarray(violation, dtype=np.float64) <= 0)
        if feas.any():
            rows = feas
    if not rows.any():
        raise ValueError("no finite objective vector to derive a reference point from; pass one")
    P = F[rows]
    worst, best = P.max(axis=0), P.min(axis=0)
    span = worst - best
    span = np.where(span > 0, span, np.maximum(np.abs(worst), 1.0))
    return worst + 0.1 * span
