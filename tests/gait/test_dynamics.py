"""ZMP closed forms, the support polygon, and joint torques against MuJoCo's inverse dynamics."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from naogait_jax.gait import dynamics, kinematics, plan, zmp
from naogait_jax.gait.params import GaitConfig, GaitParams
from naogait_jax.gait.trajectory import hip_position, sample_times, timeline
from naogait_jax.sim import model, servo

TORQUE_TOL = 1e-8  # [N m], float64 against mj_inverse
SMALL = GaitConfig(n_steps=3, samples_per_step=16, start_samples=16, stop_samples=16)


def test_static_zmp_is_com_projection():
    rng = np.random.default_rng(0)
    m = rng.uniform(0.1, 3.0, 13)
    pos = rng.normal(size=(13, 3))
    z = zmp.multibody_zmp(jnp.asarray(m), jnp.asarray(pos), jnp.zeros((13, 3)))
    com = (m[:, None] * pos).sum(0) / m.sum()
    np.testing.assert_allclose(np.asarray(z), com[:2], rtol=1e-5)


def test_cart_table_single_point_mass():
    x, y, h, xdd, ydd, g = 0.03, -0.01, 0.3, 1.2, -0.4, 9.81
    z = zmp.multibody_zmp(
        jnp.asarray([2.0]), jnp.asarray([[x, y, h]]), jnp.asarray([[xdd, ydd, 0.0]]), g
    )
    np.testing.assert_allclose(np.asarray(z), [x - h * xdd / g, y - h * ydd / g], rtol=1e-6)


def test_support_polygon_distance():
    c_l, c_r = jnp.asarray([0.0, 0.0556]), jnp.asarray([0.1, -0.0556])
    both = jnp.asarray([True, True])
    # Centre of one sole in single support: half the sole width inside.
    d = zmp.support_signed_distance(c_l, c_l, c_r, jnp.asarray([True, False]))
    assert float(d) == pytest.approx(0.0444, abs=1e-6)
    # The midpoint of the two soles is inside their hull, outside each sole's own rectangle.
    mid = 0.5 * (c_l + c_r)
    assert float(zmp.support_signed_distance(mid, c_l, c_r, both)) > 0.0
    assert float(zmp.support_signed_distance(mid, c_l, c_r, jnp.asarray([True, False]))) < 0.0
    # Far in front and to the left: the distance to the nearest hull vertex, the right sole's
    # front-left corner (the left sole's is farther).
    p = jnp.asarray([0.5, 0.2])
    corner = np.array([0.1 + 0.08, -0.0556 + 0.0444])
    d_far = zmp.support_signed_distance(p, c_l, c_r, both)
    assert float(d_far) == pytest.approx(-np.linalg.norm(np.asarray(p) - corner), abs=1e-6)


@pytest.mark.slow
@pytest.mark.parametrize("sample", [5, 40, 52, 75])
def test_torques_match_mj_inverse(sample):
    """Each base foot's torques equal MuJoCo's inverse dynamics with that foot carrying the robot.

    mj_inverse gives qfrc_inverse = tau + J_foot^T f: the free joint's six rows have no actuator,
    so they determine the foot wrench f, and the joint rows then give tau.
    """
    with jax.enable_x64(True):
        m = model.load_model()
        armature = m.dof_armature.copy()
        # The planner's rigid-body model: no armature, damping, contacts or HipYawPitch tie.
        m.dof_armature[:] = 0.0
        m.dof_damping[:] = 0.0
        m.opt.disableflags |= (
            mujoco.mjtDisableBit.mjDSBL_CONTACT | mujoco.mjtDisableBit.mjDSBL_EQUALITY
        )
        d = mujoco.MjData(m)
        p = GaitParams(*(jnp.asarray(v) for v in (0.8, 0.06, 0.015, 0.19, 0.06, -0.02)))
        tl = timeline(p, SMALL)
        t = sample_times(tl, SMALL)[sample]
        s = plan.walk_state(p, t, SMALL)
        torso = np.asarray(s.hip) + np.array([0.0, 0.0, 0.085])
        torso_vel = jax.jvp(lambda tt: hip_position(tl, tt), (t,), (jnp.ones_like(t),))[1]
        jd = model.joint_dof_indices(m)
        d.qpos[:] = model.qpos_from_joint_angles(
            m, np.asarray(s.q), torso, np.array([1.0, 0, 0, 0])
        )
        d.qvel[:] = 0.0
        d.qacc[:] = 0.0
        d.qvel[0:3] = np.asarray(torso_vel)  # the torso translates without rotating
        d.qacc[0:3] = np.asarray(s.torso_acc)
        d.qvel[jd] = np.asarray(s.qd)
        d.qacc[jd] = np.asarray(s.qdd)
        mujoco.mj_inverse(m, d)
        bm = kinematics.body_motion(s.q, s.qd, s.qdd, jnp.asarray(torso), s.torso_acc)
        for share, foot in [(1.0, "l_foot"), (0.0, "r_foot")]:
            jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
            mujoco.mj_jacBody(m, d, jacp, jacr, model.body_id(m, foot))
            J = np.vstack([jacp, jacr])
            f = np.linalg.solve(J[:, :6].T, d.qfrc_inverse[:6])
            tau_mj = d.qfrc_inverse[jd] - J[:, jd].T @ f
            tau = np.asarray(dynamics.joint_torques(bm, jnp.asarray(share)))
            np.testing.assert_allclose(tau, tau_mj, atol=TORQUE_TOL)
        # What the servos feed forward on top (servo.commands): the geared rotors' inertia, the
        # model file's armature, which the same motion needs in MuJoCo's inverse dynamics.
        m.dof_armature[:] = armature
        rigid = d.qfrc_inverse.copy()
        mujoco.mj_inverse(m, d)
        rotor = servo.rotor_inertia() * np.asarray(s.qdd)
        assert np.abs(rotor).max() > 1e-3  # [N m]: far above the tolerance at every sample
        np.testing.assert_allclose(d.qfrc_inverse[jd] - rigid[jd], rotor, atol=TORQUE_TOL)
        np.testing.assert_allclose(d.qfrc_inverse[:6], rigid[:6], atol=TORQUE_TOL)
        # The plan's torque blends the two bases by its load share.
        lam = float(s.load_left)
        blend = lam * np.asarray(dynamics.joint_torques(bm, 1.0)) + (1 - lam) * np.asarray(
            dynamics.joint_torques(bm, 0.0)
        )
        np.testing.assert_allclose(np.asarray(s.tau), blend, atol=1e-10)
        # The ZMP summed inside the joint loop is the bodies' multibody ZMP.
        z = zmp.multibody_zmp(jnp.asarray(kinematics.BODY_MASSES), s.com, s.com_acc)
        np.testing.assert_allclose(np.asarray(s.zmp), np.asarray(z), atol=1e-12)


@pytest.mark.slow
def test_body_accelerations_are_time_derivatives():
    """Recursive body kinematics equals second derivatives of the body frames (autodiff)."""
    with jax.enable_x64(True):
        p = GaitParams(*(jnp.asarray(v) for v in (0.7, 0.07, 0.02, 0.185, 0.05, -0.02)))
        tl = timeline(p, SMALL)

        def coms(t):
            (q, torso), _ = plan._joint_path(tl, t, SMALL)
            T = jnp.eye(4, dtype=q.dtype).at[:3, 3].set(torso)
            return kinematics.body_coms(kinematics.body_frames(q, T))

        for t in (0.3, 1.45, 2.0):
            t = jnp.asarray(t)
            one = jnp.ones_like(t)
            velocity = lambda s, one=one: jax.jvp(coms, (s,), (one,))[1]
            acc = jax.jvp(velocity, (t,), (one,))[1]
            s = plan.walk_state(p, t, SMALL)
            np.testing.assert_allclose(np.asarray(s.com_acc), np.asarray(acc), atol=1e-9)


@pytest.mark.slow
def test_unrolled_joint_loop_equals_rolled():
    """The joint loop unrolled (`kinematics._CHAIN_UNROLL`, a tuning knob) computes what the
    rolled loop (every backend's default) does."""
    rng = np.random.default_rng(3)
    args = [rng.normal(size=12) * s for s in (0.4, 2.0, 20.0)]  # q, qd, qdd [rad, /s, /s^2]
    args += [np.array([0.01, -0.02, 0.3]), np.array([0.5, -0.3, 0.2]), np.array(0.7)]

    def run(unroll):
        saved = kinematics._CHAIN_UNROLL
        kinematics._CHAIN_UNROLL = unroll
        try:
            jax.clear_caches()
            return jax.jit(dynamics.walk_dynamics)(*map(jnp.asarray, args))
        finally:
            kinematics._CHAIN_UNROLL = saved
            jax.clear_caches()

    with jax.enable_x64(True):
        rolled, unrolled = run(1), run(True)
        assert kinematics._chain_unroll() == 1  # the default: the loop
    assert all(np.asarray(a).dtype == np.float64 for a in jax.tree.leaves(rolled))
    for a, b in zip(jax.tree.leaves(rolled), jax.tree.leaves(unrolled), strict=True):
        np.testing.assert_allclose(np.asarray(b), np.asarray(a), rtol=1e-12, atol=1e-12)
