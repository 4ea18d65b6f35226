"""Tests of models/nao_lower.xml and naogait_jax.sim.model against naogait_jax.gait.robot."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest

from naogait_jax.gait import robot
from naogait_jax.sim import model as nm

REPO = Path(__file__).resolve().parents[2]
EXACT = 1e-12  # numbers copied from robot.py through the XML text round-trip exactly
ATOL_KIN = 1e-9  # forward-kinematics composition (a few float64 products)
ROLL = (1, 5)  # HipRoll, AnkleRoll: the mirrored-range joints


@pytest.fixture(scope="module")
def model(nao_model) -> mujoco.MjModel:
    return nao_model


def _zero_pose_data(model: mujoco.MjModel) -> mujoco.MjData:
    """Data with the torso at the world origin, level, all joints at zero, kinematics computed."""
    data = mujoco.MjData(model)
    data.qpos[:] = nm.qpos_from_joint_angles(model, np.zeros(12))
    mujoco.mj_kinematics(model, data)
    return data


def _leg(side: str) -> tuple[str, str]:
    """(body-name prefix, joint-name prefix) of a leg."""
    return ("l_", "L") if side == "left" else ("r_", "R")


# --- loading -------------------------------------------------------------------------------------
def test_loads_in_mujoco_and_mjx(model: mujoco.MjModel) -> None:
    from mujoco import mjx

    assert (model.nq, model.nv, model.nu, model.neq) == (19, 18, 12, 1)
    mx = mjx.put_model(model)
    assert mx.nu == 12


def test_missing_file_gives_clear_error(tmp_path: Path) -> None:
    missing = tmp_path / "nowhere" / "nao.xml"
    with pytest.raises(FileNotFoundError, match=r"model file not found: .*nowhere"):
        nm.load_model(missing)


def test_env_var_overrides_path(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(nm.MODEL_ENV_VAR, str(tmp_path / "absent.xml"))
    with pytest.raises(FileNotFoundError, match="absent.xml"):
        nm.load_model()
    copy = tmp_path / "copy.xml"
    shutil.copy(nm.DEFAULT_MODEL_PATH, copy)
    monkeypatch.setenv(nm.MODEL_ENV_VAR, str(copy))
    assert nm.model_path() == copy
    assert nm.load_model().nu == 12


def test_model_file_is_up_to_date() -> None:
    assert nm.DEFAULT_MODEL_PATH.read_text() == nm.mjcf_text()
    assert nm.mjcf_text() == nm.mjcf_text()  # deterministic
    res = subprocess.run(
        [sys.executable, str(REPO / "scripts" / "make_model.py"), "--check"],
        capture_output=True,
        text=True,
        cwd=REPO,
    )
    assert res.returncode == 0, res.stderr


@pytest.mark.slow
def test_check_detects_stale_file(tmp_path: Path) -> None:
    stale = tmp_path / "nao.xml"
    stale.write_text(nm.mjcf_text().replace("nao_lower", "stale", 1))
    script = str(REPO / "scripts" / "make_model.py")
    res = subprocess.run([sys.executable, script, "--check", "-o", str(stale)], cwd=REPO)
    assert res.returncode == 1
    subprocess.run([sys.executable, script, "-o", str(stale)], cwd=REPO, check=True)
    res = subprocess.run([sys.executable, script, "--check", "-o", str(stale)], cwd=REPO)
    assert res.returncode == 0


def test_options(model: mujoco.MjModel) -> None:
    assert model.opt.timestep == nm.TIMESTEP
    assert model.opt.solver == mujoco.mjtSolver.mjSOL_NEWTON
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert model.opt.iterations == nm.SOLVER_ITERATIONS
    # the control cycle is a whole number of steps
    steps = 1.0 / (robot.CONTROL_RATE_HZ * model.opt.timestep)
    assert steps == pytest.approx(round(steps))


# --- structure -----------------------------------------------------------------------------------
def test_torso_root(model: mujoco.MjModel) -> None:
    t = nm.body_id(model, "torso")
    assert model.body_parentid[t] == 0
    root = nm.joint_id(model, "root")
    assert model.jnt_type[root] == mujoco.mjtJoint.mjJNT_FREE
    assert model.jnt_bodyid[root] == t
    assert model.body_mass[t] == robot.TORSO_MASS
    np.testing.assert_allclose(model.body_ipos[t], robot.TORSO_COM, atol=EXACT)
    np.testing.assert_allclose(model.body_inertia[t], robot.TORSO_INERTIA, rtol=EXACT)
    np.testing.assert_allclose(model.body_iquat[t], [1, 0, 0, 0], atol=EXACT)


@pytest.mark.parametrize("side", robot.SIDES)
def test_leg_chain(model: mujoco.MjModel, side: str) -> None:
    """Bodies, offsets, joint axes, ranges, masses, CoMs and inertias equal robot.py's."""
    bp, jp = _leg(side)
    parent = nm.body_id(model, "torso")
    offsets, axes = robot.joint_offsets(side), robot.joint_axes(side)
    limits, coms = robot.joint_limits(side), robot.link_coms(side)
    for i, link in enumerate(robot.LINK_NAMES):
        b = nm.body_id(model, bp + link)
        assert model.body_parentid[b] == parent
        np.testing.assert_allclose(model.body_pos[b], offsets[i], atol=EXACT)
        np.testing.assert_allclose(model.body_quat[b], [1, 0, 0, 0], atol=EXACT)
        assert model.body_mass[b] == robot.LINK_MASSES[i]
        np.testing.assert_allclose(model.body_ipos[b], coms[i], atol=EXACT)
        np.testing.assert_allclose(model.body_iquat[b], [1, 0, 0, 0], atol=EXACT)
        np.testing.assert_allclose(model.body_inertia[b], robot.LINK_INERTIAS[i], rtol=EXACT)
        j = nm.joint_id(model, jp + robot.LEG_JOINTS[i])
        assert model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE
        assert model.jnt_bodyid[j] == b
        assert model.body_jntnum[b] == 1
        np.testing.assert_allclose(model.jnt_pos[j], 0.0, atol=EXACT)  # at the body origin
        np.testing.assert_allclose(model.jnt_axis[j], axes[i], atol=EXACT)
        assert model.jnt_limited[j]
        np.testing.assert_allclose(model.jnt_range[j], limits[i], atol=EXACT)
        parent = b


