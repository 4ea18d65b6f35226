"""NSGA-II: operators against numpy references, run-level properties, and pymoo at equal budget."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from naogait_jax.optim import nsga2_ops as ops
from naogait_jax.optim.hypervolume import hypervolume_host
from naogait_jax.optim.nsga2 import (
    DEFAULT_PRESET,
    PYMOO_CONFIG,
    SEED_PRESET,
    NSGA2Config,
    NSGA2Result,
    NSGA2State,
    finalize_history,
    nsga2,
    nsga2_init,
    nsga2_run,
    nsga2_step,
)
from naogait_jax.optim.problems import get_problem

HV_REL_TOL_VS_PYMOO = 0.02  # mean hypervolume over seeds, ours vs pymoo (the brief's 2%)
CROWD_RTOL = 1e-5  # float32 crowding vs float64 numpy reference
HV_BACKEND_RTOL = 1e-5  # JAX float32 vs moocore float64 on the same fronts
PYMOO_SEEDS = (0, 1, 2)
PYMOO_POP, PYMOO_GENS = 100, 200

# ----------------------------------------------------------------------------- references


def _np_sanitize(F: np.ndarray, v: np.ndarray) -> np.ndarray:
    bad = np.isnan(v) | ~np.all(np.isfinite(F), axis=1)
    return np.where(bad, np.inf, np.maximum(v, 0))


def _np_dominates(fi, vi, fj, vj) -> bool:
    """Deb's constrained domination, one pair at a time (the specification)."""
    fea_i, fea_j = vi <= 0, vj <= 0
    if fea_i and not fea_j:
        return True
    if not fea_i and not fea_j:
        return bool(vi < vj)
    if fea_i and fea_j:
        return bool(np.all(fi <= fj) and np.any(fi < fj))
    return False


