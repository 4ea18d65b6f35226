"""How often a gait walks on robots that are not the model: randomised rollouts.

`robustness(params, n_rollouts=K, key=...)` rolls every gait out K times, each time on a robot
drawn from `Perturbations` (servo gains, masses, the torso's centre of mass, sole friction and
contact softness), pushed once on the torso during its steady steps and with noise on what
its feedback reads, and returns the share of those rollouts that walk by the "walks" verdict
(`sim.metrics`). The K draws are common to every gait of a call (common random numbers): a
gait's score depends on the key and on the gait alone, not on the batch it came in, so that
an optimiser comparing gaits compares them on the same robots. Native MuJoCo on the CPU
(`mujoco.rollout` with a model a rollout, tick by tick; docs/simulation.md).
"""

from __future__ import annotations

import functools
from typing import Any, NamedTuple

import numpy as np

from naogait_jax.gait.params import GaitConfig, GaitParams
from naogait_jax.sim import rollout as sim
from naogait_jax.sim import servo
from naogait_jax.sim.control_grid import _batch_params, _timeline_fn
from naogait_jax.sim.layout import ModelError, perturbed_model, sim_model
from naogait_jax.sim.metrics import SimMetrics


class Perturbations(NamedTuple):
    """The distribution a randomised rollout is drawn from; (lo, hi) are uniform ranges.

    kp_scale: every servo gain times this (a real NAO's stiffness depends on its battery,
    temperature and wear); mass_scale: every body's mass and inertia; torso_mass_scale: the
    torso's on top (the upper body's load); torso_com [m]: the torso's centre of mass moved by
    up to this forward or back and sideways (each uniform in +-); friction: the soles' sliding
    friction; sole_timeconst [s]: the sole contact's solref time constant (its softness; the
    model's is 5 ms); push_impulse [N s]: a horizontal impulse on the torso, in a uniform
    direction, at a uniform time of the steady steps, over push_duration [s] (0.5 N s moves the
    5.2 kg robot by about 0.1 m/s); tilt_noise [rad], gyro_noise [rad/s], encoder_noise [rad]:
    standard deviations of the noise on the torso's tilt, its rate and the joint angles that
    the feedback reads each tick.
    """

    kp_scale: tuple[float, float] = (0.8, 1.25)
    mass_scale: tuple[float, float] = (0.95, 1.05)
    torso_mass_scale: tuple[float, float] = (0.9, 1.1)
    torso_com: float = 0.010
    friction: tuple[float, float] = (0.5, 1.2)
    sole_timeconst: tuple[float, float] = (0.004, 0.010)
    push_impulse: tuple[float, float] = (0.0, 0.5)
    push_duration: float = 0.1
    tilt_noise: float = 0.0035
    gyro_noise: float = 0.01
    encoder_noise: float = 0.0005


DEFAULT_PERTURBATIONS = Perturbations()


class Draw(NamedTuple):
    """One randomised rollout: the robot, the push and the noise stream."""

    error: ModelError
    push: tuple[
        float, float, float
    ]  # impulse (px, py) [N s], start as a fraction of the steady steps
    seed: int


def _check(p: Perturbations) -> None:
    for name in ("kp_scale", "mass_scale", "torso_mass_scale", "friction", "sole_timeconst"):
        lo, hi = getattr(p, name)
        if not (0 < lo <= hi):
            raise ValueError(f"perturbations.{name} must be a range 0 < lo <= hi, got {(lo, hi)}")
    lo, hi = p.push_impulse
    if not 0 <= lo <= hi:
        raise ValueError(f"perturbations.push_impulse must be 0 <= lo <= hi, got {(lo, hi)}")
    others = (p.torso_com, p.tilt_noise, p.gyro_noise, p.encoder_noise)
    if not (p.push_duration > 0 and all(v >= 0 for v in others)):
        raise ValueError(f"perturbations need push_duration > 0 and non-negative sizes, got {p}")


def draws(n_rollouts: int, key: Any = 0, perturbations: Perturbations | None = None) -> list[Draw]:
    """The n_rollouts randomised robots of a key (an int or a JAX PRNG key), deterministic."""
    p = DEFAULT_PERTURBATIONS if perturbations is None else Perturbations(*perturbations)
    _check(p)
    if isinstance(key, int | np.integer):
        seed = int(key)
    else:  # a JAX key: its raw bits seed the generator
        import jax

        seed = [int(v) for v in np.asarray(jax.random.key_data(key)).ravel()]
    rng = np.random.default_rng(seed)
    uni = lambda r: float(rng.uniform(*r))
    out = []
    for _ in range(n_rollouts):
        error = ModelError(
            kp_scale=uni(p.kp_scale),
            mass_scale=uni(p.mass_scale),
            torso_com=(uni((-p.torso_com, p.torso_com)), uni((-p.torso_com, p.torso_com)), 0.0),
            friction=uni(p.friction),
            torso_mass_scale=uni(p.torso_mass_scale),
            sole_timeconst=uni(p.sole_timeconst),
        )
        size, angle = uni(p.push_impulse), uni((0.0, 2 * np.pi))
        push = (size * np.cos(angle), size * np.sin(angle), float(rng.uniform()))
        out.append(Draw(error, push, int(rng.integers(2**31))))
    return out