def test_all_joints_present_in_nao_order(model: mujoco.MjModel) -> None:
    hinges = [
        mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j)
        for j in range(model.njnt)
        if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE
    ]
    assert tuple(hinges) == robot.JOINTS
    np.testing.assert_allclose(
        model.jnt_range[[nm.joint_id(model, j) for j in robot.JOINTS]], robot.JOINT_LIMITS
    )


def test_joint_ranges_within_seed_and_urdf(model: mujoco.MjModel) -> None:
    """Every range the model, the planner and the exports use lies inside both the seed's
    Table 2 and the NAO V5 URDF, each leg inside its own side's, and is the widest such range
    (their intersection)."""
    mirror = lambda t: np.where(np.isin(np.arange(6), ROLL)[:, None], -t[:, ::-1], t)
    sides = {
        "L": (robot.JOINT_LIMITS_SEED_LEFT, robot.JOINT_LIMITS_URDF_V5_LEFT),
        "R": (mirror(robot.JOINT_LIMITS_SEED_LEFT), robot.JOINT_LIMITS_URDF_V5_RIGHT),
    }
    for side, both in sides.items():
        lim = model.jnt_range[[nm.joint_id(model, side + j) for j in robot.LEG_JOINTS]]
        np.testing.assert_array_equal(lim, robot.joint_limits("left" if side == "L" else "right"))
        for table in both:
            assert np.all(lim[:, 0] >= table[:, 0]) and np.all(lim[:, 1] <= table[:, 1]), side
        assert np.all(np.isclose(lim[:, 0], both[0][:, 0]) | np.isclose(lim[:, 0], both[1][:, 0]))
        assert np.all(np.isclose(lim[:, 1], both[0][:, 1]) | np.isclose(lim[:, 1], both[1][:, 1]))
        assert lim[2, 0] == pytest.approx(-1.53589)  # HipPitch: the V5 stops where Table 2 does not
    # RAnklePitch: the V5 URDF's own range, not the left's (3.1 mrad less dorsiflexion)
    r_ankle = model.jnt_range[nm.joint_id(model, "RAnklePitch")]
    assert r_ankle[0] == pytest.approx(-1.1863) and r_ankle[1] <= 0.932006


