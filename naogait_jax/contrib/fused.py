"""The whole evaluation of a population as one GPU kernel (Pallas on Triton).

XLA compiles `objectives.evaluate` into about 80 kernels that pass the walk's samples between
them through the GPU's memory: about 1.9 MB a gait, which bounds its speed. Here one kernel
scores a block of gaits, a gait a lane: it loops over the walk's samples and keeps everything a
sample needs, and the scores' running sums and maxima, in registers. The kernel's arithmetic is
`objectives.evaluate_one_by_samples`, the same functions as `evaluate`'s, turned into
operations on lanes by `naogait_jax.contrib.scalarize`.

`evaluate_fused(params, config)` is `evaluate`'s batch on an NVIDIA GPU in float32. It is opt-in:
after `enable()`, `evaluate` picks it on an NVIDIA GPU for float32 populations of MIN_BATCH gaits
or more (`objectives._evaluate_local`); without it (the default) `evaluate` is XLA's program
everywhere, and nothing of the library imports this module. Its derivatives
are those of `evaluate`'s XLA program (a custom JVP rule), so `jax.grad` and `jax.jvp` through
it work as before. `interpret=True` runs the kernel's body on any backend, the whole batch as
one block without Pallas (for tests: op by op under `jax.disable_jit`, it needs no compile).
"""

from __future__ import annotations

import functools
import math
import warnings

import jax
import jax.numpy as jnp

from naogait_jax.contrib import scalarize
from naogait_jax.gait import objectives
from naogait_jax.gait.params import DEFAULT_CONFIG, GaitConfig, GaitParams

Array = jnp.ndarray

BLOCK = 128  # gaits a kernel instance scores (one a lane)
NUM_WARPS = 4  # 32 lanes a warp: one gait a thread
# Smallest population `evaluate` scores with the kernel. Triton compiles it in about 50 s, XLA
# its program in 5.5. From 16,384 gaits on the kernel runs ×5.7 XLA's program (×12.2 at
# 65,536, H100), so the compile is repaid within a long run or a persistent cache; below it
# gains at most ×2.3 (8,192) of a call that takes milliseconds.
MIN_BATCH = 16384


def _traced(config: GaitConfig):
    """One gait's scores by samples, traced once for the kernel: its ClosedJaxpr (six float32
    scalars in), and the treedef and leaf shapes of its `Evaluation`."""
    fn = lambda *fields: objectives.evaluate_one_by_samples(GaitParams(*fields), config)
    example = [jax.ShapeDtypeStruct((), jnp.float32)] * len(GaitParams._fields)
    with jax.disable_jit(False):  # the sample loop stays a loop, also under disable_jit
        closed, shapes = jax.make_jaxpr(fn, return_shape=True)(*example)
    return closed, jax.tree.structure(shapes), [s.shape for s in jax.tree.leaves(shapes)]


def _kernel(*refs, closed, block: int):
    n_in = len(GaitParams._fields)
    ins, outs = refs[:n_in], refs[n_in:]
    results = scalarize.run_jaxpr_lanes(closed, [r[...] for r in ins], block)
    flat = [e for r in results for e in r.flat]
    for ref, e in zip(outs, flat, strict=True):
        ref[...] = jnp.broadcast_to(jnp.asarray(e, ref.dtype), (block,))


class _Ref:
    """A stand-in for a kernel's block reference: `ref[...]` reads and writes a value."""

    def __init__(self, value=None):
        self.value = value
        self.dtype = jnp.float32

    def __getitem__(self, _):
        return self.value

    def __setitem__(self, _, value):
        self.value = value


