"""The "walks" verdict (`sim.metrics`) on hand-made rollouts: no simulation, the quick tier.

A synthetic walk that walks exactly as planned (`_walk`) is broken one criterion at a time, just
past its threshold and just inside it: the verdict must turn False past it, stay True inside it,
and the other criteria's metrics must not move. The thresholds are written here as the
documentation gives them (docs/simulation.md, "The verdict"), not read from the module, so that
a threshold moved in the code fails here.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from naogait_jax.gait import robot
from naogait_jax.gait.params import GaitConfig
from naogait_jax.sim import metrics as sim_metrics
from naogait_jax.sim.control_grid import _Reference

# The documented verdict: not fallen (torso above 80% of its planned height, tilt within 30°),
# not flagged, |speed ratio - 1| <= 0.10, swing load <= 5% of the weight, net slip <= 10 mm a step.
FALL_HEIGHT, FALL_TILT_DEG, SPEED_TOL, SWING_LOAD, NET_SLIP = 0.8, 30.0, 0.10, 0.05, 0.010
MARGIN = 0.01  # "just past" / "just inside": the threshold moved by 1% of itself

RATE = 100.0  # [Hz] ticks
T_END = 3.0  # [s]
V = 0.1  # [m/s] planned speed
HIP_Z = 0.25  # [m] planned hip height; the torso is HIP_OFFSET_Z above it
STEPS = [(0.5 + 0.5 * i, 0.6 + 0.5 * i, 1.0 + 0.5 * i, i % 2) for i in range(4)]  # (start,
# lift-off, touchdown, swing foot): 0.1 s of double support, then 0.4 s of single support
STEADY = (0.5, 2.5)  # [s] the steady window
LATE = 2.8  # [s] a tick after the steady window: a fall there leaves the speed measurable
WEIGHT = robot.TOTAL_MASS * 9.81
CONFIG = GaitConfig(n_steps=5)
LAYOUT = SimpleNamespace(force_limit=np.full(12, 2.0))  # [N m]; _metrics reads only this


def _walk(
    speed_ratio: float = 1.0,
    swing_load: float = 0.0,
    creep: float = 0.0,
    drop: float = 1.0,
    tilt_deg: float = 0.0,
    flagged: bool = False,
    q_offset: float = 0.0,
    planned_speed: float = V,
) -> tuple:
    """(ref, obs, acc) of one gait that walks as planned, but for the breaks asked for.

    speed_ratio: the torso advances at this times the planned speed; swing_load: this share of
    the weight on the swing sole in single support (taken off the stance sole); creep [m]: the
    left sole slides forward by this over its first stance phase; drop, tilt_deg: the torso at
    t = LATE at this fraction of its planned height, tilted by this; q_offset [rad]: every
    joint off its plan by this; planned_speed [m/s]: H / T of the plan.
    """
    t = np.arange(int(round(T_END * RATE)) + 1) / RATE
    k = len(t)
    contact = np.ones((k, 2), bool)
    sole = np.zeros((k, 2, 2))
    sole[:, 0, 1], sole[:, 1, 1] = 0.05, -0.05  # left, right sole centres [m]
    for _, lift, down, foot in STEPS:  # the swing foot moves 0.1 m forward in its swing
        swing = (t >= lift) & (t < down)
        contact[swing, foot] = False
        sole[:, foot, 0] += 0.1 * np.clip((t - lift) / (down - lift), 0.0, 1.0)
    planned_sole = sole.copy()
    first_lift = STEPS[0][1] - 1 / RATE  # the left foot's last tick of its first stance
    sole[:, 0, 0] += creep * np.clip(t / first_lift, 0.0, 1.0)
    single = contact.sum(-1) == 1
    force = np.where(contact, WEIGHT / contact.sum(-1, keepdims=True), 0.0)  # (K+1, 2) [N]
    force[single] = np.where(
        contact[single], WEIGHT * (1 - swing_load), WEIGHT * swing_load
    )  # fmt: skip
    torso = np.zeros((k, 3))
    torso[:, 0] = speed_ratio * V * t
    torso[:, 2] = HIP_Z + robot.HIP_OFFSET_Z
    late = np.argmin(np.abs(t - LATE))
    torso[late, 2] *= drop
    up_z = np.ones(k)
    up_z[late] = math.cos(math.radians(tilt_deg))
    hip = np.zeros((1, k, 3))
    hip[..., 2] = HIP_Z
    ref = _Reference(
        t=t, q=np.zeros((1, k, 12)), ctrl=None, hip=hip, sole=planned_sole[None],
        zmp=np.sum(force[..., None] * planned_sole, axis=1)[None] / WEIGHT,
        contact=contact[None], flagged=np.array([flagged]), steady=np.array([STEADY]),
        t_end=np.array([T_END]), planned_speed=np.array([planned_speed]),
    )  # fmt: skip
    obs = dict(
        torso_pos=torso[None], up_z=up_z[None], yaw=np.zeros((1, k)),
        q=np.full((1, k, 12), q_offset), sole_pos=np.concatenate(
            [sole, np.zeros((k, 2, 1))], axis=-1)[None],
        force=force[None], moment=(force[..., None] * sole)[None],
    )  # fmt: skip
    acc = dict(
        peak_torque=np.full((1, 12), 1.0), energy=np.array([3.0]), energy_steady=np.array([2.0])
    )
    return ref, obs, acc


def _score(**breaks) -> sim_metrics.SimMetrics:
    ref, obs, acc = _walk(**breaks)
    return sim_metrics._metrics(ref, obs, acc, LAYOUT, CONFIG)[0]


CRITERIA = ("fell", "flagged", "speed_ratio", "swing_load", "net_slip")


def _criteria(m: sim_metrics.SimMetrics) -> dict:
    return {c: getattr(m, c)[0] for c in CRITERIA}


def test_the_baseline_walks_exactly_as_planned() -> None:
    m = _score()
    assert m.walks[0] and not m.fell[0] and not m.flagged[0] and np.isnan(m.fall_time[0])
    np.testing.assert_allclose(m.speed_ratio, [1.0], rtol=1e-12)
    np.testing.assert_allclose(m.forward_speed, [V], rtol=1e-12)
    np.testing.assert_allclose(m.planned_speed, [V])
    np.testing.assert_allclose([m.swing_load[0], m.net_slip[0], m.slip[0]], 0.0, atol=1e-15)
    np.testing.assert_allclose([m.joint_rmse[0], m.cop_rmse[0], m.cop_rmse_world[0]], 0.0,
                               atol=1e-12)  # fmt: skip
    np.testing.assert_allclose(m.max_tilt, [0.0], atol=1e-7)
    np.testing.assert_allclose(m.peak_torque_ratio, [0.5])
    np.testing.assert_allclose([m.energy[0], m.energy_per_step[0]], [3.0, 2.0 / 4])


# (break, value just past the threshold, value just inside it, the criterion that moves)
BREAKS = [
    ("drop", FALL_HEIGHT * (1 - MARGIN), FALL_HEIGHT * (1 + MARGIN), "fell"),
    ("tilt_deg", FALL_TILT_DEG * (1 + MARGIN), FALL_TILT_DEG * (1 - MARGIN), "fell"),
    ("speed_ratio", 1 - SPEED_TOL * (1 + MARGIN), 1 - SPEED_TOL * (1 - MARGIN), "speed_ratio"),
    ("speed_ratio", 1 + SPEED_TOL * (1 + MARGIN), 1 + SPEED_TOL * (1 - MARGIN), "speed_ratio"),
    ("swing_load", SWING_LOAD * (1 + MARGIN), SWING_LOAD * (1 - MARGIN), "swing_load"),
    # the creep of one stance phase, spread over the walk's 4 planned steps
    ("creep", 4 * NET_SLIP * (1 + MARGIN), 4 * NET_SLIP * (1 - MARGIN), "net_slip"),
]


@pytest.mark.parametrize(
    ("name", "past", "inside", "moves"), BREAKS, ids=[f"{b[0]}-{b[1]:.4g}" for b in BREAKS]
)
def test_one_criterion_just_past_its_threshold_fails_the_gait(name, past, inside, moves) -> None:
    base = _criteria(_score())
    for value, walks in ((past, False), (inside, True)):
        m = _score(**{name: value})
        assert bool(m.walks[0]) is walks, (name, value, _criteria(m))
        got = _criteria(m)
        for c in CRITERIA:
            if c != moves:  # the other criteria are untouched by this break
                np.testing.assert_allclose(got[c], base[c], atol=1e-12, err_msg=(name, c))
    assert _criteria(_score(**{name: past}))[moves] != base[moves]


def test_measured_criteria_are_the_broken_values() -> None:
    """Each criterion's metric reads back what was put in (so each threshold is tested where it
    is meant to be)."""
    np.testing.assert_allclose(_score(speed_ratio=0.87).speed_ratio, [0.87], rtol=1e-9)
    np.testing.assert_allclose(_score(swing_load=0.07).swing_load, [0.07], rtol=1e-9)
    m = _score(creep=0.02)
    np.testing.assert_allclose(m.net_slip, [0.02 / 4], rtol=1e-9)  # 4 planned steps
    np.testing.assert_allclose(m.slip, [0.02], rtol=1e-9)  # the path length, all of it
    np.testing.assert_allclose(_score(tilt_deg=10.0).max_tilt, [math.radians(10.0)], rtol=1e-6)


def test_a_flagged_plan_does_not_walk() -> None:
    m = _score(flagged=True)
    assert m.flagged[0] and not m.walks[0] and not m.fell[0]


@pytest.mark.parametrize(("name", "value"), [("drop", 0.5), ("tilt_deg", 45.0)])
def test_a_fall_is_timed_at_its_first_tick(name, value) -> None:
    m = _score(**{name: value})
    assert m.fell[0] and not m.walks[0]
    np.testing.assert_allclose(m.fall_time, [LATE])
    np.testing.assert_allclose(m.speed_ratio, [1.0], rtol=1e-12)  # fell after the steady steps


def test_a_fall_in_the_steady_steps_has_no_speed_and_scores_the_walk_before_it() -> None:
    ref, obs, acc = _walk(q_offset=0.01)
    obs["torso_pos"][0, 150:, 2] = 0.0  # down at t = 1.5 s, before the steady window ends
    obs["q"][0, 150:] = 1.0  # what happens after the fall is not the walk's
    m = sim_metrics._metrics(ref, obs, acc, LAYOUT, CONFIG)[0]
    assert m.fell[0] and not m.walks[0]
    np.testing.assert_allclose(m.fall_time, [1.5])
    assert np.isnan(m.forward_speed[0]) and np.isnan(m.speed_ratio[0])
    np.testing.assert_allclose(m.joint_rmse, [0.01], rtol=1e-9)


def test_a_diverged_rollout_is_a_fall() -> None:
    ref, obs, acc = _walk()
    obs["torso_pos"][0, 200:] = np.nan
    m = sim_metrics._metrics(ref, obs, acc, LAYOUT, CONFIG)[0]
    assert m.fell[0] and not m.walks[0]
    np.testing.assert_allclose(m.fall_time, [2.0])


def test_a_plan_without_speed_does_not_walk() -> None:
    """NaN metrics compare False: a gait that plans no speed has no speed ratio and no verdict
    of walking, however still it stands."""
    m = _score(planned_speed=0.0)
    assert np.isnan(m.speed_ratio[0]) and not m.walks[0]


def test_joint_and_cop_errors() -> None:
    ref, obs, acc = _walk(q_offset=0.02)
    obs["moment"][0, :, :, 0] += 0.003 * obs["force"][0]  # every COP 3 mm ahead of the plan
    obs["sole_pos"][0, :, :, 1] += 0.004  # the soles 4 mm left of theirs (the COP with them)
    obs["moment"][0, :, :, 1] += 0.004 * obs["force"][0]
    m = sim_metrics._metrics(ref, obs, acc, LAYOUT, CONFIG)[0]
    np.testing.assert_allclose(m.joint_rmse, [0.02], rtol=1e-9)
    np.testing.assert_allclose(m.cop_rmse_world, [0.005], rtol=1e-9)  # hypot(3, 4) mm
    np.testing.assert_allclose(m.cop_rmse, [0.003], rtol=1e-9)  # relative to the feet


def test_thresholds_are_the_documented_ones() -> None:
    assert sim_metrics.FALL_HEIGHT_FRACTION == FALL_HEIGHT
    assert sim_metrics.FALL_TILT_DEG == FALL_TILT_DEG
    assert sim_metrics.WALK_SPEED_TOL == SPEED_TOL
    assert sim_metrics.WALK_SWING_LOAD == SWING_LOAD
    assert sim_metrics.WALK_NET_SLIP == NET_SLIP
