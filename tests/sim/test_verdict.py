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
    planned_speed: float = V,
) -> dict:
    """One gait that walks as planned but for the breaks asked for: its plan and rollout, the
    fields of `_Reference`, the observations and the accumulators, without the batch axis.

    speed_ratio: the torso advances at this times the planned speed; swing_load: this share of
    the weight on the swing sole in single support (taken off the stance sole); creep [m]: the
    left sole slides this far forward at t = 0.3 s, in its first stance phase; drop, tilt_deg:
    the torso at t = LATE at this fraction of its planned height, tilted by this; planned_speed
    [m/s]: H / T of the plan. The joints follow a plan of 0.3 rad exactly.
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
    sole[t >= 0.3, 0, 0] += creep  # from x = 0: the move is exactly `creep`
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
    hip = np.zeros((k, 3))
    hip[:, 2] = HIP_Z
    return dict(
        # the plan
        t=t, q_plan=np.full((k, 12), 0.3), hip=hip, sole_plan=planned_sole,
        zmp=np.sum(force[..., None] * planned_sole, axis=1) / WEIGHT, contact=contact,
        flagged=flagged, steady=np.array(STEADY), t_end=T_END, planned_speed=planned_speed,
        # the rollout
        torso_pos=torso, up_z=up_z, yaw=np.zeros(k), q=np.full((k, 12), 0.3),
        sole_pos=np.concatenate([sole, np.zeros((k, 2, 1))], axis=-1), force=force,
        moment=force[..., None] * sole, peak_torque=np.full(12, 1.0), energy=3.0,
        energy_steady=2.0,
    )  # fmt: skip


OBS = ("torso_pos", "up_z", "yaw", "q", "sole_pos", "force", "moment")


def _scores(*walks: dict) -> tuple[sim_metrics.SimMetrics, sim_metrics.SimTrace]:
    """The metrics and trace of a batch of `_walk`s (one time grid)."""
    st = lambda name: np.stack([np.asarray(w[name]) for w in walks])
    ref = _Reference(
        t=walks[0]["t"], q=st("q_plan"), ctrl=None, hip=st("hip"), sole=st("sole_plan"),
        zmp=st("zmp"), contact=st("contact"), flagged=st("flagged"), steady=st("steady"),
        t_end=st("t_end"), planned_speed=st("planned_speed"),
    )  # fmt: skip
    obs = {name: st(name) for name in (*OBS, "qpos") if name in walks[0]}
    acc = {name: st(name) for name in ("peak_torque", "energy", "energy_steady")}
    return sim_metrics._metrics(ref, obs, acc, LAYOUT, CONFIG)


def _score(*walks: dict) -> sim_metrics.SimMetrics:
    return _scores(*walks)[0]


CRITERIA = ("fell", "flagged", "speed_ratio", "swing_load", "net_slip")


def _criteria(m: sim_metrics.SimMetrics, i: int) -> dict:
    return {c: getattr(m, c)[i] for c in CRITERIA}


def test_the_baseline_walks_exactly_as_planned() -> None:
    m = _score(_walk(), _walk())  # two gaits: the batch axis stays the gaits'
    assert m.walks.all() and not m.fell.any() and not m.flagged.any()
    assert np.isnan(m.fall_time).all()
    np.testing.assert_allclose(m.speed_ratio, 1.0, rtol=1e-12)
    np.testing.assert_allclose(m.forward_speed, V, rtol=1e-12)
    np.testing.assert_allclose(m.planned_speed, V)
    for name in ("swing_load", "net_slip", "slip", "joint_rmse", "cop_rmse", "cop_rmse_world"):
        np.testing.assert_allclose(getattr(m, name), 0.0, atol=1e-12, err_msg=name)
    np.testing.assert_allclose(m.max_tilt, 0.0, atol=1e-7)
    np.testing.assert_allclose(m.peak_torque_ratio, 0.5)
    np.testing.assert_allclose(m.energy, 3.0)
    np.testing.assert_allclose(m.energy_per_step, 2.0 / 4)  # 4 steady steps of n_steps = 5


# (break, value just past the threshold, value just inside it, the criterion that moves)
BREAKS = [
    ("drop", FALL_HEIGHT * (1 - MARGIN), FALL_HEIGHT * (1 + MARGIN), "fell"),
    ("tilt_deg", FALL_TILT_DEG * (1 + MARGIN), FALL_TILT_DEG * (1 - MARGIN), "fell"),
    ("speed_ratio", 1 - SPEED_TOL * (1 + MARGIN), 1 - SPEED_TOL * (1 - MARGIN), "speed_ratio"),
    ("speed_ratio", 1 + SPEED_TOL * (1 + MARGIN), 1 + SPEED_TOL * (1 - MARGIN), "speed_ratio"),
    ("swing_load", SWING_LOAD * (1 + MARGIN), SWING_LOAD * (1 - MARGIN), "swing_load"),
    # one slide of the left sole, over the walk's 4 planned steps
    ("creep", 4 * NET_SLIP * (1 + MARGIN), 4 * NET_SLIP * (1 - MARGIN), "net_slip"),
]


@pytest.mark.parametrize(
    ("name", "past", "inside", "moves"), BREAKS, ids=[f"{b[0]}-{b[1]:.4g}" for b in BREAKS]
)
def test_one_criterion_just_past_its_threshold_fails_the_gait(name, past, inside, moves) -> None:
    """In one batch: the baseline, the break just past its threshold, and just inside it."""
    m = _score(_walk(), _walk(**{name: past}), _walk(**{name: inside}))
    np.testing.assert_array_equal(m.walks, [True, False, True])
    base = _criteria(m, 0)
    for i in (1, 2):
        got = _criteria(m, i)
        for c in CRITERIA:
            if c != moves:  # the other criteria are untouched by this break
                np.testing.assert_allclose(got[c], base[c], atol=1e-12, err_msg=(name, c))
    assert _criteria(m, 1)[moves] != base[moves]


def _exactly(share: float) -> float:
    """[N] a force f with f / WEIGHT == share in floating point."""
    f = share * WEIGHT
    for _ in range(8):
        if f / WEIGHT == share:
            return f
        f = np.nextafter(f, np.inf if f / WEIGHT < share else -np.inf)
    raise AssertionError(f"no force of {share} of the weight")


def test_exactly_at_the_threshold_walks() -> None:
    """The documented thresholds are inclusive: a torso at exactly 80% of its planned height
    has not fallen, exactly 10 mm of net slip a step and exactly 5% swing load walk. (The tilt
    and the speed ratio cannot land on theirs: no float up_z has arccos(up_z) = 30 degrees
    exactly, and no float r has |r - 1| = 0.1 exactly.)"""
    load = _walk()
    load["steady"] = np.array([0.70, 0.71])  # one single-support tick, the left sole swinging
    load["force"][70, 0] = _exactly(SWING_LOAD)
    m = _score(_walk(drop=FALL_HEIGHT), _walk(creep=4 * NET_SLIP), load)
    assert m.net_slip[1] == NET_SLIP and m.swing_load[2] == SWING_LOAD  # exact, as built
    np.testing.assert_array_equal(m.walks, [True, True, True])
    assert not m.fell[0]


def test_measured_criteria_are_the_broken_values() -> None:
    """Each criterion's metric reads back what was put in (so each threshold is tested where it
    is meant to be)."""
    m = _score(_walk(speed_ratio=0.87), _walk(swing_load=0.07), _walk(creep=0.02),
               _walk(tilt_deg=10.0))  # fmt: skip
    np.testing.assert_allclose(m.speed_ratio[0], 0.87, rtol=1e-9)
    np.testing.assert_allclose(m.swing_load[1], 0.07, rtol=1e-9)
    np.testing.assert_allclose(m.net_slip[2], 0.02 / 4, rtol=1e-9)  # 4 planned steps
    np.testing.assert_allclose(m.slip[2], 0.02, rtol=1e-9)  # the path length, all of it
    np.testing.assert_allclose(m.max_tilt[3], math.radians(10.0), rtol=1e-6)
    np.testing.assert_allclose(m.max_tilt[:3], 0.0, atol=1e-7)


def test_a_flagged_plan_does_not_walk() -> None:
    m = _score(_walk(flagged=True), _walk())
    np.testing.assert_array_equal(m.flagged, [True, False])
    np.testing.assert_array_equal(m.walks, [False, True])
    assert not m.fell.any()


def test_a_fall_is_timed_at_its_first_tick() -> None:
    m = _score(_walk(), _walk(drop=0.5), _walk(tilt_deg=45.0))
    np.testing.assert_array_equal(m.fell, [False, True, True])
    np.testing.assert_array_equal(m.walks, [True, False, False])
    np.testing.assert_allclose(m.fall_time[1:], LATE)
    assert np.isnan(m.fall_time[0])
    np.testing.assert_allclose(m.speed_ratio, 1.0, rtol=1e-12)  # fell after the steady steps
    np.testing.assert_allclose(m.max_tilt[2], math.radians(45.0), rtol=1e-9)


def test_a_torso_upside_down_or_rounded_past_upright() -> None:
    """up_z = cos(tilt) read off a quaternion can stray past +-1 by rounding: past 1 it is
    upright (no NaN tilt), past -1 upside down (fallen)."""
    up, down = _walk(), _walk()
    up["up_z"][:] = 1.0 + 1e-12
    down["up_z"][200] = -1.0 - 1e-9
    m = _score(up, down)
    np.testing.assert_array_equal(m.fell, [False, True])
    np.testing.assert_allclose(m.max_tilt, [0.0, math.pi])
    assert m.walks[0]


def test_a_fall_in_the_steady_steps_has_no_speed_and_scores_the_walk_before_it() -> None:
    w = _walk()
    w["q"][:] = 0.31  # 0.01 rad off the plan
    w["torso_pos"][150:, 2] = 0.0  # down at t = 1.5 s, before the steady window ends
    w["q"][150:] = 1.0  # what happens after the fall is not the walk's
    w["moment"][150:] = 0.0  # the COP jumps to the origin: not scored either
    w["sole_pos"][150:] += 1.0  # nor the slip
    at_end = _walk()
    at_end["torso_pos"][250:, 2] = 0.0  # down at the last tick of the steady window
    m = _score(w, at_end)
    assert m.fell.all() and not m.walks.any()
    np.testing.assert_allclose(m.fall_time, [1.5, STEADY[1]])
    assert np.isnan(m.forward_speed).all() and np.isnan(m.speed_ratio).all()
    np.testing.assert_allclose(m.joint_rmse[0], 0.01, rtol=1e-9)
    np.testing.assert_allclose([m.cop_rmse[0], m.cop_rmse_world[0], m.slip[0], m.net_slip[0]],
                               0.0, atol=1e-12)  # fmt: skip


def test_a_fall_at_the_first_tick_scores_that_tick_alone() -> None:
    w = _walk()
    w["q"][0] += 0.05  # the first tick, 0.05 rad off
    w["q"][1:] += 1.0
    w["torso_pos"][1:, 2] = 0.0  # down from the second tick on
    m = _score(w)
    np.testing.assert_allclose(m.fall_time, [0.01])
    np.testing.assert_allclose(m.joint_rmse, [0.05], rtol=1e-9)


def test_a_diverged_rollout_is_a_fall() -> None:
    w = _walk()
    w["torso_pos"][200:] = np.nan
    m = _score(_walk(), w)
    np.testing.assert_array_equal(m.fell, [False, True])
    np.testing.assert_array_equal(m.walks, [True, False])
    np.testing.assert_allclose(m.fall_time[1], 2.0)


def test_a_plan_without_speed_does_not_walk() -> None:
    """NaN metrics compare False: a gait that plans no speed has no speed ratio and no verdict
    of walking, however still it stands; and scoring it warns of nothing."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        m = _score(_walk(planned_speed=0.0, speed_ratio=0.0), _walk(planned_speed=0.0), _walk())
    assert np.isnan(m.speed_ratio[:2]).all() and not m.walks[:2].any() and m.walks[2]
    np.testing.assert_allclose(m.forward_speed[1], V)  # it moves, but planned not to