def test_right_ranges_mirror_the_left_but_at_the_ankle_pitch(model: mujoco.MjModel) -> None:
    for i in range(6):
        lo = model.jnt_range[nm.joint_id(model, "L" + robot.LEG_JOINTS[i])]
        ro = model.jnt_range[nm.joint_id(model, "R" + robot.LEG_JOINTS[i])]
        expect = -lo[::-1] if i in ROLL else lo
        if robot.LEG_JOINTS[i] != "AnklePitch":
            np.testing.assert_allclose(ro, expect, atol=EXACT)


def test_world_axes_at_zero_pose(model: mujoco.MjModel) -> None:
    data = _zero_pose_data(model)
    for side in robot.SIDES:
        _, jp = _leg(side)
        for i, name in enumerate(robot.LEG_JOINTS):
            j = nm.joint_id(model, jp + name)
            np.testing.assert_allclose(data.xaxis[j], robot.joint_axes(side)[i], atol=ATOL_KIN)


def test_table1_mass_lumps(model: mujoco.MjModel) -> None:
    def mass(names: list[str]) -> float:
        return float(sum(model.body_mass[nm.body_id(model, n)] for n in names))

    lumps = {
        # the pelvis' token mass belongs to Table 1's torso lump
        "torso": mass(["torso", "l_pelvis", "r_pelvis"]),
        "thigh": mass(["l_hip", "l_thigh"]),
        "shank": mass(["l_tibia"]),
        "ankle": mass(["l_ankle"]),
        "foot": mass(["l_foot"]),
    }
    for key, value in lumps.items():
        assert value == pytest.approx(robot.SEED_TABLE1_MASSES[key], rel=0.01), key
    for part in ("hip", "thigh", "tibia", "ankle", "foot"):
        assert mass([f"l_{part}"]) == mass([f"r_{part}"])
    assert model.body_subtreemass[nm.body_id(model, "torso")] == pytest.approx(robot.TOTAL_MASS)


def test_sites_at_zero_pose(model: mujoco.MjModel) -> None:
    data = _zero_pose_data(model)
    for side in robot.SIDES:
        s = robot.side_sign(side)
        p, _ = _leg(side)
        ankle = np.array([0.0, s * robot.HIP_OFFSET_Y, -robot.HIP_OFFSET_Z - robot.LEG_LENGTH])
        np.testing.assert_allclose(ankle, [0, s * 0.05, -0.085 - 0.2029], atol=1e-12)
        a = nm.site_id(model, p + "ankle")
        assert model.site_bodyid[a] == nm.body_id(model, p + "foot")
        np.testing.assert_allclose(data.site_xpos[a], ankle, atol=ATOL_KIN)
        np.testing.assert_allclose(data.site_xmat[a].reshape(3, 3), np.eye(3), atol=ATOL_KIN)
        sole = nm.site_id(model, p + "sole")
        np.testing.assert_allclose(data.site_xpos[sole], ankle + robot.sole_center(side), atol=1e-9)
        assert data.site_xpos[sole][2] == pytest.approx(ankle[2] - robot.FOOT_HEIGHT, abs=1e-12)
        np.testing.assert_allclose(
            robot.sole_center(side)[:2],
            [
                (robot.SOLE_FRONT - robot.SOLE_BACK) / 2,
                s * (robot.SOLE_OUTER - robot.SOLE_INNER) / 2,
            ],
        )


