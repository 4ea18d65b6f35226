"""Fixed-size (3x3, 4x4) linear algebra written as broadcast multiply-adds.

XLA on the CPU lowers tiny `dot_general`s (a 3x3 product per sample, vmapped over thousands of
samples) to slow batched-matmul calls; the same products as elementwise multiply-and-sum fuse
into one loop with their neighbours. Same results, faster on the CPU (measured:
benchmarks/HISTORY.md, 'Gait evaluation').
"""

from __future__ import annotations

import jax.numpy as jnp

Array = jnp.ndarray


def mm(A: Array, B: Array) -> Array:
    """(..., n, k) @ (..., k, m) -> (..., n, m).

    The k terms are added one by one: elementwise ops fuse, a reduce over a size-3 axis would
    not (and XLA's CPU reductions over such tiny axes are slow)."""
    out = A[..., :, 0, None] * B[..., None, 0, :]
    for k in range(1, A.shape[-1]):
        out = out + A[..., :, k, None] * B[..., None, k, :]
    return out


def mv(A: Array, v: Array) -> Array:
    """(..., n, k) @ (..., k) -> (..., n)."""
    out = A[..., :, 0] * v[..., None, 0]
    for k in range(1, A.shape[-1]):
        out = out + A[..., :, k] * v[..., None, k]
    return out


def mtv(A: Array, v: Array) -> Array:
    """(..., k, n)^T @ (..., k) -> (..., n)."""
    out = A[..., 0, :] * v[..., 0, None]
    for k in range(1, A.shape[-2]):
        out = out + A[..., k, :] * v[..., k, None]
    return out


def cross(a: Array, b: Array) -> Array:
    """Cross product along the last axis (3,)."""
    return jnp.stack(
        [
            a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
            a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
            a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0],
        ],
        axis=-1,
    )


# --- structure-of-arrays vectors: a 3-vector is a tuple of 3 arrays (or Python numbers for
# structural constants), a 3x3 matrix a tuple of rows.
# Under vmap every component becomes one contiguous (batch,) array, so chains of these products
# fuse into a few wide, vectorised loops instead of many (batch, 3)-shaped buffers.


def _is(x, value: float) -> bool:
    return isinstance(x, float | int) and x == value


def s_mul(a, b):
    """a * b, skipping structural zeros and ones given as Python numbers (they cost nothing)."""
    if _is(a, 0.0) or _is(b, 0.0):
        return 0.0
    if _is(a, 1.0):
        return b
    if _is(b, 1.0):
        return a
    return a * b


def s_add(a, b):
    """a + b, skipping structural zeros."""
    if _is(a, 0.0):
        return b
    if _is(b, 0.0):
        return a
    return a + b


def s_sub(a, b):
    if _is(b, 0.0):
        return a
    if _is(a, 0.0):
        return -b
    return a - b


def t_add(a, b):
    return tuple(s_add(x, y) for x, y in zip(a, b, strict=True))


def t_sub(a, b):
    return tuple(s_sub(x, y) for x, y in zip(a, b, strict=True))


def t_scale(a, s):
    return tuple(s_mul(x, s) for x in a)


def t_dot(a, b):
    return s_add(s_add(s_mul(a[0], b[0]), s_mul(a[1], b[1])), s_mul(a[2], b[2]))


def t_cross(a, b):
    return (
        s_sub(s_mul(a[1], b[2]), s_mul(a[2], b[1])),
        s_sub(s_mul(a[2], b[0]), s_mul(a[0], b[2])),
        s_sub(s_mul(a[0], b[1]), s_mul(a[1], b[0])),
    )


def t_mv(M, v):
    """Matrix (rows) times vector."""
    return tuple(t_dot(row, v) for row in M)


def t_mtv(M, v):
    """Transposed matrix times vector."""
    return tuple(t_dot((M[0][i], M[1][i], M[2][i]), v) for i in range(3))


def t_mm(A, B):
    cols = tuple(tuple(B[k][j] for k in range(3)) for j in range(3))
    return tuple(tuple(t_dot(A[i], cols[j]) for j in range(3)) for i in range(3))


def _as_arrays(xs):
    ref = next((x for x in xs if not isinstance(x, float | int)), None)
    return [x if not isinstance(x, float | int) else jnp.full_like(ref, x) for x in xs]


def t_stack_vec(v) -> Array:
    """(..., 3) array from a tuple vector."""
    return jnp.stack(_as_arrays(v), axis=-1)


def t_stack_mat(M) -> Array:
    """(..., 3, 3) array from a tuple matrix."""
    flat = _as_arrays([x for row in M for x in row])
    return jnp.stack([jnp.stack(flat[3 * i : 3 * i + 3], axis=-1) for i in range(3)], axis=-2)
