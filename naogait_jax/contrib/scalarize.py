"""Run a jaxpr of small arrays as scalar lanes: every array element becomes one (B,) value.

A GPU kernel language such as Pallas on Triton computes on blocks whose sizes are powers of
two, with no gathers, stacks of three or nested loops over small arrays. The gait pipeline is
written with small arrays of 2, 3, 12 or 13 entries per sample. `run_lanes` bridges the two:
it walks the jaxpr of a function for one gait, holds each of its arrays as a NumPy object
array of elements, and emits one elementwise operation on (B,) values (B gaits, one a lane) per
element and operation. Data movement (slices, reshapes, stacks, constant-index gathers and
scatters) is resolved while tracing and costs nothing; a lookup by a traced index becomes a
chain of selects; reductions become sums of elements; short scans are unrolled and long ones
(the loop over a walk's samples) stay loops. Elements that are known constants are folded on
the host, so only the gait-dependent arithmetic is emitted.

The operations emitted are the jaxpr's own, applied to (B,) values in the same order, so the
result equals the jaxpr's under `vmap` to float rounding of the reductions' order (tests check
it against `naogait_jax.evaluate`).
"""

from __future__ import annotations

import itertools
from collections import Counter
from collections.abc import Callable, Iterator, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from jax.extend.core import Literal

Array = jnp.ndarray

# Loops up to this many iterations are unrolled; longer ones stay loops (`lax.fori_loop`).
UNROLL_MAX = 16

# Pure data movement: which input element each output element is depends on static
# parameters (and constant indices) alone, so it is found by applying the primitive to the
# elements' positions.
_MOVES = {
    "broadcast_in_dim",
    "concatenate",
    "copy",
    "copy_p",
    "expand_dims",
    "pad",
    "reshape",
    "rev",
    "slice",
    "split",
    "squeeze",
    "stack",
    "unstack",
    "transpose",
    "gather",
    "dynamic_slice",
    "scatter",
}
# Operands of the moves above that are indices, not data.
_INDEX_OPERANDS = {"gather": (1,), "dynamic_slice": None, "scatter": (1,)}
_REDUCERS = {
    "reduce_sum": lax.add_p,
    "reduce_max": lax.max_p,
    "reduce_min": lax.min_p,
    "reduce_or": lax.or_p,
    "reduce_and": lax.and_p,
}
_ALIASES = {"add_any": lax.add_p}
# Primitives that act element by element. Named, not inferred from shapes: sort, cumprod or a
# square dot_general keep their operand's shape too, and run element by element they would
# give silently wrong lanes.
_ELEMENTWISE = frozenset(
    """abs acos acosh add add_any and asin asinh atan atan2 atanh bitcast_convert_type cbrt
    ceil clamp clz convert_element_type copysign cos cosh digamma div eq erf erf_inv erfc exp
    exp2 expm1 floor ge gt integer_pow is_finite le lgamma log log1p logistic lt max min mul
    ne neg nextafter not or population_count pow reduce_precision rem round rsqrt select_n
    shift_left shift_right_arithmetic shift_right_logical sign sin sinh sqrt square sub tan
    tanh xor""".split()
)


class _Lane:
    """A traced (B,) value held as an element (NumPy never looks inside it)."""

    __slots__ = ("v",)

    def __init__(self, v: Array):
        self.v = v


class _Lanes:
    """The lane width and how constants become lanes."""

    def __init__(self, width: int):
        self.width = width
        self._splats = {}  # one (width,) value per constant, within one trace

    def lift(self, e, dtype) -> Array:
        """An element as a (width,) value."""
        if isinstance(e, _Lane):
            return e.v
        c = np.asarray(e, dtype)
        key = (c.dtype.str, c.tobytes())
        if key not in self._splats:
            self._splats[key] = jnp.full((self.width,), c)
        return self._splats[key]


def _const(e) -> bool:
    return not isinstance(e, _Lane)


