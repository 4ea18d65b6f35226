"""Vectorised NSGA-II building blocks: constrained domination, sorting, crowding, variation.

Everything here is a pure JAX function of fixed-shape arrays, usable under ``jit``/``vmap``, and
knows nothing of gaits. Shapes: ``M`` individuals, ``m`` objectives, ``d`` decision variables.
All objectives are minimised.

Constrained domination (Deb 2000) of ``i`` over ``j``:

* ``i`` feasible (violation == 0) and ``j`` infeasible; or
* both infeasible and ``violation_i < violation_j``; or
* both feasible and ``F_i`` Pareto-dominates ``F_j`` (``<=`` everywhere, ``<`` somewhere).

Rows with a NaN violation or any non-finite objective are infeasible with violation ``+inf``
(:func:`sanitize_violation`), so they dominate nobody and are dominated by every row of finite
violation.

Memory strategy of the sort. The dominance relation of ``M`` rows is stored bit-packed, as
``D (ceil(M/32), M) uint32`` whose bit ``b`` of word ``D[w, j]`` says "row ``32 w + b``
dominates row ``j``": ``M**2 / 8`` bytes, i.e. 50 MB for ``M = 20,000`` (pop 10,000 plus its
offspring) and 5 GB for ``M = 200,000``, against 8x that for a boolean matrix and 32x for int32.
It is built in one fused pass of ``M**2 * m`` comparisons (XLA fuses the comparison into the
packing reduction, so the boolean block is never materialised; ``rows_per_pass`` can cap the rows
per pass should a backend not fuse it). Fronts are then peeled in a
``lax.while_loop``: each front costs one pass over ``D`` (popcount of ``D & front_bits``), so the
work is ``O(M**2 / 32)`` per front and no per-front ``O(M**2)`` temporaries exist. Sorting stops as
soon as ``n_stop`` rows are ranked (NSGA-II never needs the rest); those get :data:`UNRANKED`.
The ``M**2 / 8`` bytes of ``D`` are what bounds the population size.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

#: Rank given to rows that non-dominated sorting did not need to rank (worse than every front).
UNRANKED = int(jnp.iinfo(jnp.int32).max)

# numpy, not jnp: importing the package must not start a JAX backend (jax.distributed needs
# to come first).
_SHIFTS = np.arange(32, dtype=np.uint32)


def sanitize_violation(F: jax.Array, violation: jax.Array) -> jax.Array:
    """Violation with NaN / non-finite-objective rows set to ``+inf`` and negatives to 0.

    Args:
      F: (M, m) objectives.
      violation: (M,) total constraint violation, >= 0, 0 means feasible.
    Returns:
      (M,) violation, same dtype as ``violation``.
    """
    bad = jnp.isnan(violation) | ~jnp.all(jnp.isfinite(F), axis=1)
    return jnp.where(bad, jnp.inf, jnp.maximum(violation, 0))


def constrained_dominates(Fa: jax.Array, va: jax.Array, Fb: jax.Array, vb: jax.Array) -> jax.Array:
    """Constrained-domination matrix ``out[i, j] = a_i dominates b_j``.

    Args:
      Fa: (A, m) objectives; va: (A,) sanitised violations.
      Fb: (B, m) objectives; vb: (B,) sanitised violations.
    Returns:
      (A, B) bool.
    """
    le = jnp.ones((Fa.shape[0], Fb.shape[0]), bool)
    lt = jnp.zeros_like(le)
    # A Python loop over the (few) objectives keeps every temporary at (A, B), never (A, B, m).
    for k in range(Fa.shape[1]):
        a, b = Fa[:, k, None], Fb[None, :, k]
        le = le & (a <= b)
        lt = lt | (a < b)
    fa, fb = (va <= 0)[:, None], (vb <= 0)[None, :]
    infeasible_cmp = va[:, None] < vb[None, :]
    return jnp.where(fa, jnp.where(fb, le & lt, True), jnp.where(fb, False, infeasible_cmp))


def pack_bits(mask: jax.Array) -> jax.Array:
    """Pack a (32 W,) or (32 W, ...) bool array along axis 0 into (W, ...) uint32."""
    w = mask.shape[0] // 32
    bits = mask.reshape((w, 32) + mask.shape[1:]).astype(jnp.uint32)
    shifts = _SHIFTS.reshape((1, 32) + (1,) * (mask.ndim - 1))
    # Distinct bits never carry, so a sum is an OR.
    return jnp.sum(bits << shifts, axis=1, dtype=jnp.uint32)


def dominance_bits(
    F: jax.Array, violation: jax.Array, rows_per_pass: int | None = None
) -> jax.Array:
    """Bit-packed constrained-domination matrix.

    Args:
      F: (M, m) objectives.
      violation: (M,) sanitised violation (see :func:`sanitize_violation`).
      rows_per_pass: build at most this many dominating rows (a multiple of 32) per pass of a
        ``lax.map``; ``None`` builds all in one fused pass.
    Returns:
      D: (ceil(M / 32), M) uint32; bit ``b`` of ``D[w, j]`` is set iff row ``32 w + b``
      dominates row ``j``.
    """
    M = F.shape[0]
    W = -(-M // 32)
    pad = W * 32 - M
    # Padding rows are infeasible with infinite violation: they dominate nothing.
    Fp = jnp.pad(F, ((0, pad), (0, 0)))
    vp = jnp.pad(violation, (0, pad), constant_values=jnp.inf)
    if rows_per_pass is None or rows_per_pass >= W * 32:
        return pack_bits(constrained_dominates(Fp, vp, F, violation))
    wpp = max(1, rows_per_pass // 32)
    n_pass = -(-W // wpp)
    extra = n_pass * wpp * 32 - W * 32
    Fp = jnp.pad(Fp, ((0, extra), (0, 0))).reshape(n_pass, wpp * 32, -1)
    vp = jnp.pad(vp, (0, extra), constant_values=jnp.inf).reshape(n_pass, wpp * 32)
    D = lax.map(lambda fv: pack_bits(constrained_dominates(fv[0], fv[1], F, violation)), (Fp, vp))
    return D.reshape(n_pass * wpp, M)[:W]


def non_dominated_rank(
    F: jax.Array,
    violation: jax.Array,
    n_stop: int | jax.Array | None = None,
    *,
    unroll: int = 2,
    rows_per_pass: int | None = None,
) -> jax.Array:
    """Front index of every row under constrained domination (0 = non-dominated).

    Args:
      F: (M, m) objectives.
      violation: (M,) violation; it is sanitised here.
      n_stop: stop once at least this many rows are ranked (whole fronts only); ``None`` ranks
        all rows. May be traced.
      unroll: fronts peeled per ``while_loop`` iteration (fewer loop-condition round trips on GPU;
        surplus peels of an exhausted set are no-ops).
      rows_per_pass: see :func:`dominance_bits`.
    Returns:
      (M,) int32 ranks; rows left unranked because of ``n_stop`` get :data:`UNRANKED`.
    """
    M = F.shape[0]
    v = sanitize_violation(F, violation)
    D = dominance_bits(F, v, rows_per_pass)
    W = D.shape[0]
    count = jnp.sum(lax.population_count(D), axis=0, dtype=jnp.int32)
    target = M if n_stop is None else jnp.minimum(n_stop, M)

    def peel(carry):
        rank, count, k, n_done = carry
        front = (count == 0) & (rank == UNRANKED)
        fbits = pack_bits(jnp.pad(front, (0, W * 32 - M)))
        count = count - jnp.sum(lax.population_count(D & fbits[:, None]), axis=0, dtype=jnp.int32)
        rank = jnp.where(front, k, rank)
        return rank, count, k + 1, n_done + jnp.sum(front, dtype=jnp.int32)

    def body(carry):
        for _ in range(unroll):
            carry = peel(carry)
        return carry

    def cond(carry):
        # Dominance is a strict partial order, so every peel ranks >= 1 row: this terminates.
        return carry[3] < target

    init = (jnp.full(M, UNRANKED, jnp.int32), count, jnp.int32(0), jnp.int32(0))
    return lax.while_loop(cond, body, init)[0]


def crowding_distance(F: jax.Array, rank: jax.Array) -> jax.Array:
    """NSGA-II crowding distance of every row within its front (pymoo's ``"cd"`` definition).

    Per objective, within a front sorted by that objective (ties by row index): boundary rows
    get ``inf``, interior rows ``(f_next - f_prev) / (f_max - f_min)``; an objective that is
    constant on the front contributes 0. The sum is divided by ``m``. Fronts of <= 2 rows get
    ``inf`` throughout. Rows with non-finite objectives get 0.

    Args:
      F: (M, m) objectives.
      rank: (M,) int front index (rows of equal rank form one front).
    Returns:
      (M,) crowding distance (dimensionless), same float dtype as ``F``.
    """
    M, m = F.shape
    finite = jnp.all(jnp.isfinite(F), axis=1)
    Fc = jnp.where(finite[:, None], F, 0)
    pos = jnp.arange(M)
    total = jnp.zeros(M, F.dtype)
    size = None
    for k in range(m):
        order = jnp.lexsort((Fc[:, k], rank))  # by rank, then objective, then index (stable)
        rs, fs = rank[order], Fc[order, k]
        # Segment bounds by running max/min of boundary positions (searchsorted's binary
        # search would be a sequential loop of tiny kernels on GPU).
        change = rs[1:] != rs[:-1]
        first = jnp.concatenate([jnp.ones(1, bool), change])
        last = jnp.concatenate([change, jnp.ones(1, bool)])
        start = lax.cummax(jnp.where(first, pos, 0), axis=0)
        end = lax.cummin(jnp.where(last, pos, M - 1), axis=0, reverse=True)
        norm = fs[end] - fs[start]
        prev = fs[jnp.maximum(pos - 1, 0)]
        nxt = fs[jnp.minimum(pos + 1, M - 1)]
        boundary = (pos == start) | (pos == end)
        safe = jnp.where(norm > 0, norm, 1)
        d = jnp.where(norm > 0, jnp.where(boundary, jnp.inf, (nxt - prev) / safe), 0)
        total = total.at[order].add(d)
        if size is None:
            size = jnp.zeros(M, jnp.int32).at[order].set(end - start + 1)
    cd = jnp.where(size <= 2, jnp.inf, total / m)
    return jnp.where(finite, cd, 0).astype(F.dtype)


def survival_order(rank: jax.Array, crowding: jax.Array) -> jax.Array:
    """Indices sorting rows best first: by rank ascending, then crowding descending, then index.

    Args:
      rank: (M,) int; crowding: (M,) float.
    Returns:
      (M,) int32 permutation.
    """
    return jnp.lexsort((-crowding, rank)).astype(jnp.int32)


def binary_tournament(
    key: jax.Array, rank: jax.Array, crowding: jax.Array, n_select: int
) -> jax.Array:
    """Crowded binary tournament: lower rank wins, then larger crowding, then a coin flip.

    Competitors are drawn from concatenated random permutations of the population, as pymoo
    does, so every individual enters about equally many tournaments.

    Args:
      key: PRNG key.
      rank: (N,) int; crowding: (N,) float.
      n_select: number of winners.
    Returns:
      (n_select,) int32 indices into the population.
    """
    N = rank.shape[0]
    n_cand = 2 * n_select
    n_perm = -(-n_cand // N)
    k_perm, k_tie = jax.random.split(key)
    # All permutations from one batched sort of random bits (jax.random.permutation would sort
    # twice per permutation); ties among the 32-bit keys merely fall back to index order.
    perms = jnp.argsort(jax.random.bits(k_perm, (n_perm, N)), axis=1)
    cand = perms.reshape(-1)[:n_cand].reshape(n_select, 2)
    a, b = cand[:, 0], cand[:, 1]
    ra, rb, ca, cb = rank[a], rank[b], crowding[a], crowding[b]
    a_wins = (ra < rb) | ((ra == rb) & (ca > cb))
    b_wins = (rb < ra) | ((ra == rb) & (cb > ca))
    coin = jax.random.bernoulli(k_tie, 0.5, (n_select,))
    return jnp.where(a_wins, a, jnp.where(b_wins, b, jnp.where(coin, a, b))).astype(jnp.int32)


def sbx_crossover(
    key: jax.Array,
    P1: jax.Array,
    P2: jax.Array,
    lower: jax.Array,
    upper: jax.Array,
    *,
    eta: float,
    prob: float,
    prob_var: float = 0.5,
    prob_bin: float = 0.5,
    eps: float = 1e-14,
) -> tuple[jax.Array, jax.Array]:
    """Simulated binary crossover with bounds, following pymoo's ``cross_sbx``.

    A pair is crossed with probability ``prob``; then each gene with ``prob_var`` unless the
    parents' genes are within ``eps`` or the gene's bounds coincide. Children are swapped per gene
    with probability ``prob_bin`` and clipped to the bounds.

    Args:
      key: PRNG key.
      P1, P2: (n, d) parents.
      lower, upper: (d,) bounds.
      eta: distribution index (larger = children closer to parents).
    Returns:
      (C1, C2): two (n, d) children.
    """
    n, d = P1.shape
    dt = P1.dtype
    k_pair, k_var, k_u, k_bin = jax.random.split(key, 4)
    do_pair = jax.random.uniform(k_pair, (n, 1), dt) < prob
    cross = (
        do_pair
        & (jax.random.uniform(k_var, (n, d), dt) < prob_var)
        & (jnp.abs(P1 - P2) > eps)
        & (lower < upper)[None, :]
    )
    sm = P1 < P2
    y1, y2 = jnp.where(sm, P1, P2), jnp.where(sm, P2, P1)
    delta = jnp.where(cross, y2 - y1, 1)  # the where keeps masked genes finite
    u = jax.random.uniform(k_u, (n, d), dt)
    expo = 1.0 / (eta + 1.0)

    def betaq(beta):
        alpha = 2.0 - beta ** -(eta + 1.0)
        return jnp.where(u <= 1.0 / alpha, (u * alpha) ** expo, (1.0 / (2.0 - u * alpha)) ** expo)

    c1 = 0.5 * ((y1 + y2) - betaq(1.0 + 2.0 * (y1 - lower) / delta) * delta)
    c2 = 0.5 * ((y1 + y2) + betaq(1.0 + 2.0 * (upper - y2) / delta) * delta)
    ch1, ch2 = jnp.where(sm, c1, c2), jnp.where(sm, c2, c1)
    swap = (jax.random.uniform(k_bin, (n, d), dt) < prob_bin) ^ (P1 > P2)
    ch1, ch2 = jnp.where(swap, ch2, ch1), jnp.where(swap, ch1, ch2)
    C1 = jnp.clip(jnp.where(cross, ch1, P1), lower, upper)
    C2 = jnp.clip(jnp.where(cross, ch2, P2), lower, upper)
    return C1, C2


def polynomial_mutation(
    key: jax.Array,
    X: jax.Array,
    lower: jax.Array,
    upper: jax.Array,
    *,
    eta: float,
    prob_var: float,
) -> jax.Array:
    """Bounded polynomial mutation (Deb's variant, as pymoo's ``mut_pm``).

    Args:
      key: PRNG key.
      X: (n, d) individuals inside the bounds.
      lower, upper: (d,) bounds.
      eta: distribution index; prob_var: per-gene mutation probability.
    Returns:
      (n, d) mutated individuals, inside the bounds.
    """
    dt = X.dtype
    k_mut, k_u = jax.random.split(key)
    mut = (jax.random.uniform(k_mut, X.shape, dt) < prob_var) & (lower < upper)[None, :]
    span = jnp.where(upper > lower, upper - lower, 1)
    d1 = (X - lower) / span
    d2 = (upper - X) / span
    u = jax.random.uniform(k_u, X.shape, dt)
    p = 1.0 / (eta + 1.0)
    val1 = 2.0 * u + (1.0 - 2.0 * u) * (1.0 - d1) ** (eta + 1.0)
    val2 = 2.0 * (1.0 - u) + 2.0 * (u - 0.5) * (1.0 - d2) ** (eta + 1.0)
    dq = jnp.where(u <= 0.5, val1**p - 1.0, 1.0 - val2**p)
    Y = jnp.clip(X + dq * span, lower, upper)
    return jnp.where(mut, Y, X)
