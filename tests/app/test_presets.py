"""The main job's default NSGA-II preset against the thesis' on the gait problem."""

from __future__ import annotations

import dataclasses

import jax
import numpy as np
import pytest

from naogait_jax.gait.objectives import reference_point
from naogait_jax.gait.params import DEFAULT_CONFIG, search_bounds
from naogait_jax.gait.problem import gait_problem
from naogait_jax.optim.hypervolume import hypervolume_host
from naogait_jax.optim.nsga2 import DEFAULT_PRESET, PRESETS, SEED_PRESET, nsga2
from naogait_jax.optim.pareto import nondominated_mask

_POP = 32
_EVALS = 32 + 20 * 32  # 20 generations of the default; the seed preset breeds 30 a generation


def _hv(preset, seed: int) -> float:
    """Hypervolume of the feasible front after about _EVALS evaluations, in objectives divided
    by the problem's fixed reference point (so the box is the unit cube)."""
    fn, _ = gait_problem(DEFAULT_CONFIG)
    lower, upper = search_bounds(DEFAULT_CONFIG)
    config = dataclasses.replace(preset.config, hv_backend="none")
    gens = round((_EVALS - _POP) / config.n_offspring(_POP))
    r = nsga2(fn, lower, upper, pop_size=_POP, generations=gens, key=jax.random.key(seed),
              config=config)  # fmt: skip
    F, v = np.asarray(r.F, np.float64), np.asarray(r.violation)
    F = F[v <= 0]
    if not len(F):
        return 0.0
    return hypervolume_host(F[nondominated_mask(F)] / reference_point(DEFAULT_CONFIG), np.ones(3))


def test_presets_named() -> None:
    assert PRESETS == {"default": DEFAULT_PRESET, "seed": SEED_PRESET}
    assert (DEFAULT_PRESET.pop_size, DEFAULT_PRESET.generations) == (100, 100)


@pytest.mark.slow
def test_default_beats_the_seed_preset_at_a_small_budget() -> None:
    ours = np.array([_hv(DEFAULT_PRESET, s) for s in range(3)])
    seed = np.array([_hv(SEED_PRESET, s) for s in range(3)])
    # Measured: default 0.707 / 0.703 / 0.653, seed 0 / 0.649 / 0.456 (0 = no feasible gait).
    assert np.all(ours > seed), (ours, seed)
    assert ours.mean() > 1.2 * seed.mean(), (ours, seed)