def _const_elements(value) -> np.ndarray:
    v = np.asarray(value)
    out = np.empty(v.shape, object)
    for idx in np.ndindex(v.shape):
        out[idx] = v[idx]  # NumPy scalars keep the dtype
    return out


def _apply(lanes: _Lanes, prim, params, operands, dtypes):
    """One elementwise primitive on elements: folded on the host if all are constants."""
    if all(_const(e) for e in operands):
        with jax.ensure_compile_time_eval():  # under an outer trace, too
            out = prim.bind(
                *(np.asarray(e, d) for e, d in zip(operands, dtypes, strict=True)), **params
            )
        return np.asarray(out)[()]
    return _Lane(
        prim.bind(*(lanes.lift(e, d) for e, d in zip(operands, dtypes, strict=True)), **params)
    )


def _elementwise(lanes, eqn, ins):
    prim = _ALIASES.get(eqn.primitive.name, eqn.primitive)
    shape = eqn.outvars[0].aval.shape
    dtypes = [v.aval.dtype for v in eqn.invars]
    ins = [np.broadcast_to(a, shape) for a in ins]
    out = np.empty(shape, object)
    for idx in np.ndindex(shape):
        out[idx] = _apply(lanes, prim, eqn.params, [a[idx] for a in ins], dtypes)
    return [out]


def _move(eqn, ins):
    """Data movement, resolved on positions: each data operand's elements are numbered, the
    primitive moves the numbers, and the output takes the elements they name."""
    name = eqn.primitive.name
    index_ops = _INDEX_OPERANDS.get(name, ())
    if index_ops is None:  # dynamic_slice: every operand after the first is an index
        index_ops = tuple(range(1, len(ins)))
    pool, args, offset = [], [], 0
    for i, a in enumerate(ins):
        if i in index_ops:
            if not all(_const(e) for e in a.flat):
                return None  # a traced index: not a move
            args.append(np.asarray([e for e in a.flat], eqn.invars[i].aval.dtype).reshape(a.shape))
        else:
            args.append(np.arange(offset, offset + a.size, dtype=np.int32).reshape(a.shape))
            pool.extend(a.flat)
            offset += a.size
    with jax.ensure_compile_time_eval():
        moved = eqn.primitive.bind(*args, **eqn.params)
    outs = []
    for pos in moved if eqn.primitive.multiple_results else [moved]:  # split, unstack: several
        pos = np.asarray(pos)
        out = np.empty(pos.shape, object)
        for idx in np.ndindex(pos.shape):
            out[idx] = pool[int(pos[idx])]
        outs.append(out)
    return outs


def _dynamic_slice(lanes, eqn, ins):
    """`dynamic_slice` at traced start indices: a select over every start it may take."""
    operand, starts = ins[0], ins[1:]
    sizes = eqn.params["slice_sizes"]
    idx_dtype = eqn.invars[1].aval.dtype
    choices = []  # per dimension: [(start, condition or None)]
    for d, (s, size) in enumerate(zip(starts, sizes, strict=True)):
        s = s[()]
        hi = operand.shape[d] - size
        if _const(s):
            choices.append([(int(np.clip(s, 0, hi)), None)])
            continue
        s = lax.clamp(jnp.asarray(0, idx_dtype), s.v, jnp.asarray(hi, idx_dtype))
        choices.append([(k, s == k) for k in range(hi + 1)])
    dtype = eqn.outvars[0].aval.dtype
    out = None
    for combo in itertools.product(*choices):
        window = operand[tuple(slice(k, k + n) for (k, _), n in zip(combo, sizes, strict=True))]
        conds = [c for _, c in combo if c is not None]
        if out is None:  # the first start is the fallback of the select chain
            out = window.copy()
            continue
        cond = conds[0]
        for c in conds[1:]:
            cond = cond & c
        for idx in np.ndindex(window.shape):
            a, b = window[idx], out[idx]
            if a is b:
                continue
            out[idx] = _Lane(lax.select(cond, lanes.lift(a, dtype), lanes.lift(b, dtype)))
    return [out]


