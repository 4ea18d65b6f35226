"""ng.robustness: the share of randomised rollouts that walk (native MuJoCo)."""

import numpy as np
import pytest

import naogait_jax as ng
from naogait_jax.sim import rollout as sim
from naogait_jax.sim.robustness import Perturbations, draws, robustness

# A distribution with nothing random in it: the nominal robot, no push, no noise.
NONE = Perturbations(
    kp_scale=(1, 1), mass_scale=(1, 1), torso_mass_scale=(1, 1), torso_com=0.0,
    friction=(0.7, 0.7), sole_timeconst=(0.005, 0.005), push_impulse=(0, 0),
    tilt_noise=0.0, gyro_noise=0.0, encoder_noise=0.0,
)  # fmt: skip
K = 4


@pytest.mark.slow
def test_a_push_that_topples_the_gait_scores_below_one(front_sample) -> None:
    p = ng.GaitParams(*front_sample[[0, 3]].T)
    kw = dict(n_rollouts=K, key=1, steady_steps=2)
    np.testing.assert_array_equal(robustness(p, perturbations=NONE, **kw), [1.0, 1.0])
    # 4 N s on the 5.2 kg robot, 0.1 s long: about 0.8 m/s, more than any gait here survives.
    shove = NONE._replace(push_impulse=(4.0, 4.0))
    np.testing.assert_array_equal(robustness(p, perturbations=shove, **kw), [0.0, 0.0])


@pytest.mark.slow
def test_same_key_same_numbers_whatever_the_batch(front_sample) -> None:
    """Common random numbers: a gait's score depends on the key and the gait, not on the gaits
    beside it; the same key gives the same numbers."""
    pair = ng.GaitParams(*front_sample[[0, 3]].T)
    alone = ng.GaitParams(*front_sample[[3, 3]].T)
    kw = dict(n_rollouts=K, key=7, steady_steps=2)
    a, walks = robustness(pair, return_walks=True, **kw)
    assert walks.shape == (2, K) and np.array_equal(a, walks.mean(axis=1))
    np.testing.assert_array_equal(robustness(pair, **kw), a)
    np.testing.assert_array_equal(robustness(alone, **kw), [a[1], a[1]])


def test_draws_are_deterministic_and_within_their_ranges() -> None:
    d = draws(64, key=3)
    assert d == draws(64, key=3) and d != draws(64, key=4)
    p = Perturbations()
    kp = np.array([x.error.kp_scale for x in d])
    assert kp.min() >= p.kp_scale[0] and kp.max() <= p.kp_scale[1] and kp.std() > 0.05
    impulse = np.hypot(*np.array([x.push[:2] for x in d]).T)
    assert impulse.max() <= p.push_impulse[1] + 1e-12
    assert all(0 <= x.push[2] < 1 and abs(x.error.torso_com[0]) <= p.torso_com for x in d)


def test_bad_input_is_refused() -> None:
    p = ng.GaitParams(*np.array([[0.9, 0.1, 0.015, 0.18, 0.05, -0.02]]).T)
    with pytest.raises(ValueError, match="n_rollouts"):
        robustness(p, n_rollouts=0)
    with pytest.raises(ValueError, match="friction"):
        robustness(p, perturbations=Perturbations(friction=(1.0, 0.5)))
    with pytest.raises(ValueError, match="push_impulse"):
        robustness(p, perturbations=Perturbations(push_impulse=(-1.0, 0.5)))
    dist = sim.Disturbance(None, np.zeros((1, 4)), np.zeros(3), np.zeros(1, int))
    with pytest.raises(ValueError, match="simulate a disturbance"):
        sim.simulate(p, backend="warp", disturbance=dist)
    with pytest.raises(ValueError, match="positive"):
        sim.sim_model(model_error=sim.ModelError(friction=0.0))


@pytest.mark.slow
def test_robust_problem_adds_the_shortfall_to_feasible_gaits_only(front_sample) -> None:
    """`--robust`'s constraint: a feasible gait's violation grows by min_robustness minus its
    robustness (when short), an infeasible one's stays as the gait problem gives it."""
    import jax.numpy as jnp

    from naogait_jax.gait.params import SEED_TABLE5
    from naogait_jax.gait.problem import gait_problem
    from naogait_jax.sim.robustness import robust_problem

    # A coarsely sampled walk: the constraint's wiring is checked, not the pipeline.
    cfg = ng.GaitConfig(samples_per_step=16, start_samples=16, stop_samples=16)

    marginal = [0.994, 0.044, 0.015, 0.184, 0.035, -0.005]  # low sway: walks, but barely
    X = np.stack([front_sample[0], marginal, SEED_TABLE5.to_array()]).astype(np.float32)
    F0, v0 = (np.asarray(a) for a in gait_problem(cfg)[0](jnp.asarray(X)))
    assert v0[0] == 0 and v0[1] == 0 and v0[2] > 0  # two feasible gaits and the thesis' one
    rp = robust_problem(cfg, K, 0.9, 2, 1)
    F, v = (np.asarray(a) for a in rp.fn(jnp.asarray(X)))
    r = robustness(ng.GaitParams(*X[:2].astype(float).T), K, 1, config=cfg, steady_steps=2)
    assert r[1] < 0.9  # the constraint bites on this one
    np.testing.assert_array_equal(F, F0)
    np.testing.assert_allclose(v[:2], np.maximum(0.9 - r, 0.0), atol=1e-6)
    assert v[2] == v0[2]
    np.testing.assert_array_equal(rp.last["robustness"], r)


@pytest.mark.slow
def test_mjx_and_native_robustness_agree_within_one_rollout(front_sample) -> None:
    """16 gaits (14 of a front and two marginal low-sway ones) x 2 randomised rollouts on MJX
    (float32, each rollout its own model fields, the push as xfrc_applied, the same noise
    streams) and on native MuJoCo: every share within 1/K of the other's."""
    marginal = [[0.994, 0.044, 0.015, 0.184, 0.035, -0.005],
                [0.901, 0.041, 0.018, 0.198, 0.035, -0.006]]  # fmt: skip
    p = ng.GaitParams(*np.vstack([front_sample[:14], marginal]).T)
    kw = dict(n_rollouts=2, key=1, steady_steps=2)
    native = robustness(p, backend="native", **kw)
    mjx = robustness(p, backend="mjx", **kw)
    assert native.min() < 1  # some rollouts fail: the agreement is not only on walks
    assert np.all(np.abs(mjx - native) <= 1 / kw["n_rollouts"] + 1e-12), (native, mjx)
