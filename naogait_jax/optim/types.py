"""The optimisers' shared types: the batch function they minimise, NSGA-II's static settings
and presets, its state and its result (the evosax layout: types apart from the algorithm)."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import NamedTuple

import jax
import numpy as np

#: ``X (N, d) -> (F (N, m), violation (N,))``: a population's objectives and total constraint
#: violation (0 = feasible), already vectorised over rows and jit-able.
BatchFn = Callable[[jax.Array], tuple[jax.Array, jax.Array]]


@dataclasses.dataclass(frozen=True)
class NSGA2Config:
    """Static NSGA-II settings (hashable: part of the jit cache key).

    The defaults are the main job's (`DEFAULT_PRESET.config`: every gene mutated, a wide SBX,
    eta 2), which beat pymoo's operators on the gait problem; `PYMOO_CONFIG` holds pymoo's
    (SBX eta 15, mutation 1/d) and `SEED_PRESET.config` the thesis'.

    Attributes:
      crossover_prob: probability that a parent pair undergoes SBX.
      eta_crossover: SBX distribution index.
      crossover_prob_var: per-gene SBX probability within a crossed pair (pymoo: 0.5).
      crossover_prob_bin: per-gene probability of swapping the two children (pymoo: 0.5).
      mutation_prob: per-gene polynomial-mutation probability; None means ``1/d``.
      eta_mutation: polynomial-mutation distribution index.
      generation_gap: offspring per generation as a fraction of ``pop_size`` (see module doc).
      hv_backend: ``"auto"``, ``"jax"``, ``"host"`` or ``"none"`` (see module doc).
      sort_unroll: fronts peeled per while-loop iteration of the non-dominated sort.
      sort_rows_per_pass: cap on dominating rows per pass when building the dominance bits
        (None: one fused pass).
    """

    crossover_prob: float = 0.9
    eta_crossover: float = 2.0
    crossover_prob_var: float = 0.5
    crossover_prob_bin: float = 0.5
    mutation_prob: float | None = 1.0
    eta_mutation: float = 20.0
    generation_gap: float = 1.0
    hv_backend: str = "auto"
    sort_unroll: int = 2
    sort_rows_per_pass: int | None = None

    def n_offspring(self, pop_size: int) -> int:
        """Children per generation: ``round(generation_gap * pop_size)``, half up, >= 1."""
        return max(1, math.floor(self.generation_gap * pop_size + 0.5))


class Preset(NamedTuple):
    """A configuration plus the population size and generation count that go with it."""

    config: NSGA2Config
    pop_size: int
    generations: int


#: The thesis' settings: pop 100, 100 generations, crossover prob 0.7, mutation prob 0.01 per
#: gene, generation gap 0.95 (95 children per generation, (100 + 95) -> 100 survival).
SEED_PRESET = Preset(
    NSGA2Config(crossover_prob=0.7, eta_crossover=15.0, mutation_prob=0.01, generation_gap=0.95),
    pop_size=100,
    generations=100,
)

#: The main job's default, `NSGA2Config()`: pymoo's operators (SBX p 0.9 with 0.5 a gene, 100
#: children) with every gene mutated (polynomial, eta 20) and a wide SBX (eta 2). Chosen on the
#: gait problem at equal evaluations against pymoo's defaults
#: (``benchmarks/bench_gait_optimisers.py``; the figures are in docs/results.md): the thesis'
#: 0.01 a gene leaves most children copies of their parents.
DEFAULT_PRESET = Preset(NSGA2Config(), pop_size=100, generations=100)

#: pymoo's NSGA-II operators (its defaults: SBX eta 15, polynomial mutation 1/d a gene), for
#: comparisons with pymoo at equal settings.
PYMOO_CONFIG = NSGA2Config(eta_crossover=15.0, mutation_prob=None)

#: ``--preset`` names of the command line.
PRESETS: dict[str, Preset] = {"default": DEFAULT_PRESET, "seed": SEED_PRESET}


class NSGA2State(NamedTuple):
    """Population state (a pytree). ``N`` = pop size.

    Attributes:
      X: (N, d) decision vectors. F: (N, m) objectives.
      violation: (N,) sanitised violation (NaN / non-finite-objective rows are ``+inf``).
      rank: (N,) int32 front index within the last survival (0 = non-dominated).
      crowding: (N,) crowding distance within that front.
      generation: () int32 generations done so far.
      n_evals: () int32 evaluations of ``fn`` so far (rows).
    """

    X: jax.Array
    F: jax.Array
    violation: jax.Array
    rank: jax.Array
    crowding: jax.Array
    generation: jax.Array
    n_evals: jax.Array


class NSGA2Result(NamedTuple):
    """Outcome of :func:`nsga2`. Device arrays for the population, numpy for the rest.

    Attributes:
      X, F, violation, rank, crowding: final population, as in :class:`NSGA2State`.
      pareto_mask: (N,) bool, feasible rank-0 rows of the final population.
      pareto_X: (k, d) numpy, compacted ``X[pareto_mask]``; pareto_F: (k, m) likewise.
      history: numpy arrays, one entry per generation 1..G: ``hypervolume (G,)``,
        ``feasible_fraction (G,)``, ``best (G, m)`` (best feasible value per objective, ``+inf``
        if none is feasible), ``min_violation (G,)`` (the population's least violation),
        ``n_evals (G,)`` (cumulative evaluations).
      state: final :class:`NSGA2State` (to resume with :func:`nsga2_run`).
      ref_point: (m,) numpy reference point used for the hypervolume.
    """

    X: jax.Array
    F: jax.Array
    violation: jax.Array
    rank: jax.Array
    crowding: jax.Array
    pareto_mask: jax.Array
    pareto_X: np.ndarray
    pareto_F: np.ndarray
    history: dict[str, np.ndarray]
    state: NSGA2State
    ref_point: np.ndarray