def _reduce(lanes, eqn, ins):
    prim = _REDUCERS[eqn.primitive.name]
    x = ins[0]
    axes = tuple(eqn.params["axes"])
    dtype = eqn.outvars[0].aval.dtype
    keep = [d for d in range(x.ndim) if d not in axes]
    x = np.transpose(x, keep + list(axes)).reshape([x.shape[d] for d in keep] + [-1])
    out = np.empty(x.shape[:-1], object)
    for idx in np.ndindex(out.shape):
        row = x[idx]
        if row.size == 0:  # the reduction's identity
            with jax.ensure_compile_time_eval():
                empty = np.zeros((0,), eqn.invars[0].aval.dtype)
                out[idx] = np.asarray(eqn.primitive.bind(empty, **{**eqn.params, "axes": (0,)}))[()]
            continue
        acc = row[0]
        for e in row[1:]:
            acc = _apply(lanes, prim, {}, [acc, e], [dtype, dtype])
        out[idx] = acc
    return [out]


def _cumulative(lanes, eqn, ins):
    x = np.moveaxis(ins[0], eqn.params["axis"], 0)
    dtype = eqn.outvars[0].aval.dtype
    order = range(x.shape[0] - 1, -1, -1) if eqn.params.get("reverse") else range(x.shape[0])
    out = np.empty_like(x)
    acc = None
    for i in order:
        acc = x[i, ...] if acc is None else _elementwise_add(lanes, acc, x[i, ...], dtype)
        out[i, ...] = acc
    return [np.moveaxis(out, 0, eqn.params["axis"])]


def _elementwise_add(lanes, a, b, dtype):
    out = np.empty(a.shape, object)
    for idx in np.ndindex(a.shape):
        out[idx] = _apply(lanes, lax.add_p, {}, [a[idx], b[idx]], [dtype, dtype])
    return out


def _iota(_lanes, eqn, _ins):
    with jax.ensure_compile_time_eval():
        return [_const_elements(eqn.primitive.bind(**eqn.params))]


def _scan_counts(eqn) -> tuple[int, int]:
    """A scan's (constants, carry) operand counts.

    Taken from its parameters where jax names them (`num_consts`, `num_carry`); otherwise
    (versions that name them differently) from the types alone: the carry goes in and comes
    out of the body with one type, and the per-step inputs and outputs are the body's with a
    leading axis of the scan's length. An operand has one of those two types, never both (their
    ranks differ), so the split is where the operands stop keeping the body's types.
    """
    p = eqn.params
    if "num_consts" in p and "num_carry" in p:
        return p["num_consts"], p["num_carry"]
    body, length = p["jaxpr"].jaxpr, p["length"]
    b_in = [v.aval for v in body.invars]
    b_out = [v.aval for v in body.outvars]
    e_in = [v.aval for v in eqn.invars]
    e_out = [v.aval for v in eqn.outvars]

    def same(a, b):
        return a.shape == b.shape and a.dtype == b.dtype

    def stacked(a, b):  # a is b with a leading axis of the scan's length
        return a.shape == (length, *b.shape) and a.dtype == b.dtype

    def n_same(es, bs):  # how many leading operands keep the body's type
        return next(
            (i for i, (e, b) in enumerate(zip(es, bs, strict=True)) if not same(e, b)), len(es)
        )

    fits = len(b_in) == len(e_in) and len(b_out) == len(e_out)
    k, n_carry = (n_same(e_in, b_in), n_same(e_out, b_out)) if fits else (0, 0)
    n_consts = k - n_carry  # k: constants and carry
    if not (
        fits
        and n_consts >= 0
        and all(map(same, b_out[:n_carry], b_in[n_consts:k]))
        and all(map(stacked, e_in[k:], b_in[k:]))
        and all(map(stacked, e_out[n_carry:], b_out[n_carry:]))
    ):
        raise NotImplementedError(
            f"run_lanes: this jax's scan parameters ({sorted(p)}) do not say its operands' split"
        )
    return n_consts, n_carry


