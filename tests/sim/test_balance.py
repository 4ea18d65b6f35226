"""The balance controller's lean integral and the preview family's gains (`sim.servo`)."""

import json
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

from naogait_jax.gait.params import GaitConfig, GaitParams
from naogait_jax.sim import rollout as sim
from naogait_jax.sim import servo

FAST_ROBUST = Path(__file__).parents[2] / "docs" / "gaits" / "fast_robust.json"
DT = 0.01  # [s] the control period
L_ANKLE, R_ANKLE = (4, 5), (10, 11)  # (pitch, roll) JOINTS indices


def _pitched(angle: float) -> np.ndarray:
    """(4,) the torso turned by angle [rad] about world y (forward tilt for angle > 0)."""
    return np.array([np.cos(angle / 2), 0.0, np.sin(angle / 2), 0.0])


def _lean_only(**kw) -> servo.BalanceGains:
    zero = servo.BalanceGains(*([0.0] * len(servo.BalanceGains._fields)))
    return zero._replace(**kw)


def _run(xp, gains, quat, stance, n_ticks: int):
    """n_ticks of feedback_step at a fixed attitude, the joints on their plan."""
    state = servo.feedback_init(xp)
    z = xp.zeros(12)
    for _ in range(n_ticks):
        off, state = servo.feedback_step(
            xp, state, xp.asarray(quat), xp.zeros(3), z, z, z, xp.asarray(stance), gains, DT
        )
    return np.asarray(off), np.asarray(state)


def test_lean_integrates_the_tilt_on_the_stance_ankles_only() -> None:
    """A torso held 0.02 rad forward: after 10 ticks the lean is gain * 0.1 s * 0.02 rad on the
    pitch of the planned stance ankle, nothing on the swing leg nor on roll; in double support
    on both ankles; numpy and jax.numpy alike."""
    g = _lean_only(lean_pitch=3.0, lean_roll=3.0)
    want = 3.0 * 10 * DT * 0.02
    for stance, on in (((1.0, 0.0), [L_ANKLE[0]]), ((0.0, 1.0), [R_ANKLE[0]]),
                       ((1.0, 1.0), [L_ANKLE[0], R_ANKLE[0]])):  # fmt: skip
        off, state = _run(np, g, _pitched(0.02), stance, 10)
        expect = np.zeros(12)
        expect[on] = want
        np.testing.assert_allclose(off, expect, atol=1e-9)
        np.testing.assert_allclose(state, [1.0, want, 0.0], atol=1e-9)
        off_j, _ = _run(jnp, g, _pitched(0.02), stance, 10)
        np.testing.assert_allclose(off_j, off, atol=1e-6)


def test_lean_rolls_with_the_torso_and_stays_in_its_range() -> None:
    """A roll tilt goes to the stance ankle's roll with the attitude loop's sign; a lean held for
    long stops at LEAN_RANGE; with zero gains nothing moves."""
    roll = np.array([np.cos(0.01), np.sin(0.01), 0.0, 0.0])  # 0.02 rad about world x
    _, tilt_roll = servo._tilt(np, roll)
    off, _ = _run(np, _lean_only(lean_roll=2.0), roll, (0.0, 1.0), 5)
    expect = np.zeros(12)
    expect[R_ANKLE[1]] = 2.0 * 5 * DT * tilt_roll
    np.testing.assert_allclose(off, expect, atol=1e-9)
    # the attitude loop turns the same joint the same way for the same tilt
    att = servo.balance_offsets(np, roll, np.zeros(3), _lean_only(ankle_roll=1.0))
    assert np.sign(att[R_ANKLE[1]]) == np.sign(off[R_ANKLE[1]]) != 0
    off, state = _run(np, _lean_only(lean_pitch=50.0), _pitched(0.1), (1.0, 1.0), 20)
    assert state[1] == servo.LEAN_RANGE and off[L_ANKLE[0]] == servo.LEAN_RANGE
    off, state = _run(np, _lean_only(), _pitched(0.1), (1.0, 1.0), 20)
    assert not off.any() and np.array_equal(state, [1.0, 0.0, 0.0])