def _pallas_scores(columns, closed, n_out: int, block: int, num_warps: int, interpret: bool):
    """The kernel over (n,) parameter columns, n a multiple of block: n_out flat score columns."""
    n = columns[0].shape[0]
    if interpret:  # the kernel's body on the whole batch as one block, without Pallas
        outs = [_Ref() for _ in range(n_out)]
        _kernel(*map(_Ref, columns), *outs, closed=closed, block=n)
        return [o.value for o in outs]
    # Imported here: the library imports without Pallas, which only this path needs.
    from jax.experimental import pallas as pl
    from jax.experimental.pallas import triton as plt

    spec = pl.BlockSpec((block,), lambda i: (i,))
    call = pl.pallas_call(
        functools.partial(_kernel, closed=closed, block=block),
        out_shape=[jax.ShapeDtypeStruct((n,), jnp.float32)] * n_out,
        grid=(n // block,),
        in_specs=[spec] * len(columns),
        out_specs=[spec] * n_out,
        compiler_params=plt.CompilerParams(num_warps=num_warps, num_stages=1),
        name="naogait_evaluate",
    )
    return call(*columns)


def _assemble(flat, treedef, shapes):
    """Flat (n,) score columns -> an `Evaluation` with a leading n axis."""
    leaves, i = [], 0
    for s in shapes:
        size = math.prod(s)
        cols = flat[i : i + size]
        leaves.append(cols[0] if s == () else jnp.stack(cols, -1).reshape(cols[0].shape + s))
        i += size
    return jax.tree.unflatten(treedef, leaves)


def _xla_scores(params: GaitParams, config: GaitConfig):
    return jax.vmap(lambda p: objectives._evaluate_one_jit(p, config))(params)


@functools.partial(jax.custom_jvp, nondiff_argnums=(1, 2, 3, 4))
def _fused(params: GaitParams, config, block, num_warps, interpret):
    n = params.T.shape[0]
    pad = (-n) % block
    # Whole blocks: the last gait repeated (a valid gait, so the padding stays finite).
    cols = [jnp.pad(jnp.asarray(v, jnp.float32), (0, pad), mode="edge") for v in params]
    closed, treedef, shapes = _traced(config)
    n_out = sum(math.prod(s) for s in shapes)
    flat = _pallas_scores(cols, closed, n_out, block, num_warps, interpret)
    return _assemble([c[:n] for c in flat], treedef, shapes)


@_fused.defjvp
def _fused_jvp(config, block, num_warps, interpret, primals, tangents):
    # Derivatives from evaluate's XLA program (the kernel has no rule of its own).
    return jax.jvp(lambda p: _xla_scores(p, config), primals, tangents)


def evaluate_fused(
    params: GaitParams,
    config: GaitConfig = DEFAULT_CONFIG,
    *,
    block: int | None = None,
    num_warps: int | None = None,
    interpret: bool = False,
):
    """Scores of a population, params fields (N,) float32 -> `Evaluation` with a leading N
    axis, by one Pallas kernel (see the module's docstring). Same values as `evaluate` to
    float32 rounding; differentiable (by `evaluate`'s program). block and num_warps: gaits and
    warps a kernel instance (default: the module's BLOCK and NUM_WARPS, read at trace time)."""
    block = BLOCK if block is None else block
    num_warps = NUM_WARPS if num_warps is None else num_warps
    if block < 1 or block & (block - 1):
        raise ValueError(f"evaluate_fused: block must be a power of two, got {block}")
    params = GaitParams(*(jnp.asarray(v, jnp.float32) for v in params))
    return _fused(params, config, block, num_warps, interpret)


def _kernel_or_none(params: GaitParams, config: GaitConfig):
    """The hook `evaluate` calls while enabled: the kernel's scores, or None for XLA's."""
    if available(params.T.dtype, params.T.shape[0], config):
        return evaluate_fused(params, config)
    return None


def enable(on: bool = True) -> None:
    """Let `evaluate` (and `evaluate_array`) score large float32 populations on an NVIDIA GPU
    with the kernel (``on=False``: XLA's program again, the default). JAX's caches are cleared,
    so no program traced with the other choice is reused."""
    objectives._batch_kernel = _kernel_or_none if on else None
    jax.clear_caches()


def enabled() -> bool:
    """Whether `enable()` is in force."""
    return objectives._batch_kernel is _kernel_or_none


def _on_cuda() -> bool:
    # The kernel was built and measured with Triton on NVIDIA GPUs only; ROCm is also "gpu".
    if jax.default_backend() != "gpu":
        return False
    return "rocm" not in str(getattr(jax.devices()[0].client, "platform_version", "")).lower()


@functools.cache
def _supported(config: GaitConfig) -> bool:
    """Whether scalarize has a rule for every primitive of the kernel's pipeline under this jax
    (jaxprs change between jax versions); if not, `evaluate` keeps XLA's program and says so."""
    missing = scalarize.missing_rules(_traced(config)[0])
    if missing:
        warnings.warn(
            "naogait_jax: the fused GPU kernel has no rule for "
            f"{sorted(missing)} under jax {jax.__version__}; scoring with XLA's program instead"
            " (fused.enable(False) silences this)",
            RuntimeWarning,
            stacklevel=3,
        )
    return not missing


def available(dtype, n: int, config: GaitConfig = DEFAULT_CONFIG) -> bool:
    """Whether `evaluate` takes the fused kernel for n gaits of this dtype: once `enable()`d,
    on an NVIDIA GPU, for float32 populations of at least MIN_BATCH gaits, where the kernel can
    be built from this jax's jaxpr of the pipeline."""
    if not (enabled() and n >= MIN_BATCH and jnp.dtype(dtype) == jnp.float32 and _on_cuda()):
        return False
    return _supported(config)