def test_swing_load_over_the_steady_single_support_ticks() -> None:
    """The window is [start, end) of the steady steps, single-support ticks only; no such tick
    leaves the swing load undefined (NaN: not walking)."""
    ws = [_walk() for _ in range(4)]
    for w in ws:
        w["force"][70, 0] = 0.04 * WEIGHT  # the swing (left) sole at t = 0.70 s
        w["force"][71, 0] = 0.10 * WEIGHT  # and at 0.71 s
    ws[0]["steady"] = np.array([0.70, 0.71])  # one tick: 0.70
    ws[1]["steady"] = np.array([0.70, 0.72])  # two ticks
    ws[2]["steady"] = np.array([0.52, 0.58])  # double support only
    m = _score(*ws)
    np.testing.assert_allclose(m.swing_load[:2], [0.04, 0.07], rtol=1e-12)
    assert np.isnan(m.swing_load[2]) and not m.walks[2]
    np.testing.assert_allclose(m.swing_load[3], 0.14 / 160, rtol=1e-12)  # of 160 ticks


def test_net_slip_is_per_stance_phase() -> None:
    """A sole that slides and slides back within one stance phase has no net slip (but its path
    length); slides in two phases of one sole add up whatever their directions; a diagonal
    slide counts its length."""
    back, two, diagonal = _walk(), _walk(), _walk()
    back["sole_pos"][30:40, 0, 0] += 0.005  # out and back within the left's first stance
    two["sole_pos"][30:, 0, 0] += 0.004  # 4 mm forward in the first stance ...
    two["sole_pos"][130:, 0, 0] -= 0.004  # ... and back in the second (1.0 to 1.6 s)
    diagonal["sole_pos"][30:, 1, :2] += [0.003, 0.004]  # the right sole, 5 mm
    m = _score(back, two, diagonal)
    np.testing.assert_allclose(m.net_slip, [0.0, 0.008 / 4, 0.005 / 4], atol=1e-15)
    np.testing.assert_allclose(m.slip, [0.010, 0.008, 0.005], rtol=1e-9)