def _scan(lanes, eqn, ins):
    p = eqn.params
    body, length = p["jaxpr"], p["length"]
    n_consts, n_carry = _scan_counts(eqn)
    consts, carry, xs = (
        ins[:n_consts],
        ins[n_consts : n_consts + n_carry],
        ins[n_consts + n_carry :],
    )
    reverse = p.get("reverse", False)
    if reverse and length > UNROLL_MAX:
        raise NotImplementedError("run_lanes: a long reversed scan")
    if length <= UNROLL_MAX:
        ys_steps = []
        order = range(length - 1, -1, -1) if reverse else range(length)
        for i in order:
            outs = _run(lanes, body.jaxpr, body.consts, [*consts, *carry, *(x[i] for x in xs)])
            carry, ys = outs[:n_carry], outs[n_carry:]
            ys_steps.append(ys)
        if reverse:
            ys_steps.reverse()
        n_ys = len(eqn.outvars) - n_carry
        ys = [np.stack([step[k] for step in ys_steps]) for k in range(n_ys)]
        return [*carry, *ys]
    if xs or len(eqn.outvars) > n_carry:
        raise NotImplementedError("run_lanes: a long scan with inputs or outputs per step")
    # A long loop: its carry becomes lanes (a loop's state has one type), its body is run on
    # the lanes of each iteration.
    avals = [v.aval for v in eqn.invars[n_consts : n_consts + n_carry]]
    shapes = [a.shape for a in avals]
    flat0 = [lanes.lift(e, a.dtype) for c, a in zip(carry, avals, strict=True) for e in c.flat]

    def unflatten(flat):
        out, i = [], 0
        for s in shapes:
            n = int(np.prod(s, dtype=int))
            arr = np.empty(n, object)
            for j in range(n):  # one by one: NumPy would try to convert a list of tracers
                arr[j] = _Lane(flat[i + j])
            out.append(arr.reshape(s))
            i += n
        return out

    def step(_, flat):
        inner = _Lanes(lanes.width)  # the body's own constants: values of its trace
        outs = _run(inner, body.jaxpr, body.consts, [*consts, *unflatten(flat)])
        return [inner.lift(e, a.dtype) for c, a in zip(outs, avals, strict=True) for e in c.flat]

    return unflatten(lax.fori_loop(0, length, step, flat0))


def _call(lanes, eqn, ins):
    closed = eqn.params.get("jaxpr") or eqn.params.get("call_jaxpr")
    return _run(lanes, closed.jaxpr, closed.consts, ins)


_CALLS = {"jit", "pjit", "closed_call", "core_call", "custom_jvp_call", "custom_vjp_call"}


def _broadcasts(eqn) -> bool:
    """Whether an equation's operands broadcast to its one output (an elementwise one)."""
    shape = eqn.outvars[0].aval.shape
    try:
        return np.broadcast_shapes(shape, *(v.aval.shape for v in eqn.invars)) == shape
    except ValueError:
        return False


def _needed(jaxpr) -> list[bool]:
    """Which equations the outputs need (the jaxpr's effects are none here)."""
    live = {v for v in jaxpr.outvars if not isinstance(v, Literal)}
    keep = [False] * len(jaxpr.eqns)
    for i in range(len(jaxpr.eqns) - 1, -1, -1):
        eqn = jaxpr.eqns[i]
        if any(v in live for v in eqn.outvars):
            keep[i] = True
            live.update(v for v in eqn.invars if not isinstance(v, Literal))
    return keep


def _moved(lanes, eqn, ins):
    outs = _move(eqn, ins)
    if outs is None and eqn.primitive.name == "dynamic_slice":
        outs = _dynamic_slice(lanes, eqn, ins)
    elif outs is None:
        raise NotImplementedError(f"run_lanes: {eqn.primitive.name} at a traced index")
    return outs