def _np_rank(F: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Brute-force front peeling."""
    v = _np_sanitize(F, v)
    n = len(v)
    D = np.array([[_np_dominates(F[i], v[i], F[j], v[j]) for j in range(n)] for i in range(n)])
    D = D.reshape(n, n)
    rank = np.full(n, -1)
    k = 0
    while (rank < 0).any():
        rem = rank < 0
        front = rem & ~(D[rem].any(axis=0))
        rank[front] = k
        k += 1
    return rank


def _np_crowding(F: np.ndarray, rank: np.ndarray) -> np.ndarray:
    """Crowding per front (pymoo 'cd'), ties in an objective broken by row index."""
    n, m = F.shape
    cd = np.zeros(n)
    for r in np.unique(rank):
        idx = np.flatnonzero(rank == r)
        if len(idx) <= 2:
            cd[idx] = np.inf
            continue
        tot = np.zeros(len(idx))
        for k in range(m):
            order = np.argsort(F[idx, k], kind="stable")
            f = F[idx[order], k]
            norm = f[-1] - f[0]
            if norm == 0:
                continue
            d = np.empty(len(idx))
            d[1:-1] = (f[2:] - f[:-2]) / norm
            d[0] = d[-1] = np.inf
            tot[order] += d
        cd[idx] = tot / m
    return cd


# ----------------------------------------------------------------------------- sorting

# n_stop may be traced, so varying it does not recompile.
_rank_jit = jax.jit(ops.non_dominated_rank, static_argnames=("unroll",))
_crowd_jit = jax.jit(ops.crowding_distance)
_dom_jit = jax.jit(ops.constrained_dominates)

# Few fixed shapes (each compiles once); 33 rows crosses a 32-bit word of the dominance bits.
_SHAPES = [(1, 2), (7, 1), (7, 3), (33, 2), (33, 3)]


@st.composite
def _populations(draw):
    n, m = draw(st.sampled_from(_SHAPES))
    # A coarse grid forces ties and duplicates; a few NaN/inf objectives and NaN violations.
    F = np.array(draw(st.lists(st.integers(0, 4), min_size=n * m, max_size=n * m)), float)
    F = F.reshape(n, m)
    v = np.array(
        draw(st.lists(st.sampled_from([0.0] * 5 + [0.5, 1.0, np.nan]), min_size=n, max_size=n))
    )
    n_bad = draw(st.integers(0, 2))
    for i in draw(st.lists(st.integers(0, n - 1), min_size=n_bad, max_size=n_bad)):
        F[i, draw(st.integers(0, m - 1))] = draw(st.sampled_from([np.nan, np.inf, -np.inf]))
    return F, v


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_populations(), st.sampled_from([1, 3]))
def test_rank_matches_bruteforce(pop, unroll) -> None:
    F, v = pop
    want = _np_rank(F, v)
    got = np.asarray(
        _rank_jit(jnp.asarray(F, jnp.float32), jnp.asarray(v, jnp.float32), unroll=unroll)
    )
    np.testing.assert_array_equal(got, want)


@settings(max_examples=25, deadline=None)
@given(_populations(), st.integers(1, 33))
def test_rank_early_stop(pop, n_stop) -> None:
    """Stopping at n_stop ranks whole fronts, at least n_stop rows, each correctly."""
    F, v = pop
    n_stop = min(n_stop, len(v))
    want = _np_rank(F, v)
    got = np.asarray(
        _rank_jit(jnp.asarray(F, jnp.float32), jnp.asarray(v, jnp.float32), n_stop=n_stop)
    )
    ranked = got != ops.UNRANKED
    assert ranked.sum() >= n_stop
    np.testing.assert_array_equal(got[ranked], want[ranked])
    if (~ranked).any():  # unranked rows lie in later fronts than every ranked one
        assert want[~ranked].min() > want[ranked].max()


def test_rank_chunked_dominance_bits_agree() -> None:
    rng = np.random.default_rng(0)
    F = jnp.asarray(rng.integers(0, 6, (100, 2)), jnp.float32)
    v = jnp.asarray(np.where(rng.random(100) < 0.2, rng.random(100), 0.0), jnp.float32)
    D_full = ops.dominance_bits(F, v)
    D_pass = jax.jit(ops.dominance_bits, static_argnums=2)(F, v, 64)
    np.testing.assert_array_equal(np.asarray(D_full), np.asarray(D_pass))


def test_constrained_domination_rules() -> None:
    F = jnp.asarray([[0.0, 0.0], [1.0, 1.0], [0.0, 1.0], [5.0, 5.0], [5.0, 5.0], [-9.0, -9.0]])
    v = jnp.asarray([0.0, 0.0, 0.0, 0.0, 0.0, 0.1])
    D = np.asarray(_dom_jit(F, v, F, v))
    assert D[0, 1] and D[0, 2] and D[2, 1]  # Pareto dominance among feasible
    assert not D[1, 0] and not D[3, 4] and not D[4, 3]  # equal points: neither
    assert not D.diagonal().any()  # irreflexive
    assert D[:5, 5].all() and not D[5, :5].any()  # any feasible beats an infeasible, even (-9,-9)
    # Among infeasible only the violation counts, never the objectives.
    Fi = jnp.asarray([[9.0, 9.0], [0.0, 0.0], [3.0, 3.0]])
    vi = jnp.asarray([0.1, 0.2, 0.2])
    Di = np.asarray(_dom_jit(Fi, vi, Fi, vi))
    assert Di[0, 1] and Di[0, 2] and not Di[1, 2] and not Di[2, 1] and not Di[1, 0]


@jax.jit
def _sort_pipeline(F, v):
    rank = ops.non_dominated_rank(F, v)
    return ops.sanitize_violation(F, v), rank, ops.crowding_distance(F, rank)


def test_nan_handling_in_sort() -> None:
    F = np.array([[0.0, 0.0], [np.nan, -1.0], [1.0, 1.0], [0.0, -np.inf], [2.0, 2.0]])
    v = np.array([0.0, 0.0, np.nan, 0.0, 5.0])
    vs, rank, cd = (np.asarray(a) for a in _sort_pipeline(F, v))
    np.testing.assert_array_equal(vs, [0.0, np.inf, np.inf, np.inf, 5.0])
    np.testing.assert_array_equal(rank, [0, 2, 2, 2, 1])
    assert not np.isnan(cd).any() and (cd[[1, 3]] == 0).all()  # non-finite rows: 0


# ----------------------------------------------------------------------------- crowding


@pytest.mark.parametrize("m", [1, 2, 3])
def test_crowding_matches_numpy(m: int) -> None:
    rng = np.random.default_rng(m)
    for grid in (False, True):
        F = rng.integers(0, 5, (64, m)).astype(float) if grid else rng.random((64, m))
        rank = rng.integers(0, 6, 64)
        got = np.asarray(_crowd_jit(jnp.asarray(F, jnp.float32), jnp.asarray(rank)))
        want = _np_crowding(F.astype(np.float32).astype(float), rank)
        np.testing.assert_allclose(got, want, rtol=CROWD_RTOL)


def test_crowding_matches_pymoo() -> None:
    from pymoo.operators.survival.rank_and_crowding.metrics import calc_crowding_distance

    F = np.random.default_rng(5).random((40, 3))
    got = np.asarray(_crowd_jit(jnp.asarray(F, jnp.float32), jnp.zeros(40, jnp.int32)))
    np.testing.assert_allclose(got, calc_crowding_distance(F), rtol=CROWD_RTOL)


def test_survival_order_and_tournament() -> None:
    rank = jnp.asarray([1, 0, 0, 2, 1, 1])
    crowd = jnp.asarray([0.5, 0.1, jnp.inf, 9.0, 0.7, 0.2])
    order = np.asarray(jax.jit(ops.survival_order)(rank, crowd))
    np.testing.assert_array_equal(order, [2, 1, 4, 0, 5, 3])
    # With an even population no tournament pits an individual against itself, so the worst
    # never wins; the best wins every tournament it enters (about a third of them).
    tourn = jax.jit(ops.binary_tournament, static_argnums=3)
    win = np.asarray(tourn(jax.random.key(0), rank, crowd, 1000))
    assert 3 not in win and set(win) <= set(range(6))
    assert (win == 2).mean() > 0.2


# ----------------------------------------------------------------------------- variation


@jax.jit
def _variation_case(k):
    lo, up = jnp.asarray([-1.0, 0.0, 2.0, 5.0]), jnp.asarray([1.0, 1e-3, 3.0, 5.0 + 1e-6])
    P = jax.random.uniform(k, (500, 4), minval=lo, maxval=up)
    C1, C2 = ops.sbx_crossover(k, P[:250], P[250:], lo, up, eta=15.0, prob=1.0)
    M = ops.polynomial_mutation(k, jnp.concatenate([C1, C2]), lo, up, eta=20.0, prob_var=1.0)
    D1, D2 = ops.sbx_crossover(k, P[:250], P[250:], lo, up, eta=15.0, prob=0.0)
    M0 = ops.polynomial_mutation(k, P, lo, up, eta=20.0, prob_var=0.0)
    return lo, up, P, C1, C2, M, D1, D2, M0


def test_sbx_and_pm_bounds_and_identities() -> None:
    lo, up, P, C1, C2, M, D1, D2, M0 = (np.asarray(a) for a in _variation_case(jax.random.key(3)))
    for X in (C1, C2, M):
        assert np.all((X >= lo) & (X <= up))
    assert np.any(C1 != P[:250]) and np.any(M != np.concatenate([C1, C2]))
    # Crossover keeps the pair's spread on average: children are about as far apart as parents.
    ratio = np.abs(C1 - C2).mean() / np.abs(P[:250] - P[250:]).mean()
    assert 0.5 < ratio < 1.5
    # Probability 0: identity.
    np.testing.assert_array_equal(D1, P[:250])
    np.testing.assert_array_equal(D2, P[250:])
    np.testing.assert_array_equal(M0, P)


# ----------------------------------------------------------------------------- runs

_SMALL = get_problem("zdt1", n_var=5)
_SMALL_REF = _SMALL.ref_point
# Most run tests share one (fn, pop, generations, config) so that they share compiled programs:
# each distinct combination costs seconds of XLA compile time on a small CPU.
_POP, _GENS, _CHUNK = 16, 8, 4
_TRACES: list[tuple[int, ...]] = []


def _counted_zdt1(X):
    _TRACES.append(X.shape)  # runs only while JAX traces the function
    return _SMALL.fn(X)


def _run(**kw) -> NSGA2Result:
    args = dict(pop_size=_POP, generations=_GENS, key=jax.random.key(1), ref_point=_SMALL_REF)
    args.update(kw)
    return nsga2(_counted_zdt1, _SMALL.lower, _SMALL.upper, **args)


def _assert_trees_equal(a, b) -> None:
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_result_fields_and_determinism() -> None:
    r1, r2, r3 = _run(), _run(), _run(key=jax.random.key(2))
    assert isinstance(r1, NSGA2Result) and isinstance(r1.state, NSGA2State)
    _assert_trees_equal(r1.state, r2.state)
    for k in r1.history:
        np.testing.assert_array_equal(r1.history[k], r2.history[k])
    assert not np.array_equal(np.asarray(r1.X), np.asarray(r3.X))
    assert r1.X.shape == (_POP, 5) and r1.F.shape == (_POP, 2) and r1.rank.shape == (_POP,)
    assert r1.X.dtype == jnp.float32
    h = r1.history
    assert set(h) == {"hypervolume", "feasible_fraction", "best", "min_violation", "n_evals"}
    assert h["hypervolume"].shape == (_GENS,) and h["best"].shape == (_GENS, 2)
    np.testing.assert_array_equal(h["n_evals"], _POP + _POP * np.arange(1, _GENS + 1))
    assert int(r1.state.generation) == _GENS
    # The compacted front is the feasible rank-0 rows; its volume is the last history entry.
    mask = np.asarray(r1.pareto_mask)
    np.testing.assert_array_equal(r1.pareto_F, np.asarray(r1.F)[mask])
    assert r1.pareto_X.shape == (mask.sum(), 5)
    assert h["hypervolume"][-1] == pytest.approx(
        hypervolume_host(r1.pareto_F, _SMALL_REF), rel=HV_BACKEND_RTOL
    )
    np.testing.assert_allclose(h["best"][-1], np.asarray(r1.F).min(axis=0))


def test_compiles_once() -> None:
    _run()
    n_first = len(_TRACES)
    assert n_first > 0
    _run(key=jax.random.key(5))
    r = _run(key=jax.random.key(6), ref_point=_SMALL_REF * 2)  # ref point is traced, not static
    assert len(_TRACES) == n_first, "a second call with the same shapes retraced fn"
    assert int(r.state.generation) == _GENS


@pytest.mark.slow
def test_chunked_run_equals_single_run_bitwise() -> None:
    cfg, key, fn = NSGA2Config(), jax.random.key(7), _counted_zdt1
    lo, up = _SMALL.lower, _SMALL.upper
    s0 = nsga2_init(jax.random.key(0), fn, lo, up, _POP, cfg)
    whole, m_whole = nsga2_run(s0, key, fn, lo, up, cfg, _GENS, _SMALL_REF)
    s, parts = s0, []
    for _ in range(_GENS // _CHUNK):
        s, m = nsga2_run(s, key, fn, lo, up, cfg, _CHUNK, _SMALL_REF)
        parts.append(m)
    _assert_trees_equal(whole, s)
    for k in m_whole:
        np.testing.assert_array_equal(
            np.asarray(m_whole[k]), np.concatenate([np.asarray(p[k]) for p in parts])
        )
    # nsga2_step is exactly one scan step.
    s4 = s0
    for _ in range(_CHUNK):
        s4, _ = nsga2_step(key, s4, fn, lo, up, cfg, _SMALL_REF)
    _assert_trees_equal(s4, nsga2_run(s0, key, fn, lo, up, cfg, _CHUNK, _SMALL_REF)[0])


@pytest.mark.slow
def test_separate_fn_equals_scan_bitwise() -> None:
    """fn compiled as its own program (one shape for the initial population and the padded
    children) gives the scan's run: TNK rounds the same at any batch size. The seed preset's
    gap exercises the padding (15 children padded to the population's 16 rows)."""
    tnk = get_problem("tnk")
    cfg, key = SEED_PRESET.config, jax.random.key(5)
    lo, up = tnk.lower, tnk.upper
    ref = jnp.array([1.5, 1.5])
    runs = []
    for separate in (False, True):
        s = nsga2_init(jax.random.key(1), tnk.fn, lo, up, _POP, cfg, separate_fn=separate)
        s, m = nsga2_run(s, key, tnk.fn, lo, up, cfg, _GENS, ref, separate_fn=separate)
        empty = nsga2_run(s, key, tnk.fn, lo, up, cfg, 0, ref, separate_fn=separate)[1]
        runs.append((s, m, empty))
    (a, ma, ea), (b, mb, eb) = runs
    _assert_trees_equal(a, b)
    for k in ma:
        np.testing.assert_array_equal(np.asarray(ma[k]), np.asarray(mb[k]))
        assert np.shape(ea[k]) == np.shape(eb[k]) and np.shape(ea[k])[0] == 0
    assert int(b.n_evals) == _POP + 15 * _GENS  # padded rows are not counted


@pytest.mark.slow
def test_callback_chunks_do_not_change_result() -> None:
    seen = []

    def cb(state, hist):
        seen.append((int(state.generation), len(hist["n_evals"])))
        return None

    plain = _run()
    chunked = _run(callback=cb, callback_every=_CHUNK)
    assert seen == [(_CHUNK * (i + 1), _CHUNK) for i in range(_GENS // _CHUNK)]
    _assert_trees_equal(plain.state, chunked.state)
    for k in plain.history:
        np.testing.assert_array_equal(plain.history[k], chunked.history[k])
    stopped = _run(callback=lambda s, h: True, callback_every=_CHUNK)  # True stops the run
    assert int(stopped.state.generation) == _CHUNK
    assert stopped.history["n_evals"].shape == (_CHUNK,)


@pytest.mark.slow
def test_hv_host_backend_agrees_with_jax() -> None:
    r_jax = _run()  # "auto" is the JAX backend for 2 objectives
    r_host = _run(config=NSGA2Config(hv_backend="host"))
    _assert_trees_equal(r_jax.state, r_host.state)  # the backend never changes the search
    np.testing.assert_allclose(
        r_jax.history["hypervolume"],
        r_host.history["hypervolume"],
        rtol=HV_BACKEND_RTOL,
        atol=1e-7,
    )
    assert r_host.history["hypervolume"][-1] > 0


@pytest.mark.slow
def test_no_ref_point_history() -> None:
    """Without a reference point nsga2_run records no volume and finalize_history gives NaN."""
    s0 = nsga2_init(jax.random.key(0), _counted_zdt1, _SMALL.lower, _SMALL.upper, _POP)
    _, m = nsga2_run(
        s0, jax.random.key(0), _counted_zdt1, _SMALL.lower, _SMALL.upper, NSGA2Config(), _GENS
    )
    assert "hypervolume" not in m and "front_F" not in m
    h = finalize_history(m, None)
    assert np.isnan(h["hypervolume"]).all() and h["best"].shape == (_GENS, 2)


def test_default_ref_point_from_initial_population() -> None:
    r = _run(ref_point=None)
    assert r.ref_point.shape == (2,) and np.all(np.isfinite(r.ref_point))
    s0 = nsga2_init(
        jax.random.split(jax.random.key(1))[0], _counted_zdt1, _SMALL.lower, _SMALL.upper, _POP
    )
    assert np.all(r.ref_point >= np.asarray(s0.F).max(axis=0))
    assert r.history["hypervolume"][-1] > 0


def test_one_default_for_the_library_and_the_command_line() -> None:
    """`ng.nsga2(fn)` and `ng.hybrid(fn)` run the operators `run_ga.py` runs (the default
    preset), not pymoo's, which stay one name away."""
    import inspect

    from naogait_jax.app.settings import RunSettings

    assert inspect.signature(nsga2).parameters["config"].default == DEFAULT_PRESET.config
    assert NSGA2Config() == DEFAULT_PRESET.config == RunSettings().nsga2
    assert (PYMOO_CONFIG.eta_crossover, PYMOO_CONFIG.mutation_prob) == (15.0, None)
    assert (NSGA2Config().eta_crossover, NSGA2Config().mutation_prob) == (2.0, 1.0)


def test_seed_preset_generation_gap() -> None:
    assert SEED_PRESET.pop_size == 100 and SEED_PRESET.generations == 100
    c = SEED_PRESET.config
    assert (c.crossover_prob, c.mutation_prob, c.generation_gap) == (0.7, 0.01, 0.95)
    assert c.n_offspring(100) == 95 and c.n_offspring(10) == 10  # 9.5 rounds half up
    assert c.n_offspring(_POP) == 15
    assert NSGA2Config().n_offspring(7) == 7
    assert NSGA2Config(generation_gap=0.01).n_offspring(7) == 1
    r = _run(config=c)
    np.testing.assert_array_equal(r.history["n_evals"], _POP + 15 * np.arange(1, _GENS + 1))
    # (mu + lambda): the best parent always survives, so the front never gets worse in f1.
    assert np.all(np.diff(r.history["best"][:, 0]) <= 0)


def _hostile(X):
    """ZDT1 with a tiny feasible box (x0 >= 0.97, x1 <= 0.03), NaN objectives for
    0.4 < x0 < 0.5 and NaN violation for x2 > 0.95."""
    F, _ = _SMALL.fn(X)
    F = jnp.where(((X[:, 0] > 0.4) & (X[:, 0] < 0.5))[:, None], jnp.nan, F)
    v = jnp.maximum(0.97 - X[:, 0], 0.0) + jnp.maximum(X[:, 1] - 0.03, 0.0)
    return F, jnp.where(X[:, 2] > 0.95, jnp.nan, v)


@pytest.mark.slow
def test_infeasible_start_and_nan_rows() -> None:
    key = jax.random.key(5)
    s0 = nsga2_init(jax.random.split(key)[0], _hostile, _SMALL.lower, _SMALL.upper, _POP)
    assert not bool(jnp.any(s0.violation == 0)), "want an all-infeasible start"
    assert bool(jnp.any(jnp.isinf(s0.violation)))  # NaN rows are sanitised to +inf
    r = nsga2(
        _hostile,
        _SMALL.lower,
        _SMALL.upper,
        pop_size=_POP,
        generations=40,
        key=key,
        ref_point=np.array([2.0, 8.0]),
    )
    ff = r.history["feasible_fraction"]
    assert ff[0] < 1 and ff[-1] == 1.0
    assert np.all(np.isinf(r.history["best"][ff == 0]))  # no feasible point: best is inf
    assert np.all(np.isfinite(r.history["best"][ff > 0]))
    X = np.asarray(r.X)
    assert np.all(X[:, 0] >= 0.97) and np.all(X[:, 1] <= 0.03) and np.all(X[:, 2] <= 0.95)
    assert np.all(np.isfinite(np.asarray(r.F))) and np.all(np.asarray(r.violation) == 0)
    assert np.all(np.isfinite(r.history["hypervolume"]))


# ----------------------------------------------------------------------------- bad input


def _bad_shape_fn(X):
    return jnp.zeros((X.shape[0], 2)), jnp.zeros((X.shape[0], 1))


def _bad_rows_fn(X):
    return jnp.zeros((3, 2)), jnp.zeros(3)


def _raising_fn(X):
    raise RuntimeError("boom")


class _Unhashable:
    __hash__ = None

    def __call__(self, X):
        return _SMALL.fn(X)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(lower=np.ones(5)), "lower < upper"),
        (dict(lower=np.array([0, 0, np.nan, 0, 0.0])), "finite"),
        (dict(upper=np.full(5, np.inf)), "finite"),
        (dict(lower=np.zeros(4)), r"\(d,\)"),
        (dict(pop_size=3), "pop_size"),
        (dict(pop_size=10.0), "pop_size"),
        (dict(generations=-1), "generations"),
        (dict(fn=_bad_shape_fn), "violation must have shape"),
        (dict(fn=_bad_rows_fn), "F must have shape"),
        (dict(fn=_raising_fn), "fn failed"),
        (dict(fn=_Unhashable()), "hashable"),
        (dict(config=NSGA2Config(crossover_prob=1.5)), "crossover_prob"),
        (dict(config=NSGA2Config(generation_gap=0.0)), "generation_gap"),
        (dict(config=NSGA2Config(hv_backend="gpu")), "hv_backend"),
        (dict(ref_point=np.ones(3)), "ref_point"),
    ],
)
def test_bad_input_raises_before_compiling(kwargs, match) -> None:
    args = dict(
        fn=_SMALL.fn,
        lower=_SMALL.lower,
        upper=_SMALL.upper,
        pop_size=10,
        generations=2,
        key=jax.random.key(0),
    )
    args.update(kwargs)
    fn, lo, up = args.pop("fn"), args.pop("lower"), args.pop("upper")
    with pytest.raises(ValueError, match=match):
        nsga2(fn, lo, up, **args)


# ----------------------------------------------------------------------------- x64


@pytest.mark.slow
def test_runs_under_x64() -> None:
    code = textwrap.dedent(
        """
        import jax, jax.numpy as jnp, numpy as np
        from naogait_jax.optim.nsga2 import nsga2
        from naogait_jax.optim.problems import get_problem
        p = get_problem("zdt1", n_var=5)
        r = nsga2(p.fn, p.lower, p.upper, pop_size=12, generations=4, key=jax.random.key(0),
                  ref_point=p.ref_point)
        assert r.X.dtype == jnp.float64 and r.F.dtype == jnp.float64, (r.X.dtype, r.F.dtype)
        assert np.all(np.isfinite(r.history["hypervolume"]))
        print("ok")
        """
    )
    env = {**os.environ, "JAX_ENABLE_X64": "1", "JAX_PLATFORMS": "cpu"}
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=240
    )
    assert out.returncode == 0 and "ok" in out.stdout, out.stderr[-2000:]


