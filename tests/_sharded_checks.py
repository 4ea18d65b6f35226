"""Checks of naogait_jax.sharding on 4 simulated CPU devices; run by tests/test_sharding.py.

Run in a subprocess (the device count is fixed when JAX starts) as
``XLA_FLAGS=--xla_force_host_platform_device_count=4 python tests/_sharded_checks.py NAME...``;
prints one JSON object of results per check name to stdout, for the test to assert on.
"""

from __future__ import annotations

import json
import sys

import jax
import jax.numpy as jnp
import numpy as np

import naogait_jax as ng
from naogait_jax import sharding as shd
from naogait_jax.gait.params import GaitParams, bounds_arrays
from naogait_jax.optim.nsga2 import SEED_PRESET, nsga2_init, nsga2_run
from naogait_jax.optim.problems import get_problem

N_DEV = 4


def _spread(x: jax.Array) -> dict:
    """How an array lies: devices holding it and distinct row blocks among its shards."""
    return {
        "n_devices": len(x.sharding.device_set),
        "n_blocks": len({str(s.index) for s in x.addressable_shards}),
    }


def _gaits(n: int, seed: int = 0) -> GaitParams:
    lo, hi = bounds_arrays()
    return GaitParams.from_array(
        jax.random.uniform(jax.random.key(seed), (n, 6), minval=lo, maxval=hi)
    )


def check_placement() -> dict:
    p = shd.shard_population(_gaits(8))
    err = ""
    try:
        shd.shard_population(_gaits(10))
    except ValueError as e:
        err = str(e)
    return {"spread": _spread(p.T), "found": shd.sharding_of(p) is not None, "error": err}


# A short walk, coarsely sampled: the sharding is what is checked, not the pipeline.
SMALL = ng.GaitConfig(n_steps=3, samples_per_step=16, start_samples=16, stop_samples=16)


def check_evaluate() -> dict:
    p = _gaits(64)
    one = ng.evaluate(p, SMALL)
    ps = shd.shard_population(p)
    many = ng.evaluate(ps, SMALL)
    rel = lambda a, b: float(jnp.max(jnp.abs(a - b) / (jnp.abs(b) + 1e-6)))
    return {
        "objectives_rel": rel(many.objectives, one.objectives),
        "violation_abs": float(jnp.max(jnp.abs(many.violation - one.violation))),
        "spread": _spread(many.objectives),
    }


def check_nsga2() -> dict:
    """TNK (constrained), the seed preset: 100 parents over 4 devices, 95 children padded."""
    P = get_problem("tnk")
    kw = dict(
        pop_size=100,
        generations=20,
        key=jax.random.key(7),
        config=SEED_PRESET.config,
        ref_point=P.ref_point,
    )
    one = ng.nsga2(P.fn, P.lower, P.upper, **kw)
    many = ng.nsga2(P.fn, P.lower, P.upper, devices=N_DEV, **kw)
    same = {
        k: bool(np.array_equal(np.asarray(getattr(one, k)), np.asarray(getattr(many, k))))
        for k in ("X", "F", "violation", "rank", "crowding")
    }
    hv_same = bool(np.array_equal(one.history["hypervolume"], many.history["hypervolume"]))
    err = ""
    try:
        ng.nsga2(P.fn, P.lower, P.upper, **{**kw, "pop_size": 102}, devices=N_DEV)
    except ValueError as e:
        err = str(e)
    return {"same": same, "hv_same": hv_same, "spread": _spread(many.X), "error": err}


def check_loop() -> dict:
    """The generation loop: one program, collectives inside, no host transfer while it runs."""
    P = get_problem("zdt1")
    dt = jnp.float32
    lower = jax.device_put(jnp.asarray(P.lower, dt))
    upper = jax.device_put(jnp.asarray(P.upper, dt))
    ref = jax.device_put(jnp.asarray(P.ref_point, dt))
    key = jax.random.key(3)
    cfg = SEED_PRESET.config
    state = nsga2_init(key, P.fn, lower, upper, 100, cfg, devices=N_DEV)
    state, _ = nsga2_run(state, key, P.fn, lower, upper, cfg, 5, ref)  # compile
    jax.block_until_ready(state)
    # Host round trips are what must not happen; placing the key on the mesh is device-to-device.
    with (
        jax.transfer_guard_host_to_device("disallow"),
        jax.transfer_guard_device_to_host("disallow"),
    ):
        state, metrics = nsga2_run(state, key, P.fn, lower, upper, cfg, 5, ref)
        jax.block_until_ready((state, metrics))
    nsga2_mod = sys.modules["naogait_jax.optim.nsga2"]
    sharding = shd.sharding_of(state.X)
    hlo = (
        nsga2_mod._run_jit.lower(state, key, P.fn, lower, upper, cfg, 5, ref, sharding)
        .compile()
        .as_text()
    )
    return {
        "spread": _spread(state.X),
        "generation": int(state.generation),
        "collectives": sum(hlo.count(op) for op in ("all-gather", "all-reduce", "all-to-all")),
        "host_calls": sum(hlo.count(op) for op in ("callback", "outfeed", "infeed")),
    }


def check_refine() -> dict:
    def fn_one(x):
        F, v = get_problem("zdt1", n_var=6).fn(x[None])
        return F[0], v[0]

    X = jax.random.uniform(jax.random.key(5), (16, 6), minval=0.1, maxval=0.9)
    kw = dict(lower=jnp.zeros(6), upper=jnp.ones(6), steps=10)
    one = ng.refine(fn_one, X, **kw)
    many = ng.refine(fn_one, shd.shard_population(X), **kw)
    return {
        "X_abs": float(jnp.max(jnp.abs(one.X - many.X))),
        "F_abs": float(jnp.max(jnp.abs(one.F - many.F))),
        "spread": _spread(many.X),
    }


def check_simulate() -> dict:
    """MJX rollouts of 4 gaits sharded over 4 devices against native MuJoCo (one thread each)."""
    from naogait_jax.sim import rollout as sim

    cfg = ng.GaitConfig(n_steps=2, start_duration=0.5, stop_duration=0.3)
    gaits = np.array(
        [
            [0.6, 0.0, 0.0, 0.19, 0.0, 0.0],  # stand
            [0.8, 0.02, 0.01, 0.185, 0.07, -0.035],  # slow, small steps
            [0.8, 0.02, 0.01, 0.185, 0.07, -0.035],
            [0.5, 0.30, 0.02, 0.19, 0.05, 0.0],  # impossible
        ]
    )
    p = GaitParams(*gaits.T)
    native = sim.simulate(p, cfg, backend="native", settle_time=0.2)
    mjx = sim.simulate(shd.shard_population(p), cfg, backend="mjx", settle_time=0.2)
    fields = ("fell", "flagged", "joint_rmse", "slip", "energy", "peak_torque_ratio")
    return {k: [np.asarray(getattr(m, k), float).tolist() for m in (native, mjx)] for k in fields}


CHECKS = {name[len("check_") :]: f for name, f in globals().items() if name.startswith("check_")}

if __name__ == "__main__":
    assert len(jax.devices()) == N_DEV, jax.devices()
    results = {name: CHECKS[name]() for name in sys.argv[1:]}
    print(json.dumps(results))
