"""Standard multi-objective test problems as pure, batched JAX functions.

Each problem function maps ``X (N, d)`` to ``(F (N, m), violation (N,))`` with all objectives
minimised and ``violation = sum_i max(0, g_i(x))`` (0 means feasible). Definitions follow pymoo
0.6 (``pymoo.problems.get_problem``) so results can be compared one to one; the functions work
for any batch size and, for ZDT/DTLZ, any number of variables (taken from ``X.shape[1]``).

:func:`get_problem` bundles a function with its bounds, objective count and the reference point
used for hypervolume in this project's tests and benchmarks.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from naogait_jax.optim.types import BatchFn


class Problem(NamedTuple):
    """A test problem: ``fn`` plus its box bounds and a hypervolume reference point."""

    name: str
    fn: BatchFn  #: (N, d) -> (F (N, m), violation (N,))
    lower: np.ndarray  #: (d,)
    upper: np.ndarray  #: (d,)
    n_obj: int
    ref_point: np.ndarray  #: (m,)


def _zdt_g(X: jax.Array) -> jax.Array:
    n = X.shape[1]
    return 1.0 + 9.0 / (n - 1) * jnp.sum(X[:, 1:], axis=1)


def _unconstrained(X: jax.Array, *fs: jax.Array) -> tuple[jax.Array, jax.Array]:
    return jnp.stack(fs, axis=1), jnp.zeros(X.shape[0], X.dtype)


def zdt1(X: jax.Array) -> tuple[jax.Array, jax.Array]:
    """ZDT1 (convex front ``f2 = 1 - sqrt(f1)``); X in [0, 1]^d, d >= 2 (usually 30)."""
    f1 = X[:, 0]
    g = _zdt_g(X)
    return _unconstrained(X, f1, g * (1.0 - jnp.sqrt(f1 / g)))


def zdt2(X: jax.Array) -> tuple[jax.Array, jax.Array]:
    """ZDT2 (concave front ``f2 = 1 - f1**2``); X in [0, 1]^d, d >= 2 (usually 30)."""
    f1 = X[:, 0]
    g = _zdt_g(X)
    return _unconstrained(X, f1, g * (1.0 - (f1 / g) ** 2))


def zdt3(X: jax.Array) -> tuple[jax.Array, jax.Array]:
    """ZDT3 (disconnected front); X in [0, 1]^d, d >= 2 (usually 30)."""
    f1 = X[:, 0]
    g = _zdt_g(X)
    h = 1.0 - jnp.sqrt(f1 / g) - (f1 / g) * jnp.sin(10.0 * jnp.pi * f1)
    return _unconstrained(X, f1, g * h)


def dtlz2(X: jax.Array, n_obj: int = 3) -> tuple[jax.Array, jax.Array]:
    """DTLZ2 with ``n_obj`` objectives (front: unit sphere octant); X in [0, 1]^d, d >= n_obj.

    The usual size is ``d = n_obj + 9`` (k = 10 distance variables).
    """
    Xp, Xm = X[:, : n_obj - 1], X[:, n_obj - 1 :]
    g = jnp.sum((Xm - 0.5) ** 2, axis=1)
    # cos(x pi/2) as sin((1 - x) pi/2): exactly 0 at x = 1. In float32 jnp.cos(pi/2) is -4e-8,
    # and such slightly negative objectives make far-from-front points non-dominated.
    cos = jnp.sin((1.0 - Xp) * (jnp.pi / 2))
    sin = jnp.sin(Xp * (jnp.pi / 2))
    fs = []
    for i in range(n_obj):
        f = 1.0 + g
        f = f * jnp.prod(cos[:, : n_obj - 1 - i], axis=1)
        if i > 0:
            f = f * sin[:, n_obj - 1 - i]
        fs.append(f)
    return _unconstrained(X, *fs)


def _violation(*gs: jax.Array) -> jax.Array:
    return sum(jnp.maximum(g, 0.0) for g in gs)


def tnk(X: jax.Array) -> tuple[jax.Array, jax.Array]:
    """TNK (Tanaka): 2 variables in [0, pi] (x2 > 0), 2 objectives, 2 constraints."""
    x1, x2 = X[:, 0], X[:, 1]
    g1 = -(x1**2 + x2**2 - 1.0 - 0.1 * jnp.cos(16.0 * jnp.arctan(x1 / x2)))
    g2 = 2.0 * ((x1 - 0.5) ** 2 + (x2 - 0.5) ** 2) - 1.0
    return jnp.stack([x1, x2], axis=1), _violation(g1, g2)


def bnh(X: jax.Array) -> tuple[jax.Array, jax.Array]:
    """BNH (Binh and Korn): x1 in [0, 5], x2 in [0, 3], 2 objectives, 2 (scaled) constraints."""
    x1, x2 = X[:, 0], X[:, 1]
    f1 = 4.0 * x1**2 + 4.0 * x2**2
    f2 = (x1 - 5.0) ** 2 + (x2 - 5.0) ** 2
    g1 = (1.0 / 25.0) * ((x1 - 5.0) ** 2 + x2**2 - 25.0)
    g2 = -1.0 / 7.7 * ((x1 - 8.0) ** 2 + (x2 + 3.0) ** 2 - 7.7)
    return jnp.stack([f1, f2], axis=1), _violation(g1, g2)


@functools.cache
def dtlz2_fn(n_obj: int) -> BatchFn:
    """The DTLZ2 batch function for ``n_obj`` objectives (one object per ``n_obj``, so jit caches
    keyed on the function are hit on every call)."""
    return functools.partial(dtlz2, n_obj=n_obj)


def get_problem(name: str, n_var: int | None = None, n_obj: int = 3) -> Problem:
    """A test problem by name: ``zdt1``, ``zdt2``, ``zdt3``, ``dtlz2``, ``tnk`` or ``bnh``.

    Args:
      name: problem name (case-insensitive).
      n_var: decision variables (ZDT default 30, DTLZ2 default ``n_obj + 9``; TNK/BNH fixed 2).
      n_obj: objectives, DTLZ2 only.
    Returns:
      :class:`Problem` with float64 numpy bounds and reference point.
    """
    key = name.lower()
    if key in ("zdt1", "zdt2", "zdt3"):
        d = 30 if n_var is None else n_var
        if d < 2:
            raise ValueError(f"{name} needs n_var >= 2, got {d}")
        fn = {"zdt1": zdt1, "zdt2": zdt2, "zdt3": zdt3}[key]
        return Problem(key, fn, np.zeros(d), np.ones(d), 2, np.array([1.1, 1.1]))
    if key == "dtlz2":
        d = n_obj + 9 if n_var is None else n_var
        if d < n_obj or n_obj < 2:
            raise ValueError(f"dtlz2 needs 2 <= n_obj <= n_var, got n_obj={n_obj}, n_var={d}")
        return Problem(key, dtlz2_fn(n_obj), np.zeros(d), np.ones(d), n_obj, np.full(n_obj, 1.1))
    if key in ("tnk", "bnh"):
        if n_var not in (None, 2):
            raise ValueError(f"{name} has exactly 2 variables, got n_var={n_var}")
        if key == "tnk":
            return Problem(
                key, tnk, np.array([0.0, 1e-30]), np.full(2, np.pi), 2, np.array([1.2, 1.2])
            )
        return Problem(key, bnh, np.zeros(2), np.array([5.0, 3.0]), 2, np.array([140.0, 50.0]))
    raise ValueError(f"unknown problem {name!r}; known: zdt1, zdt2, zdt3, dtlz2, tnk, bnh")
