"""Fixtures of the simulation tests: how MJX's metrics are held against native MuJoCo's."""

from __future__ import annotations

import numpy as np
import pytest

from naogait_jax.sim import metrics as sim_metrics

# MJX (float32) against native MuJoCo (float64) on the same rollout: tolerances of the verdict's
# metrics where neither fell. Measured on the samples of test_robustness.py and test_sim.py,
# open and closed loop, with the rotors' inertia fed forward: at most 0.020 and 1.2 mm (one
# randomised rollout that loses 8% of its speed), and 0.020 (a gait that drags both feet: 16.4%
# against 14.4% of the weight); before that feed-forward 0.003, 0.16 mm and 0.0076.
ATOL_SPEED_RATIO = 0.025
ATOL_SWING_LOAD = 0.025
ATOL_NET_SLIP = 1.5e-3  # [m per step]


def _verdicts_agree(a: sim_metrics.SimMetrics, b: sim_metrics.SimMetrics) -> None:
    """Metrics a (native) and b (MJX), any shape: the falls agree; where neither fell, the speed
    ratio, swing load and net slip within their tolerances; a verdict may differ only where a
    metric is within its tolerance of its threshold (the float32 gap can cross it there)."""
    np.testing.assert_array_equal(a.fell, b.fell)
    np.testing.assert_array_equal(a.flagged, b.flagged)
    up = ~a.fell
    np.testing.assert_allclose(b.speed_ratio[up], a.speed_ratio[up], atol=ATOL_SPEED_RATIO)
    np.testing.assert_allclose(b.swing_load[up], a.swing_load[up], atol=ATOL_SWING_LOAD)
    np.testing.assert_allclose(b.net_slip[up], a.net_slip[up], atol=ATOL_NET_SLIP)
    near = (
        (np.abs(np.abs(a.speed_ratio - 1) - sim_metrics.WALK_SPEED_TOL) < ATOL_SPEED_RATIO)
        | (np.abs(a.swing_load - sim_metrics.WALK_SWING_LOAD) < ATOL_SWING_LOAD)
        | (np.abs(a.net_slip - sim_metrics.WALK_NET_SLIP) < ATOL_NET_SLIP)
    )
    differ = a.walks != b.walks
    assert not np.any(differ & ~near), np.argwhere(differ & ~near)


@pytest.fixture(scope="session")
def verdicts_agree():
    """The check that MJX's verdicts and their metrics agree with native MuJoCo's."""
    return _verdicts_agree
