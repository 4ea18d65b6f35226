"""The XLA compiler options the library's programs are compiled with, and its ``jit``.

XLA's CPU backend (jaxlib 0.10) hands reductions and some elementwise fusions to YNNPACK. For
the gait pipeline's arrays, reductions over a few hundred samples or a handful of joints or
sole corners a gait, YNNPACK's kernels run slower than XLA's own loops, so they are off: the
gait evaluation and the main job's generations run faster without them (measured:
BENCHMARKS.md, 'Gait evaluation'; benchmarks/HISTORY.md, 'The main job'). Scores agree to float32
rounding (the sums' order changes); NSGA-II's own operators run alike either way.

XLA's GPU backend copies a while loop's carry at every iteration; with double buffering
(``xla_gpu_enable_while_loop_double_buffering``, which unrolls the loop by two so the carry's
buffers alternate) the gait evaluation runs faster on a GPU, with the same scores to the bit
(measured: BENCHMARKS.md, 'Gait evaluation').

XLA's CPU copy insertion copies a while loop's carried values where it cannot show that their
buffers may be updated in place; with its region analysis
(``xla_cpu_copy_insertion_use_region_analysis``) it shows more of them safe. The gait
evaluation's joint loop updates each rotation entry from entries that other fusions still read,
and it runs faster on the CPU with the analysis, with the same scores to the bit (measured:
benchmarks/HISTORY.md, 'Gait evaluation').

Each backend reads its own options and ignores the other's. They are checked once, at the
first compile, and dropped (with a warning) by an XLA that no longer has them.
"""

from __future__ import annotations

import functools
import warnings

import jax
import numpy as np

# "" enables no YNN fusion type (a comma-separated list of types; see XLA's DebugOptions).
COMPILER_OPTIONS: dict[str, str | bool] = {
    "xla_cpu_experimental_ynn_fusion_type": "",
    "xla_cpu_copy_insertion_use_region_analysis": True,
    "xla_gpu_enable_while_loop_double_buffering": True,
}


@functools.lru_cache(maxsize=1)
def compiler_options() -> dict[str, str | bool]:
    """COMPILER_OPTIONS if this jax's XLA accepts them, else {} (one tiny compile, cached)."""
    try:
        jax.jit(lambda x: x + 1, compiler_options=COMPILER_OPTIONS).lower(np.float32(0)).compile()
    except Exception as e:  # XLA's error type for an unknown option is not part of jax's API
        warnings.warn(
            f"naogait_jax: XLA rejected the compiler options {COMPILER_OPTIONS} ({e}); "
            "compiling with XLA's defaults",
            RuntimeWarning,
            stacklevel=2,
        )
        return {}
    return dict(COMPILER_OPTIONS)


def _traced(args, kwargs) -> bool:
    """Whether a call's arguments are traced (the call sits inside another jit, vmap or grad)."""
    return any(isinstance(x, jax.core.Tracer) for x in jax.tree.leaves((args, kwargs)))


class _Jit:
    """``jax.jit(fn, **kwargs)`` that compiles with compiler_options() when it is top-level.

    JAX refuses compiler options on a jit nested in another trace, so a call inside one
    (another jit, ``lax.map``, and also a top-level ``vmap`` or ``grad``: seen as traced
    arguments, or as JAX's refusal where none is traced) uses the plain jit:
    one compiled program still, inlined into the outer one and compiled with its options, or
    with XLA's defaults under a top-level ``vmap``/``grad``. The optioned jit is made at its
    first use because checking the options starts JAX's backend, which must not happen at
    import (``cli.split_host`` sets the number of host devices before it starts). Other
    attributes (``lower``, ``trace``, ``eval_shape``, ...) are the optioned jit's. A
    ``compiler_options`` argument adds to (or overrides) the library's, top-level only;
    ``cpu_compiler_options`` adds more where JAX's default backend is the CPU (read at the first
    use, like the rest).
    """

    def __init__(self, fn, kwargs):
        functools.update_wrapper(self, fn, updated=())  # not fn's __dict__ (fn may be a _Jit)
        kwargs = dict(kwargs)  # a decorator's kwargs may serve several functions
        self._extra = kwargs.pop("compiler_options", None) or {}
        self._cpu_extra = kwargs.pop("cpu_compiler_options", None) or {}
        self._fn, self._kwargs = fn, kwargs
        self._plain = jax.jit(fn, **kwargs)
        self._optioned_jit = None

    def _optioned(self):
        if self._optioned_jit is None:  # two threads racing here make two jits of one trace
            options = {**compiler_options(), **self._extra}
            if self._cpu_extra and jax.default_backend() == "cpu":
                options.update(self._cpu_extra)
            self._optioned_jit = (
                jax.jit(self._fn, compiler_options=options, **self._kwargs)
                if options
                else self._plain
            )
        return self._optioned_jit

    def __call__(self, *args, **kwargs):
        if _traced(args, kwargs):
            return self._plain(*args, **kwargs)
        try:
            return self._optioned()(*args, **kwargs)
        except ValueError as e:  # untraced arguments, but inside another trace all the same
            if "top-level" not in str(e):
                raise
            return self._plain(*args, **kwargs)

    def __get__(self, obj, objtype=None):  # as a method it binds, like jax.jit's functions
        return self if obj is None else functools.partial(self, obj)

    def __reduce__(self):  # pickled by reference, like a module-level function
        return self.__qualname__

    def clear_cache(self) -> None:
        self._plain.clear_cache()
        if self._optioned_jit is not None:
            self._optioned_jit.clear_cache()

    def __getattr__(self, name):  # only for names the wrapper itself lacks
        own = ("_fn", "_kwargs", "_extra", "_cpu_extra", "_plain", "_optioned_jit")
        if name.startswith("__") or name in own:
            raise AttributeError(name)
        return getattr(self._optioned(), name)


def jit(fn=None, /, **kwargs):
    """``jax.jit`` with the library's compiler options (same arguments; usable as a decorator;
    ``compiler_options`` given here are added to the library's, ``cpu_compiler_options`` too
    where the default backend is the CPU).

    The options apply where the call is the outermost jit of its program; inside another
    trace it is a plain ``jax.jit`` (see :class:`_Jit`).
    """
    if fn is None:
        return lambda f: _Jit(f, kwargs)
    return _Jit(fn, kwargs)