@pytest.mark.parametrize("side", robot.SIDES)
def test_sole_box(model: mujoco.MjModel, side: str) -> None:
    p, _ = _leg(side)
    g = nm.geom_id(model, p + "sole")
    assert model.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX
    assert model.geom_bodyid[g] == nm.body_id(model, p + "foot")
    half = model.geom_size[g]
    np.testing.assert_allclose(2 * half[:2], [robot.SOLE_LENGTH, robot.SOLE_WIDTH], atol=EXACT)
    pos = model.geom_pos[g]
    np.testing.assert_allclose(pos[:2], robot.sole_center(side)[:2], atol=EXACT)
    assert pos[2] - half[2] == pytest.approx(-robot.FOOT_HEIGHT, abs=EXACT)  # bottom face
    np.testing.assert_allclose(model.geom_quat[g], [1, 0, 0, 0], atol=EXACT)
    assert model.geom_friction[g][0] == robot.FOOT_FRICTION


def test_only_soles_touch_the_floor(model: mujoco.MjModel) -> None:
    floor = nm.geom_id(model, "floor")
    soles = {nm.geom_id(model, "l_sole"), nm.geom_id(model, "r_sole")}

    def can_collide(g1: int, g2: int) -> bool:
        ct, ca = model.geom_contype, model.geom_conaffinity
        return bool((ct[g1] & ca[g2]) or (ct[g2] & ca[g1]))

    for g1 in range(model.ngeom):
        for g2 in range(g1 + 1, model.ngeom):
            expect = (g1 == floor and g2 in soles) or (g2 == floor and g1 in soles)
            assert can_collide(g1, g2) == expect, (g1, g2)
    # the sole's friction wins against the floor (priority), whatever the floor's is
    assert all(model.geom_priority[g] > model.geom_priority[floor] for g in soles)


def test_actuators(model: mujoco.MjModel) -> None:
    names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, a) for a in range(model.nu)]
    assert tuple(names) == robot.JOINTS
    np.testing.assert_array_equal(nm.actuator_indices(model), np.arange(12))  # ctrl = q12
    stall = np.tile(robot.JOINT_STALL_TORQUE, 2)
    for a, name in enumerate(robot.JOINTS):
        assert model.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT
        assert model.actuator_trnid[a, 0] == nm.joint_id(model, name)
        assert model.actuator_biastype[a] == mujoco.mjtBias.mjBIAS_AFFINE
        kp = model.actuator_gainprm[a, 0]
        assert 10.0 <= kp <= 100.0  # NAO-like: a few tens of N m/rad
        np.testing.assert_allclose(model.actuator_biasprm[a, :3], [0, -kp, 0])
        assert model.actuator_forcelimited[a] and model.actuator_ctrllimited[a]
        np.testing.assert_allclose(model.actuator_ctrlrange[a], robot.JOINT_LIMITS[a], atol=EXACT)
        fr = model.actuator_forcerange[a]
        assert fr[0] == -fr[1]
        if name.endswith("HipYawPitch"):
            assert fr[1] == pytest.approx(stall[a] / 2)  # one motor shared by the tied pair
        else:
            assert fr[1] == stall[a]
    l, r = nm.actuator_id(model, "LHipYawPitch"), nm.actuator_id(model, "RHipYawPitch")
    assert model.actuator_forcerange[l, 1] + model.actuator_forcerange[r, 1] == pytest.approx(
        robot.JOINT_STALL_TORQUE[0]
    )


def test_joint_damping_and_armature(model: mujoco.MjModel) -> None:
    share = np.tile(nm.motor_share("left"), 2)
    dofs = nm.joint_dof_indices(model)
    np.testing.assert_allclose(
        model.dof_damping[dofs],
        share * np.tile(robot.JOINT_STALL_TORQUE / robot.JOINT_MAX_SPEED, 2),
    )
    np.testing.assert_allclose(model.dof_armature[dofs], share * np.tile(nm.joint_armature(), 2))
    assert (model.dof_armature[dofs] > 1e-3).all()