# ----------------------------------------------------------------------------- vs pymoo


def _pymoo_hv(name: str, n_var: int, seed: int, ref: np.ndarray) -> float:
    from pymoo.algorithms.moo.nsga2 import NSGA2
    from pymoo.optimize import minimize
    from pymoo.problems import get_problem as pymoo_problem

    problem = pymoo_problem(name) if name in ("tnk", "bnh") else pymoo_problem(name, n_var=n_var)
    # Same evaluation budget as ours: the initial population plus PYMOO_GENS offspring batches.
    res = minimize(
        problem,
        NSGA2(pop_size=PYMOO_POP),
        ("n_eval", PYMOO_POP * (PYMOO_GENS + 1)),
        seed=seed,
        verbose=False,
    )
    pop = res.algorithm.pop
    return hypervolume_host(pop.get("F"), ref, violation=pop.get("CV")[:, 0])


@pytest.mark.slow
@pytest.mark.parametrize("name", ["zdt1", "zdt2", "zdt3", "tnk"])
def test_hypervolume_matches_pymoo(name: str) -> None:
    p = get_problem(name)
    ours, theirs = [], []
    for seed in PYMOO_SEEDS:
        r = nsga2(
            p.fn,
            p.lower,
            p.upper,
            pop_size=PYMOO_POP,
            generations=PYMOO_GENS,
            key=jax.random.key(seed),
            config=PYMOO_CONFIG,  # pymoo's operators: the same algorithm, not our tuning
            ref_point=p.ref_point,
        )
        ours.append(hypervolume_host(np.asarray(r.F), p.ref_point, np.asarray(r.violation)))
        assert r.history["hypervolume"][-1] == pytest.approx(ours[-1], rel=HV_BACKEND_RTOL)
        theirs.append(_pymoo_hv(name, len(p.lower), seed, p.ref_point))
    mo, mt = float(np.mean(ours)), float(np.mean(theirs))
    assert abs(mo - mt) <= HV_REL_TOL_VS_PYMOO * mt, (name, ours, theirs)