def test_cop_only_where_the_floor_carries_a_fifth_of_the_weight() -> None:
    """Ticks where the soles carry less than COP_MIN_LOAD (0.2) of the weight have no COP and
    are left out of its errors; from 0.2 on they count."""
    light, loaded, exact = _walk(), _walk(), _walk()
    for w, share in ((light, 0.199), (loaded, 0.201), (exact, None)):
        if share is None:  # all of it on the left sole, exactly a fifth of the weight
            w["force"][10:20] = [0.2 * robot.TOTAL_MASS * CONFIG.gravity, 0.0]
            w["moment"][10:20] = w["force"][10:20, :, None] * w["sole_pos"][10:20, :, :2]
        else:
            w["force"][10:20] *= share  # in the double support of the start ...
            w["moment"][10:20] *= share
        w["moment"][10:20, :, 0] += 0.05 * w["force"][10:20]  # ... the COP 50 mm ahead
    m, trace = _scores(light, loaded, exact)
    assert np.isnan(trace.cop[0, 10:20]).all() and np.isfinite(trace.cop[1:, 10:20]).all()
    np.testing.assert_allclose(m.cop_rmse[0], 0.0, atol=1e-12)
    np.testing.assert_allclose(m.cop_rmse[1], 0.05 * math.sqrt(10 / 301), rtol=1e-9)
    assert m.cop_rmse[2] > 0.01  # the left sole's COP error: counted