def test_hip_yaw_pitch_equality(model: mujoco.MjModel) -> None:
    assert model.neq == 1
    assert model.eq_type[0] == mujoco.mjtEq.mjEQ_JOINT
    assert model.eq_obj1id[0] == nm.joint_id(model, "RHipYawPitch")
    assert model.eq_obj2id[0] == nm.joint_id(model, "LHipYawPitch")
    np.testing.assert_allclose(model.eq_data[0, :5], [0, 1, 0, 0, 0])


def test_lookup_errors(model: mujoco.MjModel) -> None:
    with pytest.raises(KeyError, match="no joint named"):
        nm.joint_id(model, "LElbowRoll")
    with pytest.raises(KeyError, match="no site"):
        nm.site_id(model, "head")


# --- qpos helpers --------------------------------------------------------------------------------
def test_qpos_round_trip(model: mujoco.MjModel) -> None:
    rng = np.random.default_rng(0)
    q12 = rng.uniform(robot.JOINT_LIMITS[:, 0], robot.JOINT_LIMITS[:, 1], size=(5, 12))
    pos = rng.normal(size=(5, 3))
    quat = rng.normal(size=(5, 4))
    quat /= np.linalg.norm(quat, axis=-1, keepdims=True)
    qpos = nm.qpos_from_joint_angles(model, q12, pos, quat)
    assert qpos.shape == (5, model.nq)
    back = nm.joint_angles_from_qpos(model, qpos)
    for got, want in zip(back, (q12, pos, quat), strict=True):
        np.testing.assert_array_equal(got, want)
    # each named joint's qpos slot holds its angle
    for k, name in enumerate(robot.JOINTS):
        assert qpos[2, model.jnt_qposadr[nm.joint_id(model, name)]] == q12[2, k]
    # broadcasting: one pose, default torso pose
    one = nm.qpos_from_joint_angles(model, q12[0])
    np.testing.assert_array_equal(one[:7], [0, 0, 0, 1, 0, 0, 0])


def test_qpos_helpers_jit(model: mujoco.MjModel) -> None:
    import jax
    import jax.numpy as jnp

    q12 = jnp.linspace(-0.1, 0.1, 12)
    f = jax.jit(lambda q, z: nm.qpos_from_joint_angles(model, q, jnp.array([0.0, 0.0, z])))
    qpos = f(q12, 0.3)
    assert isinstance(qpos, jax.Array)
    np.testing.assert_allclose(
        np.asarray(qpos), nm.qpos_from_joint_angles(model, np.asarray(q12), (0, 0, 0.3)), rtol=1e-6
    )
    np.testing.assert_allclose(np.asarray(nm.joint_angles_from_qpos(model, qpos)[0]), q12)


# --- dynamics ------------------------------------------------------------------------------------
CROUCH = 0.3  # rad: hip pitch -a, knee 2a, ankle pitch -a


def _crouch_data(model: mujoco.MjModel) -> tuple[mujoco.MjData, float]:
    """Data in the crouched stance with its soles on the floor and ctrl holding it; torso z."""
    q12 = nm.crouch_pose(CROUCH)
    z0 = nm.crouch_torso_height(CROUCH)
    data = mujoco.MjData(model)
    data.qpos[:] = nm.qpos_from_joint_angles(model, q12, (0.0, 0.0, z0))
    data.ctrl[:] = q12
    mujoco.mj_forward(model, data)
    return data, z0


def _tilt_deg(quat: np.ndarray) -> float:
    """Angle between the torso's z axis and the world's [deg], from a (w, x, y, z) quaternion."""
    w, x, y, _ = quat / np.linalg.norm(quat)
    return float(np.degrees(np.arccos(np.clip(1 - 2 * (x * x + y * y), -1, 1))))


