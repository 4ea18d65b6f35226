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


# One gait that barely walks (low sway) and two of a default front; with the push range below
# each survives some of the rollouts and falls in the others.
GAITS = np.array([
    [0.994, 0.044, 0.015, 0.184, 0.035, -0.005],  # low sway: walks on the nominal robot, barely
    [0.0] * 6,  # front_sample[0] (filled in by the fixture)
    [0.0] * 6,  # front_sample[3]
])  # fmt: skip
# A push range that straddles survival: 0.5 N s is the default maximum, 4 N s topples every gait
# of the front; the key's 4 draws are 1.64, 0.81, 0.64 and 0.25 N s (each gait falls to the first).
STRADDLE = NONE._replace(push_impulse=(0.0, 4.0))
KEY = 1


@pytest.fixture(scope="module")
def gaits(front_sample) -> np.ndarray:
    g = GAITS.copy()
    g[1:] = front_sample[[0, 3]]
    return g


@pytest.fixture(scope="module")
def straddled(gaits):
    """robustness of the three gaits (batch 3) under STRADDLE, with every rollout's metrics."""
    kw = dict(n_rollouts=K, key=KEY, steady_steps=2, perturbations=STRADDLE, return_metrics=True)
    return robustness(ng.GaitParams(*gaits.T), **kw)


@pytest.mark.slow
def test_a_push_range_that_straddles_survival_scores_between_zero_and_one(gaits, straddled) -> None:
    share, m = straddled
    assert m.walks.shape == (len(gaits), K) and np.array_equal(share, m.walks.mean(axis=1))
    assert np.all((share > 0) & (share < 1)), share
    assert m.fell[~m.walks].all()  # they fail by falling ...
    assert not m.fell[m.walks].any()
    impulse = np.hypot(*np.array([d.push[:2] for d in draws(K, KEY, STRADDLE)]).T)
    harder = np.argsort(impulse)
    # ... and the harder the push, the fewer survive it
    assert np.all(np.diff(m.walks[:, harder].sum(axis=0).astype(int)) <= 0), m.walks
    kw = dict(n_rollouts=K, key=KEY, steady_steps=2, perturbations=NONE)
    np.testing.assert_array_equal(robustness(ng.GaitParams(*gaits[1:].T), **kw), [1.0, 1.0])


@pytest.mark.slow
def test_same_key_same_numbers_whatever_the_batch(gaits, straddled) -> None:
    """Common random numbers: a gait's rollouts depend on the key and the gait, not on the batch
    it is in or its place there; another key draws other robots."""
    _, m3 = straddled  # the gait of row 2 among three
    kw = dict(n_rollouts=K, steady_steps=2, perturbations=STRADDLE, return_metrics=True)
    alone = ng.GaitParams(*gaits[[2]].T)
    share1, m1 = robustness(alone, key=KEY, **kw)
    assert 0 < share1[0] < 1  # mixed verdicts: the draws, not only the gait, decide
    np.testing.assert_array_equal(m1.walks[0], m3.walks[2])
    np.testing.assert_array_equal(m1.fell[0], m3.fell[2])
    # (the plans are float32: another batch size may round them otherwise, by 1e-6 rad)
    for name in ("forward_speed", "swing_load", "net_slip", "joint_rmse", "energy"):
        np.testing.assert_allclose(getattr(m1, name)[0], getattr(m3, name)[2], rtol=1e-3,
                                   atol=1e-6, err_msg=name)  # fmt: skip
    _, other = robustness(alone, key=KEY + 1, **kw)
    assert np.abs(other.energy / m1.energy - 1).max() > 1e-2


# Each component of the distribution alone, fixed at a size that shows: (its Perturbations
# fields, the metric it moves, the least factor it moves it by (< 1: down), measured in the
# comment); on front_sample[3], the nominal robot, 2 steady steps.
COMPONENTS = {
    "servo gain": (dict(kp_scale=(0.7, 0.7)), "joint_rmse", 1.15),  # x1.31
    "mass": (dict(mass_scale=(1.1, 1.1)), "energy", 1.04),  # x1.09
    "torso mass": (dict(torso_mass_scale=(1.3, 1.3)), "energy", 1.06),  # x1.13
    "torso CoM": (dict(torso_com=0.02), "max_tilt", 0.93),  # x0.86
    "friction": (dict(friction=(0.2, 0.2)), "slip", 3.0),  # x7.9
    "contact softness": (dict(sole_timeconst=(0.02, 0.02)), "slip", 1.25),  # x1.61
    "push": (dict(push_impulse=(1.0, 1.0)), "max_tilt", 1.5),  # x2.03
    "tilt noise": (dict(tilt_noise=0.02), "peak_torque_ratio", 1.05),  # x1.12
    "gyro noise": (dict(gyro_noise=0.2), "energy", 1.02),  # x1.047
    "encoder noise": (dict(encoder_noise=0.01), "energy", 1.02),  # x1.037
}