def test_joint_and_cop_errors() -> None:
    w = _walk()
    w["q"] += 0.02
    w["moment"][..., 0] += 0.003 * w["force"]  # every COP 3 mm ahead of the plan
    w["sole_pos"][..., 1] += 0.004  # the soles 4 mm left of theirs (the COP with them)
    w["moment"][..., 1] += 0.004 * w["force"]
    m = _score(w, _walk())
    np.testing.assert_allclose(m.joint_rmse, [0.02, 0.0], rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(m.cop_rmse_world, [0.005, 0.0], rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(m.cop_rmse, [0.003, 0.0], rtol=1e-9, atol=1e-15)  # the feet's


def test_peak_torque_ratio_is_per_gait() -> None:
    a, b = _walk(), _walk()
    b["peak_torque"][3] = 1.8  # one joint at 0.9 of its limit
    np.testing.assert_allclose(_score(a, b).peak_torque_ratio, [0.5, 0.9])


def test_trace_is_the_rollout_and_its_plan() -> None:
    w = _walk(tilt_deg=10.0)
    _, trace = _scores(w)
    for name, source in (("torso_pos", "torso_pos"), ("yaw", "yaw"), ("q", "q"),
                         ("q_plan", "q_plan"), ("zmp_plan", "zmp"), ("foot_force", "force"),
                         ("sole_pos", "sole_pos"), ("sole_plan", "sole_plan"),
                         ("contact_plan", "contact"), ("peak_torque", "peak_torque"),
                         ("steady", "steady"), ("t_end", "t_end")):  # fmt: skip
        np.testing.assert_array_equal(getattr(trace, name)[0], w[source], err_msg=name)
    np.testing.assert_array_equal(trace.t, w["t"])
    np.testing.assert_allclose(trace.tilt[0].max(), math.radians(10.0), rtol=1e-6)
    np.testing.assert_allclose(trace.torso_z_plan[0], HIP_Z + robot.HIP_OFFSET_Z)
    cop = np.sum(w["moment"], axis=1) / WEIGHT
    np.testing.assert_allclose(trace.cop[0], cop, atol=1e-12)
    assert trace.qpos is None  # observed without qpos
    w["qpos"] = np.arange(len(w["t"]) * 3.0).reshape(-1, 3)
    np.testing.assert_array_equal(_scores(w)[1].qpos[0], w["qpos"])


def test_thresholds_are_the_documented_ones() -> None:
    assert sim_metrics.FALL_HEIGHT_FRACTION == FALL_HEIGHT
    assert sim_metrics.FALL_TILT_DEG == FALL_TILT_DEG
    assert sim_metrics.WALK_SPEED_TOL == SPEED_TOL
    assert sim_metrics.WALK_SWING_LOAD == SWING_LOAD
    assert sim_metrics.WALK_NET_SLIP == NET_SLIP


def test_metrics_table_is_a_row_of_plain_numbers_a_gait() -> None:
    m = _score(_walk(), _walk(drop=0.5))
    rows = sim_metrics.metrics_table(m)
    assert len(rows) == 2 and list(rows[0]) == list(sim_metrics.SimMetrics._fields)
    assert rows[0]["walks"] is True and rows[1]["fell"] is True
    assert type(rows[1]["fall_time"]) is float and rows[1]["fall_time"] == pytest.approx(LATE)