def test_crouch_soles_on_floor(model: mujoco.MjModel) -> None:
    data, _ = _crouch_data(model)
    for p in ("l_", "r_"):
        sole = data.site_xpos[nm.site_id(model, p + "sole")]
        ankle = data.site_xpos[nm.site_id(model, p + "ankle")]
        assert sole[2] == pytest.approx(0.0, abs=1e-9)
        np.testing.assert_allclose(
            data.site_xmat[nm.site_id(model, p + "sole")], np.eye(3).ravel(), atol=1e-9
        )
        assert abs(ankle[0]) < 0.005  # ankles (nearly) under the hips
    # the centre of mass is over the support area (between heel and toe)
    com = data.subtree_com[nm.body_id(model, "torso")]
    assert -robot.SOLE_BACK < com[0] < robot.SOLE_FRONT


def test_standing_native(model: mujoco.MjModel) -> None:
    data, z0 = _crouch_data(model)
    root = nm.root_qpos_index(model)
    z, tilt = [], []
    for _ in range(int(round(2.0 / model.opt.timestep))):
        mujoco.mj_step(model, data)
        z.append(data.qpos[root + 2])
        tilt.append(_tilt_deg(data.qpos[root + 3 : root + 7]))
    assert np.isfinite(data.qpos).all()
    assert max(abs(np.array(z) - z0)) < 0.02  # m
    assert max(tilt) < 10.0  # deg
    assert np.linalg.norm(data.qpos[root : root + 2]) < 0.02  # no sliding or walking away
    q12 = nm.joint_angles_from_qpos(model, data.qpos)[0]
    np.testing.assert_allclose(q12, nm.crouch_pose(CROUCH), atol=0.05)  # holds the pose
    feet = {nm.body_id(model, "l_foot"), nm.body_id(model, "r_foot")}
    touching = {model.geom_bodyid[c.geom[i]] for c in data.contact[: data.ncon] for i in (0, 1)}
    assert feet <= touching


def test_saturated_joint_speed_is_the_motor_limit(model: mujoco.MjModel) -> None:
    """Stall torque plus back-EMF damping caps a saturated joint at JOINT_MAX_SPEED."""
    m = mujoco.MjModel.from_xml_string(nm.mjcf_text())
    m.opt.gravity[:] = 0.0
    torso = nm.body_id(m, "torso")
    m.body_mass[torso], m.body_inertia[torso] = 1e6, 1e6  # hold the torso still
    data = mujoco.MjData(m)
    for name, target in (("LKneePitch", 2.0), ("LHipRoll", 0.7)):
        mujoco.mj_resetData(m, data)
        data.qpos[:] = nm.qpos_from_joint_angles(m, np.zeros(12), (0.0, 0.0, 1.0))
        data.ctrl[nm.actuator_id(m, name)] = target
        dof = m.jnt_dofadr[nm.joint_id(m, name)]
        vmax = 0.0
        for _ in range(300):
            mujoco.mj_step(m, data)
            vmax = max(vmax, abs(data.qvel[dof]))
        limit = robot.JOINT_MAX_SPEED[robot.LEG_JOINTS.index(name[1:])]
        assert 0.9 * limit < vmax < 1.03 * limit, (name, vmax, limit)
        assert data.qpos[m.jnt_qposadr[nm.joint_id(m, name)]] == pytest.approx(target, abs=1e-3)


@pytest.mark.slow
def test_mjx_steps_stay_upright(model: mujoco.MjModel) -> None:
    """50 MJX steps (jitted scan, CPU) from the crouch stay finite, upright and near native."""
    import jax
    from mujoco import mjx

    data, z0 = _crouch_data(model)
    mx = mjx.put_model(model)
    dx = mjx.put_data(model, data)
    n = 50

    @jax.jit
    def rollout(dx: mjx.Data) -> mjx.Data:
        return jax.lax.scan(lambda d, _: (mjx.step(mx, d), None), dx, None, length=n)[0]

    qpos = np.asarray(rollout(dx).qpos)
    assert np.isfinite(qpos).all()
    root = nm.root_qpos_index(model)
    assert abs(qpos[root + 2] - z0) < 0.01
    assert _tilt_deg(qpos[root + 3 : root + 7]) < 5.0
    for _ in range(n):
        mujoco.mj_step(model, data)
    np.testing.assert_allclose(qpos, data.qpos, atol=1e-3)  # MJX (float32) agrees with native