_NAMED_RULES = {"cumsum": _cumulative, "iota": _iota, "scan": _scan}


def _rule(eqn) -> Callable | None:
    """The rule that runs an equation on lanes, rule(lanes, eqn, ins) -> outs; None if none."""
    name = eqn.primitive.name
    if name in _MOVES:
        return _moved
    if name in _REDUCERS:
        return _reduce
    if name in _CALLS:
        return _call
    rule = _NAMED_RULES.get(name)
    if rule is None and name in _ELEMENTWISE and len(eqn.outvars) == 1 and _broadcasts(eqn):
        return _elementwise
    return rule


def _equations(jaxpr) -> Iterator:
    """Every equation of a Jaxpr, those of its inner jaxprs (loop bodies, calls) too."""
    for eqn in jaxpr.eqns:
        yield eqn
        for v in eqn.params.values():
            inner = getattr(v, "jaxpr", None)  # a closed jaxpr's
            if hasattr(inner, "eqns"):
                yield from _equations(inner)


def missing_rules(closed) -> dict[str, int]:
    """Primitives of a ClosedJaxpr (its inner jaxprs too) that `run_lanes` has no rule for:
    name -> how many equations. Empty means every equation has one (a rule can still refuse
    its operands: a traced index where a move needs constants, a long scan with per-step
    inputs)."""
    return dict(Counter(e.primitive.name for e in _equations(closed.jaxpr) if _rule(e) is None))


def _run(lanes, jaxpr, consts, args) -> list:
    env = {}

    def read(v):
        if isinstance(v, Literal):
            return _const_elements(np.asarray(v.val, v.aval.dtype))
        return env[v]

    for v, c in zip(jaxpr.constvars, consts, strict=True):
        env[v] = _const_elements(c)
    for v, a in zip(jaxpr.invars, args, strict=True):
        env[v] = a
    for eqn, keep in zip(jaxpr.eqns, _needed(jaxpr), strict=True):
        if not keep:
            continue
        rule = _rule(eqn)
        if rule is None:
            raise NotImplementedError(f"run_lanes: primitive {eqn.primitive.name}")
        outs = rule(lanes, eqn, [read(v) for v in eqn.invars])
        for v, o in zip(eqn.outvars, outs, strict=True):
            env[v] = o
    return [read(v) for v in jaxpr.outvars]


def run_lanes(fn: Callable, example_args: Sequence, lane_args: Sequence[Array], width: int):
    """Run `fn` (a function of scalar arguments, for one gait) on `width` gaits at once.

    example_args: scalar arguments with the dtypes to trace `fn` at; lane_args: one (width,)
    value per argument (a gait a lane). Returns fn's outputs (`jax.tree.leaves` order), each
    as a NumPy object array of its shape whose elements are (width,) values or, where they do
    not depend on the inputs, NumPy scalars. Emits only elementwise operations on (width,)
    values and `lax.fori_loop`s.
    """
    with jax.disable_jit(False):  # a loop stays a loop, also when run op by op
        closed = jax.make_jaxpr(fn)(*example_args)
    return run_jaxpr_lanes(closed, lane_args, width)


def run_jaxpr_lanes(closed, lane_args: Sequence[Array], width: int):
    """`run_lanes` of a traced function: its ClosedJaxpr of scalar inputs."""
    lanes = _Lanes(width)
    args = []
    for v, a in zip(closed.jaxpr.invars, lane_args, strict=True):
        if v.aval.shape != ():
            raise ValueError(f"run_lanes: inputs must be scalars, got {v.aval.shape}")
        arr = np.empty((), object)
        arr[()] = _Lane(a)
        args.append(arr)
    outs = _run(lanes, closed.jaxpr, closed.consts, args)
    result = []
    for o in outs:
        r = np.empty(o.shape, object)
        for idx in np.ndindex(o.shape):
            r[idx] = o[idx].v if isinstance(o[idx], _Lane) else o[idx]
        result.append(r)
    return result
