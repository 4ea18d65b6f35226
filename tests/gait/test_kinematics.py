"""Leg kinematics against MuJoCo, the D-H tables, round trips, gradients and bad input."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from jax.test_util import check_grads

from naogait_jax.gait import dh, kinematics, robot
from naogait_jax.sim import model

FK_TOL = 2e-6  # [m] and rotation-matrix entries, float32 against MuJoCo's float64
ROUNDTRIP_TOL = 2e-5  # float32 FK(IK(FK(q))) vs FK(q)


@pytest.fixture(scope="module")
def mj(nao_model):
    return nao_model, mujoco.MjData(nao_model)


def _random_q(rng, side, n):
    lim = robot.joint_limits(side)
    return rng.uniform(lim[:, 0], lim[:, 1], size=(n, 6))


def _set_pose(m, d, q12, torso_pos=(0.0, 0.0, 0.0)):
    d.qpos[:] = model.qpos_from_joint_angles(
        m, q12, np.asarray(torso_pos), np.array([1.0, 0, 0, 0])
    )
    mujoco.mj_kinematics(m, d)
    mujoco.mj_comPos(m, d)


@pytest.mark.parametrize("side", robot.SIDES)
def test_fk_matches_mujoco(mj, side):
    m, d = mj
    rng = np.random.default_rng(0)
    qs = _random_q(rng, side, 50)
    fk = jax.jit(lambda q: kinematics.leg_fk(q, side))(jnp.asarray(qs, jnp.float32))
    site = model.site_id(m, "l_ankle" if side == "left" else "r_ankle")
    for q, T in zip(qs, np.asarray(fk), strict=True):
        q12 = np.zeros(12)
        q12[:6] = q if side == "left" else 0.0
        q12[6:] = q if side == "right" else 0.0
        _set_pose(m, d, q12)
        np.testing.assert_allclose(T[:3, 3], d.site_xpos[site], atol=FK_TOL)
        np.testing.assert_allclose(T[:3, :3], d.site_xmat[site].reshape(3, 3), atol=FK_TOL)


@pytest.mark.slow
def test_link_coms_and_whole_body_com_match_mujoco(mj):
    m, d = mj
    rng = np.random.default_rng(1)
    torso = np.array([0.1, -0.2, 0.33])
    T = np.eye(4)
    T[:3, 3] = torso
    for _ in range(10):
        q12 = np.concatenate([_random_q(rng, "left", 1)[0], _random_q(rng, "right", 1)[0]])
        _set_pose(m, d, q12, torso)
        frames = kinematics.body_frames(jnp.asarray(q12), jnp.asarray(T))
        coms = np.asarray(kinematics.body_coms(frames))
        for i, name in enumerate(kinematics.BODY_NAMES):
            np.testing.assert_allclose(coms[i], d.xipos[model.body_id(m, name)], atol=FK_TOL)
        com = np.asarray(kinematics.whole_body_com(jnp.asarray(q12), jnp.asarray(T)))
        np.testing.assert_allclose(com, d.subtree_com[model.body_id(m, "torso")], atol=FK_TOL)


@pytest.mark.parametrize("side", robot.SIDES)
def test_dh_table_equals_chain(side):
    rng = np.random.default_rng(2)
    for q in _random_q(rng, side, 20):
        np.testing.assert_allclose(
            dh.nao_dh_fk(jnp.asarray(q), side), kinematics.leg_fk(q, side), atol=1e-6
        )


def test_seed_closed_form_against_table3():
    """Pin down where the seed's printed section 1.2 formula departs from its Table 3."""
    rng = np.random.default_rng(3)
    swapped = slice(0, 6)
    Rx_pi = np.diag([1.0, -1.0, -1.0])
    with jax.enable_x64(True):
        for theta in rng.uniform(-2, 2, size=(20, 6)):
            printed = np.asarray(dh.seed_closed_form_fk(jnp.asarray(theta)))
            chain = np.asarray(dh.seed_table3_chain(jnp.asarray(theta), swapped))
            # The chain with the 102.9 and 100 mm lengths exchanged (rows 3 and 4)...
            table = robot.SEED_DH_TABLE.copy()
            table[[2, 3], 1] = table[[3, 2], 1]
            T = np.eye(4)
            for i, (alpha, a, d_) in enumerate(table[:6]):
                T = T @ np.asarray(dh.modified_dh_transform(alpha, a, theta[i], d_))
            # ...seen in a frame turned by pi about x, gives the printed position exactly,
            np.testing.assert_allclose(printed[:3, 3], Rx_pi @ T[:3, 3], atol=1e-12)
            # which differs from the table as printed,
            assert np.abs(printed[:3, 3] - chain[:3, 3]).max() > 1e-4
            # and the printed rotation part is not a rotation matrix.
            R = printed[:3, :3]
            assert abs(np.linalg.det(R) - 1.0) > 1e-3 or np.abs(R.T @ R - np.eye(3)).max() > 1e-3