def robustness(
    params: GaitParams,
    n_rollouts: int = 32,
    key: Any = 0,
    perturbations: Perturbations | None = None,
    config: GaitConfig | None = None,
    *,
    controller: str = "feedforward+balance",
    balance_gains: servo.BalanceGains | None = None,
    steady_steps: int | None = None,
    backend: str = "auto",
    nthread: int = 2,
    return_metrics: bool = False,
) -> np.ndarray | tuple[np.ndarray, SimMetrics]:
    """(N,) the share of `n_rollouts` randomised rollouts of each gait that walk.

    params: GaitParams with scalar or (N,) fields [SI]; key: an int or a JAX PRNG key (the same
    key gives the same numbers); perturbations: the distribution (default
    `DEFAULT_PERTURBATIONS`); config, controller, balance_gains, steady_steps and nthread as
    `sim.simulate` (default controller "feedforward+balance"; the model file's solver);
    backend: "native", "mjx" (jit + vmap over gaits x rollouts, each rollout its own model
    fields) or "auto" (`sim.default_backend()`: native on a CPU, MJX with an accelerator).
    return_metrics: also every rollout's `SimMetrics`, each field (N, K) (the verdicts `walks`
    among them: why a rollout failed). One batched call of N * K rollouts.
    """
    if not (isinstance(n_rollouts, int | np.integer) and n_rollouts >= 1):
        raise ValueError(f"n_rollouts must be an int >= 1, got {n_rollouts!r}")
    d = draws(int(n_rollouts), key, perturbations)
    pert = DEFAULT_PERTURBATIONS if perturbations is None else Perturbations(*perturbations)
    p = _batch_params(params)
    n, k = int(p.T.shape[0]), len(d)
    config = sim.sim_config(config, steady_steps)
    starts, _ = (np.asarray(a, float) for a in _timeline_fn(config)(p))
    frac = np.array([dr.push[2] for dr in d])
    steady = starts[:, 1], starts[:, config.n_steps]  # the steady steps' start and end [s]
    t0 = steady[0][:, None] + frac[None, :] * (steady[1] - steady[0])[:, None]  # (N, K) [s]
    tiled = GaitParams(*(np.repeat(np.asarray(f, float), k) for f in p))  # gait-major (N * K)
    models = [perturbed_model(sim_model(), dr.error) for dr in d]
    push = np.array([[dr.push[0], dr.push[1], 0.0, pert.push_duration] for dr in d] * n)
    push[:, 2] = t0.ravel()
    dist = sim.Disturbance(
        models=models * n,
        push=push,
        noise=np.array([pert.tilt_noise, pert.gyro_noise, pert.encoder_noise]),
        seed=np.array([dr.seed for dr in d] * n),
    )
    if backend == "auto":
        backend = sim.default_backend()
    m = sim.simulate(tiled, config, controller=controller, balance_gains=balance_gains,
                     backend=backend, nthread=nthread, disturbance=dist)  # fmt: skip
    m = SimMetrics(*(np.asarray(v).reshape(n, k) for v in m))
    share = m.walks.mean(axis=1)
    return (share, m) if return_metrics else share


class RobustProblem(NamedTuple):
    """`robust_problem`'s batch function and what it saw last (for a progress bar)."""

    fn: Any  # X (N, 6) -> (F (N, 3), violation (N,)), jit-able
    last: dict  # "robustness": the (n,) shares of the last batch's feasible gaits


@functools.lru_cache(maxsize=4)
def robust_problem(
    config: GaitConfig, n_rollouts: int, min_robustness: float, steady_steps: int, key: int
) -> RobustProblem:
    """The gait problem (`gait.problem.gait_problem`) with a robustness constraint: a gait that
    is feasible there and walks in fewer than min_robustness of its n_rollouts randomised
    rollouts (`robustness` with this key and steady_steps; the robots are the same for every
    generation) gets the shortfall added to its violation. The rollouts run on the host
    (`jax.pure_callback`), so the function is jit-able but not differentiable. Cached, so that
    its compiled programs are reused."""
    import jax
    import jax.numpy as jnp

    from naogait_jax import xla_options
    from naogait_jax.gait.problem import gait_problem

    fn_gait, _ = gait_problem(config)
    last: dict = {}

    def host(X: np.ndarray, v: np.ndarray) -> np.ndarray:
        X, v = np.asarray(X, float), np.asarray(v, float)
        ok = (v <= 0) & np.all(np.isfinite(X), axis=1)
        r = np.ones(len(X))  # infeasible rows are left as they are
        if ok.any():
            gaits = GaitParams(*X[ok].T)
            r[ok] = robustness(gaits, n_rollouts, key, config=config, steady_steps=steady_steps)
        last["robustness"] = r[ok]
        return r.astype(v.dtype)

    @xla_options.jit
    def fn(X):
        F, v = fn_gait(X)
        r = jax.pure_callback(host, jax.ShapeDtypeStruct(v.shape, v.dtype), X, v)
        return F, v + jnp.maximum(min_robustness - r, 0.0)

    return RobustProblem(fn, last)
