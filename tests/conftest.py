"""Shared fixtures of the test suite, and its tiers.

The tests mirror the package (``tests/gait/``, ``tests/optim/``, ``tests/sim/``,
``tests/reference/``, ``tests/app/``, ``tests/contrib/``; the shared top-level modules and the
layout at the top). Tiers: ``python -m pytest -m "not slow" -n 2`` is the quick tier (the unit
checks of every layer; two pytest-xdist workers); ``python -m pytest -n 2 --dist loadfile``
(the README's, CI's) runs everything, the ``slow`` tests too (whole runs of the command line,
walks in MuJoCo, sharded runs in subprocesses, long compiles and optimisations), a test file a
worker: a file's module fixtures (the shared runs and rollouts) then run once, not once a
worker, and the whole suite takes half the time it takes in one process.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

DATA = Path(__file__).resolve().parent / "data"
FRONT_SAMPLE_CSV = DATA / "front_sample.csv"  # 20 gaits of `run_ga.py --pop 100 --seed 0`'s front


@pytest.fixture(scope="session")
def front_sample() -> np.ndarray:
    """(20, 6) float64 gait parameters [GaitParams order, SI] spread over a default front."""
    return np.loadtxt(FRONT_SAMPLE_CSV, delimiter=",", skiprows=1)


@pytest.fixture(scope="session")
def nao_model():
    """The MuJoCo model of the NAO lower body (models/nao_lower.xml), loaded once."""
    from naogait_jax.sim import model

    return model.load_model()