@pytest.mark.slow
def test_each_perturbation_alone_moves_the_walk(front_sample) -> None:
    g = ng.GaitParams(*front_sample[[3]].T)
    kw = dict(n_rollouts=1, key=5, steady_steps=2, return_metrics=True)
    _, base = robustness(g, perturbations=NONE, **kw)
    for label, (fields, metric, factor) in COMPONENTS.items():
        _, m = robustness(g, perturbations=NONE._replace(**fields), **kw)
        ratio = float(getattr(m, metric)[0, 0] / getattr(base, metric)[0, 0])
        assert ratio >= factor if factor > 1 else ratio <= factor, (label, metric, ratio)


@pytest.mark.slow
def test_balance_gains_reach_the_rollouts(front_sample) -> None:
    """robustness(balance_gains=): zero gains are the feed-forward alone (the noise reaches only
    the feedback), the default gains another walk."""
    from naogait_jax.sim import servo

    g = ng.GaitParams(*front_sample[[3]].T)
    kw = dict(n_rollouts=1, key=5, steady_steps=2, return_metrics=True)
    zero = servo.BalanceGains(*([0.0] * len(servo.BalanceGains._fields)))
    _, on = robustness(g, **kw)
    _, off = robustness(g, balance_gains=zero, **kw)
    _, ff = robustness(g, controller="feedforward", **kw)
    for name in ("forward_speed", "joint_rmse", "energy"):
        np.testing.assert_allclose(getattr(off, name), getattr(ff, name), rtol=1e-6, err_msg=name)
    assert abs(float(on.energy[0, 0] / off.energy[0, 0]) - 1) > 1e-2


def test_each_component_reaches_its_draws() -> None:
    """A distribution collapsed to a point draws that point, component by component."""
    point = Perturbations(
        kp_scale=(0.7, 0.7), mass_scale=(1.1, 1.1), torso_mass_scale=(1.3, 1.3),
        torso_com=0.0, friction=(0.2, 0.2), sole_timeconst=(0.02, 0.02), push_impulse=(1.5, 1.5),
    )  # fmt: skip
    for d in draws(8, key=2, perturbations=point):
        e = d.error
        assert (e.kp_scale, e.mass_scale, e.torso_mass_scale) == (0.7, 1.1, 1.3)
        assert (e.friction, e.sole_timeconst, e.torso_com) == (0.2, 0.02, (0.0, 0.0, 0.0))
        np.testing.assert_allclose(np.hypot(*d.push[:2]), 1.5)
    com = np.array([d.error.torso_com for d in draws(64, 2, point._replace(torso_com=0.02))])
    assert np.all(np.abs(com[:, :2]) <= 0.02) and np.all(com.std(axis=0)[:2] > 0.005)


def test_perturbed_model_leaves_the_cached_model_as_it_was() -> None:
    from naogait_jax.sim.layout import ModelError, perturbed_model, sim_model

    m = sim_model()
    fields = ("actuator_gainprm", "actuator_biasprm", "body_mass", "body_inertia", "body_ipos",
              "geom_friction", "geom_solref")  # fmt: skip
    before = {f: getattr(m, f).copy() for f in fields}
    e = ModelError(kp_scale=0.8, mass_scale=1.05, torso_com=(0.01, -0.01, 0.0), friction=0.3,
                   torso_mass_scale=1.2, sole_timeconst=0.009)  # fmt: skip
    p = perturbed_model(m, e)
    assert sim_model() is m
    for f in fields:
        np.testing.assert_array_equal(getattr(m, f), before[f], err_msg=f)
        assert not np.array_equal(getattr(p, f), before[f]), f  # ... and the copy has the error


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
def test_mjx_and_native_robustness_agree_rollout_by_rollout(front_sample, verdicts_agree) -> None:
    """8 gaits (6 of a front and two marginal low-sway ones) x 4 randomised rollouts on MJX
    (float32, each rollout its own model fields, the push as xfrc_applied, the same noise
    streams) and on native MuJoCo: the same verdict rollout by rollout, the same falls, and
    the verdict's metrics within their tolerances."""
    marginal = [[0.994, 0.044, 0.015, 0.184, 0.035, -0.005],
                [0.901, 0.041, 0.018, 0.198, 0.035, -0.006]]  # fmt: skip
    p = ng.GaitParams(*np.vstack([front_sample[[0, 3, 7, 10, 14, 19]], marginal]).T)
    kw = dict(n_rollouts=4, key=1, steady_steps=2, return_metrics=True)
    native, a = robustness(p, backend="native", **kw)
    mjx, b = robustness(p, backend="mjx", **kw)
    assert 0 < a.walks.sum() < a.walks.size  # rollouts of both verdicts ...
    assert np.any((native > 0) & (native < 1))  # ... within a gait too
    verdicts_agree(a, b)
    assert np.mean(a.walks == b.walks) >= 31 / 32
    np.testing.assert_allclose(mjx, native, atol=1 / 4 + 1e-12)