def test_family_gains() -> None:
    assert servo.family_gains(None) == servo.BalanceGains()
    assert servo.family_gains(GaitConfig()) == servo.BalanceGains()
    assert servo.family_gains(GaitConfig(hip_path="preview")) == servo.PREVIEW_GAINS
    assert servo.PREVIEW_GAINS.lean_pitch > 0 and servo.BalanceGains().lean_pitch == 0


@pytest.fixture(scope="module")
def fast_robust():
    """The committed fast robust gait (docs/gaits/fast_robust.json): params, its config."""
    rec = json.loads(FAST_ROBUST.read_text())
    p = rec["params_SI"]
    params = GaitParams(*(np.array([p[k]]) for k in ("T", "H", "Z1", "Z2", "Y", "Y1")))
    return params, GaitConfig(**rec["gait_config"])


@pytest.mark.slow
def test_the_preview_gains_carry_a_fast_gait_over_a_forward_torso_com(fast_robust) -> None:
    """The committed fast robust gait with the upper body's CoM 15 mm forward: with the thesis
    path's gains the swing foot drags (swing load > 5%); with the preview family's it walks;
    with the lean's sign reversed it fails again. On the nominal robot it walks with both.
    (At 10 mm, since the rotors' inertia is fed forward, the thesis path's gains carry it too.)"""
    params, config = fast_robust
    kw = dict(steady_steps=4, backend="native", controller="feedforward+balance")
    forward = sim.ModelError(torso_com=(0.015, 0.0, 0.0))
    pg = servo.PREVIEW_GAINS
    rev = pg._replace(lean_pitch=-pg.lean_pitch, lean_roll=-pg.lean_roll)
    run = lambda g, e=forward: sim.simulate(params, config, balance_gains=g, model_error=e, **kw)
    thesis, preview, reversed_ = run(servo.BalanceGains()), run(None), run(rev)
    assert not thesis.walks[0] and thesis.swing_load[0] > 0.05, thesis
    assert preview.walks[0], preview
    assert not reversed_.walks[0], reversed_
    for g in (servo.BalanceGains(), None):
        assert run(g, sim.NOMINAL).walks[0]


@pytest.mark.slow
def test_mjx_lean_and_stiff_tracking_agree_with_native(fast_robust, verdicts_agree) -> None:
    """The preview gains on both backends, 6 randomised rollouts of the fast robust gait (its
    own model fields, push and sensor noise each): the same verdicts and metrics within the
    verdict's tolerances."""
    from naogait_jax.sim.robustness import robustness

    params, config = fast_robust
    kw = dict(n_rollouts=6, key=1, config=config, steady_steps=2, return_metrics=True)
    _, a = robustness(params, backend="native", **kw)
    _, b = robustness(params, backend="mjx", **kw)
    verdicts_agree(a, b)
    np.testing.assert_allclose(b.joint_rmse, a.joint_rmse, rtol=0.05)


@pytest.mark.slow
def test_the_rotors_inertia_fed_forward_takes_up_the_swings_lag(fast_robust, monkeypatch):
    """The committed fast gait's swing accelerates the geared rotors with up to a quarter of
    stall torque: fed forward (`servo.commands`' J q̈), the joints follow their plan much
    closer than with the links' load alone, open loop and with the balance loop."""
    params, config = fast_robust
    kw = dict(steady_steps=2, backend="native")
    ctrls = ("feedforward", "feedforward+balance")
    fed = [sim.simulate(params, config, controller=c, **kw).joint_rmse[0] for c in ctrls]
    monkeypatch.setattr(servo, "rotor_inertia", lambda: np.zeros(12))
    links = [sim.simulate(params, config, controller=c, **kw).joint_rmse[0] for c in ctrls]
    assert all(a < 0.75 * b for a, b in zip(fed, links, strict=True)), (fed, links)
