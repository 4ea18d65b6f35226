"""The gait problem as the optimisers see it: a batch function of (N, 6) parameter rows."""

from __future__ import annotations

import functools
from typing import Any

# ----------------------------------------------------------------------------- the problem


@functools.lru_cache(maxsize=8)
def gait_problem(config) -> tuple[Any, Any]:
    """(fn_batch, fn_one) of the gait problem for a GaitConfig; cached so jit caches are reused.

    fn_batch: X (N, 6) [GaitParams order, SI] -> (F (N, 3) [S m, E J, F_v s/m], violation (N,));
    fn_one: x (6,) -> (F (3,), violation ()), differentiable.

    fn_one is jitted and fn_batch is its vmap: tracing the gait pipeline is slow Python
    work, and vmap of a jitted function batches its cached trace, so the shape checks, the
    initial population, the generation loop (at any batch or device share) and the refinement
    all reuse one trace.
    """
    import jax

    from naogait_jax import xla_options
    from naogait_jax.gait.objectives import evaluate_one
    from naogait_jax.gait.params import GaitParams

    @xla_options.jit
    def fn_one(x):
        ev = evaluate_one(GaitParams.from_array(x), config)
        return ev.objectives, ev.violation

    @xla_options.jit
    def fn_batch(X):
        return jax.vmap(fn_one)(X)

    return fn_batch, fn_one