@st.composite
def _reachable_config(draw):
    side = draw(st.sampled_from(robot.SIDES))
    lim = robot.joint_limits(side)
    q = [draw(st.floats(float(lo), float(hi))) for lo, hi in lim]
    q[3] = draw(st.floats(0.05, float(lim[3, 1])))  # keep away from the stretched singularity
    return side, np.asarray(q)


@pytest.mark.slow
@settings(max_examples=60, deadline=None)
@given(_reachable_config())
def test_ik_inverts_fk(case):
    side, q = case
    T = kinematics.leg_fk(jnp.asarray(q, jnp.float32), side)
    sol = kinematics.leg_ik_reach(T, side, q[0])
    assert float(sol.out_of_reach) == 0.0
    T2 = kinematics.leg_fk(sol.q, side)
    np.testing.assert_allclose(np.asarray(T2), np.asarray(T), atol=ROUNDTRIP_TOL)


@pytest.mark.slow
@pytest.mark.parametrize("side", robot.SIDES)
def test_unreachable_target_is_finite_and_flagged(side):
    sign = robot.side_sign(side)
    for z, miss in [(-0.50, 0.50 - 0.085 - robot.LEG_LENGTH), (-0.085, None)]:
        T = jnp.eye(4).at[:3, 3].set(jnp.asarray([0.0, sign * 0.05, z]))
        sol = kinematics.leg_ik_reach(T, side)
        assert np.all(np.isfinite(np.asarray(sol.q)))
        assert float(sol.out_of_reach) > 0.0
        if miss is not None:
            assert float(sol.out_of_reach) == pytest.approx(miss, abs=1e-5)
        g = jax.grad(lambda zz, T=T: kinematics.leg_ik(T.at[2, 3].set(zz), side).sum())(z)
        assert np.isfinite(float(g))


@pytest.mark.slow
def test_gradients_against_finite_differences():
    with jax.enable_x64(True):
        q = jnp.asarray([0.1, 0.05, -0.4, 0.8, -0.4, -0.05])
        check_grads(lambda x: kinematics.leg_fk(x, "left"), (q,), order=1, modes=("fwd", "rev"))
        T = kinematics.leg_fk(q, "right")
        check_grads(lambda P: kinematics.leg_ik(P, "right", 0.1), (T,), order=1, modes=("rev",))


def test_batched_and_jit_compiles_once():
    traces = []

    def fk(q):
        traces.append(1)
        return kinematics.leg_fk(q, "left")

    f = jax.jit(fk)
    rng = np.random.default_rng(4)
    a = f(jnp.asarray(_random_q(rng, "left", 8), jnp.float32))
    f(jnp.asarray(_random_q(rng, "left", 8), jnp.float32))
    assert a.shape == (8, 4, 4) and len(traces) == 1


@pytest.mark.slow
def test_float64_agrees_with_float32():
    rng = np.random.default_rng(5)
    q = _random_q(rng, "left", 4)
    f32 = np.asarray(kinematics.leg_fk(jnp.asarray(q, jnp.float32), "left"))
    with jax.enable_x64(True):
        T64 = kinematics.leg_fk(jnp.asarray(q, jnp.float64), "left")
        assert T64.dtype == jnp.float64
        q64 = kinematics.leg_ik(T64, "left", jnp.asarray(q[:, 0]))
        np.testing.assert_allclose(np.asarray(kinematics.leg_fk(q64, "left")), T64, atol=1e-10)
    np.testing.assert_allclose(f32, np.asarray(T64), atol=1e-6)


def test_bad_input():
    with pytest.raises(ValueError, match="side"):
        kinematics.leg_fk(jnp.zeros(6), "middle")
    with pytest.raises(ValueError, match="shape"):
        kinematics.leg_fk(jnp.zeros(5), "left")
    with pytest.raises(ValueError, match="shape"):
        kinematics.leg_ik(jnp.zeros((3, 3)), "left")
    with pytest.raises(ValueError, match="side"):
        kinematics.leg_ik(jnp.eye(4), "up")
