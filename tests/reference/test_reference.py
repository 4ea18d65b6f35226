"""Tests of the NumPy reference (`naogait_jax.reference`) against the doc and against itself."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from naogait_jax.gait import robot
from naogait_jax.reference import gait as ref
from naogait_jax.reference.dynamics import (
    body_wrenches,
    convex_hull,
    joint_torques,
    joint_torques_base,
    signed_distance,
    sole_corners,
    zmp,
)
from naogait_jax.reference.kinematics import (
    BODY_MASSES,
    REACH_MAX,
    body_frames,
    leg_fk,
    leg_ik,
)
from naogait_jax.reference.paths import (
    contact,
    foot_path,
    hip_path,
    load_share,
    make_timeline,
    piecewise_hermite,
    quintic_hermite,
    swing_height,
    swing_sigma,
)

TABLE5 = (0.70, 0.0798, 0.020, 0.185, 0.0359, -0.0265)
EASY = (0.70, 0.04, 0.015, 0.18, 0.04, 0.0)  # well inside reach everywhere
G = 9.81


@pytest.fixture(scope="module")
def table5_plan():
    return ref.plan_one(TABLE5)


@pytest.fixture(scope="module")
def easy_plan():
    return ref.plan_one(EASY)


def _fd(f, x, eps=1e-6):
    return (f(x + eps) - f(x - eps)) / (2 * eps)


# --- kinematics -----------------------------------------------------------------------------------
@pytest.mark.parametrize("side", ["left", "right"])
def test_ik_inverts_fk(side):
    rng = np.random.default_rng(1)
    m = 2000
    q = np.zeros((m, 6))
    q[:, 1] = rng.uniform(-0.35, 0.35, m)
    q[:, 2] = rng.uniform(-1.3, 0.45, m)
    q[:, 3] = rng.uniform(0.02, 2.1, m)
    q[:, 4] = -(q[:, 2] + q[:, 3])  # flat foot
    q[:, 5] = -q[:, 1]
    pos, rot = leg_fk(q, side)
    np.testing.assert_allclose(rot[:, 5], np.broadcast_to(np.eye(3), (m, 3, 3)), atol=1e-14)
    q_ik, oor = leg_ik(pos[:, 5], side)
    np.testing.assert_allclose(q_ik, q, atol=1e-12)
    assert np.all(oor == 0.0)


@pytest.mark.parametrize("side", ["left", "right"])
def test_ik_reaches_random_targets_and_clamps(side):
    rng = np.random.default_rng(2)
    m = 2000
    hip = robot.joint_offsets(side)[0]
    d = rng.normal(size=(m, 3))
    d[:, 2] = -np.abs(d[:, 2]) - 0.5  # below the hip
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    dist = rng.uniform(0.02, 0.26, m)
    target = hip + d * dist[:, None]
    q, oor = leg_ik(target, side)
    pos, rot = leg_fk(q, side)
    assert np.all(q[:, 3] >= 0.0) and np.all(q[:, 0] == 0.0)
    reach = np.minimum(dist, REACH_MAX)
    np.testing.assert_allclose(pos[:, 5], hip + d * reach[:, None], atol=1e-12)
    np.testing.assert_allclose(oor, np.maximum(dist - REACH_MAX, 0.0), atol=1e-15)
    np.testing.assert_allclose(rot[:, 5], np.broadcast_to(np.eye(3), (m, 3, 3)), atol=1e-13)
    _, oor_near = leg_ik(hip + np.array([0.0, 0.0, -0.001]), side)
    np.testing.assert_allclose(oor_near, abs(robot.THIGH_LENGTH - robot.TIBIA_LENGTH) - 0.001)


def test_fk_zero_pose_and_signs():
    pos, rot = leg_fk(np.zeros(6), "left")
    np.testing.assert_allclose(pos[5], [0.0, 0.05, -0.085 - robot.LEG_LENGTH])
    # Positive knee bends the shank backwards; positive left HipRoll moves the foot outwards.
    pos, _ = leg_fk(np.array([0, 0, 0, 0.5, 0, 0]), "left")
    assert pos[5, 0] < 0
    pos, _ = leg_fk(np.array([0, 0.2, 0, 0, 0, 0]), "left")
    assert pos[5, 1] > 0.05
    pos, _ = leg_fk(np.array([0, -0.2, 0, 0, 0, 0]), "right")
    assert pos[5, 1] < -0.05


# --- paths ------------------------------------------------------------------------------------
def test_quintic_hermite_boundary_conditions():
    t = np.array([0.3, 1.1])
    for start, end in [((1.0, -2.0, 3.0), (0.5, 4.0, -1.0)), ((0, 0, 0), (1, 0, 0))]:
        p, v, a = quintic_hermite(t, 0.3, 1.1, start, end)
        np.testing.assert_allclose([p[0], v[0], a[0]], start, atol=1e-12)
        np.testing.assert_allclose([p[1], v[1], a[1]], end, atol=1e-12)
        tt = np.linspace(0.35, 1.05, 9)
        p, v, a = quintic_hermite(tt, 0.3, 1.1, start, end)
        np.testing.assert_allclose(
            v, _fd(lambda x, s=start, e=end: quintic_hermite(x, 0.3, 1.1, s, e)[0], tt), atol=1e-7
        )
        np.testing.assert_allclose(
            a, _fd(lambda x, s=start, e=end: quintic_hermite(x, 0.3, 1.1, s, e)[1], tt), atol=1e-6
        )


def test_swing_height_conditions():
    Z1, s = 0.02, np.array([0.0, 0.5, 1.0])
    z, dz, ddz = swing_height(s, Z1)
    np.testing.assert_allclose(z, [0.0, Z1, 0.0], atol=1e-16)
    np.testing.assert_allclose(dz[[0, 2]], 0.0, atol=1e-16)
    np.testing.assert_allclose(ddz[[0, 2]], 0.0, atol=1e-16)
    grid = np.linspace(0.0, 1.0, 2001)
    assert swing_height(grid, Z1)[0].max() == pytest.approx(Z1)
    inner = grid[5:-5]
    np.testing.assert_allclose(
        swing_height(inner, Z1)[1], _fd(lambda x: swing_height(x, Z1)[0], inner), atol=1e-8
    )
    np.testing.assert_allclose(
        swing_height(inner, Z1)[2], _fd(lambda x: swing_height(x, Z1)[1], inner), atol=1e-7
    )


@pytest.mark.parametrize("profile", ["seed", "smooth", "cruise"])
def test_swing_sigma_conditions(profile):
    sig, dsig, ddsig = swing_sigma(np.array([0.0, 0.5, 1.0]), profile)
    np.testing.assert_allclose(sig, [0.0, 0.5, 1.0], atol=1e-15)
    ends = [0, 1, 2] if profile == "seed" else [0, 2]  # "seed" rests at mid-swing too
    np.testing.assert_allclose(dsig[ends], 0.0, atol=1e-15)
    np.testing.assert_allclose(ddsig[ends], 0.0, atol=1e-15)
    # Off the pieces' joints (0.2, 0.5 and 0.8: the cruise's are C2, not smooth).
    inner = np.concatenate([np.linspace(0.01, 0.19, 10), np.linspace(0.21, 0.49, 10)])
    inner = np.concatenate([inner, 1.0 - inner])
    np.testing.assert_allclose(dsig, swing_sigma(np.array([0.0, 0.5, 1.0]), profile)[1])
    np.testing.assert_allclose(
        swing_sigma(inner, profile)[1], _fd(lambda x: swing_sigma(x, profile)[0], inner), atol=1e-7
    )
    np.testing.assert_allclose(
        swing_sigma(inner, profile)[2], _fd(lambda x: swing_sigma(x, profile)[1], inner), atol=1e-6
    )


def test_timeline_grid():
    tl = make_timeline(0.7, ref.DEFAULT_CONFIG)
    assert tl.t.shape == (301,) and tl.steady.sum() == 160
    assert tl.t_end == pytest.approx(1.0 + 5 * 0.7 + 0.56 + 1.0)
    assert tl.t[-1] == pytest.approx(tl.t_end) and np.all(np.diff(tl.t) > 0)
    assert tl.dt.sum() == pytest.approx(tl.t_end)
    np.testing.assert_allclose(tl.dt[tl.steady], 0.7 / 40)
    np.testing.assert_allclose(tl.t[tl.steady][[0, -1]], [1.7, 1.0 + 3.5 - 0.7 / 40])


def _lateral_knots(tl):
    ss = [x for tk in tl.t_step for x in (tk, tk + tl.T1 / 2, tk + tl.T1)]
    return np.array([0.0, *ss, tl.t_step[-1] + tl.T, tl.t_end])


@pytest.mark.parametrize("params", [TABLE5, (0.55, 0.2, 0.01, 0.19, 0.08, 0.03)])
def test_hip_path_knots_and_continuity(params):
    cfg = ref.DEFAULT_CONFIG
    p = np.array(params)
    tl = make_timeline(p[0], cfg)
    kt = _lateral_knots(tl)
    eps = 1e-9
    left = hip_path(kt[1:-1] - eps, p, tl, cfg)
    right = hip_path(kt[1:-1] + eps, p, tl, cfg)
    # Position, velocity, acceleration continuous (up to their rates times 2 eps).
    for a, b, tol in zip(left, right, (1e-9, 1e-7, 2e-5), strict=True):
        np.testing.assert_allclose(a, b, atol=tol)
    pos, vel, acc = hip_path(kt, p, tl, cfg)
    # Lateral knot accelerations are the second divided differences of the knot positions.
    y = pos[:, 1]
    dd = 2 * ((y[2:] - y[1:-1]) / (kt[2:] - kt[1:-1]) - (y[1:-1] - y[:-2]) / (kt[1:-1] - kt[:-2]))
    np.testing.assert_allclose(acc[1:-1, 1], dd / (kt[2:] - kt[:-2]), atol=1e-9)
    np.testing.assert_allclose(vel[[0, -1]], 0.0, atol=1e-12)  # starts and ends at rest
    T, H, _, Z2, Y, Y1 = p
    v = H / T
    yb, ym = (Y + Y1) / 2, Y / 2
    for k in range(1, tl.n + 2):
        sign = 1.0 if k % 2 else -1.0
        np.testing.assert_allclose(
            pos[3 * k - 2 : 3 * k + 1, 1], [sign * yb, sign * ym, sign * yb], atol=1e-14
        )
    np.testing.assert_allclose(pos[1:-1, 2], Z2 + robot.FOOT_HEIGHT, atol=1e-14)
    np.testing.assert_allclose(pos[0], [0.0, 0.0, 0.2 + robot.FOOT_HEIGHT], atol=1e-14)
    np.testing.assert_allclose(pos[-1], [tl.n * H, 0.0, Z2 + robot.FOOT_HEIGHT], atol=1e-14)
    # Steady forward speed v from step 2 on, the hip over the stance ankle at mid single support.
    mid = tl.t_step[1:-1] + tl.T1 / 2
    pm, vm, _ = hip_path(mid, p, tl, cfg)
    np.testing.assert_allclose(vm[:, 0], v, atol=1e-12)
    np.testing.assert_allclose(pm[:, 0], np.arange(1, tl.n) * H, atol=1e-12)
    # The forward path never runs backwards.
    t = np.linspace(0.0, tl.t_end, 2001)
    assert np.all(hip_path(t, p, tl, cfg)[1][:, 0] >= -1e-12)
    # Analytic derivatives match finite differences of the position everywhere.
    t = np.linspace(0.001, tl.t_end - 0.001, 997)
    pos, vel, acc = hip_path(t, p, tl, cfg)
    np.testing.assert_allclose(vel, _fd(lambda x: hip_path(x, p, tl, cfg)[0], t), atol=1e-7)
    np.testing.assert_allclose(acc, _fd(lambda x: hip_path(x, p, tl, cfg)[1], t), atol=1e-6)


def test_hip_lateral_is_periodic_over_two_steps():
    cfg = ref.DEFAULT_CONFIG
    p = np.array(TABLE5)
    tl = make_timeline(p[0], cfg)
    t = tl.t_step[1] + np.linspace(0.0, p[0], 50)
    a = hip_path(t, p, tl, cfg)
    b = hip_path(t + 2 * p[0], p, tl, cfg)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_allclose(x[:, 1], y[:, 1], atol=1e-12)


@pytest.mark.parametrize("profile", ["seed", "smooth", "cruise"])
def test_foot_paths(profile):
    cfg = SimpleNamespace(**{**ref.DEFAULT_CONFIG.__dict__, "swing_profile": profile})
    p = np.array(TABLE5)
    H, Z1 = p[1], p[2]
    tl = make_timeline(p[0], cfg)
    n = tl.n
    # Positions after each step (right swings on odd steps, the closing step brings them level).
    ends = tl.t_step + tl.T1
    lf = foot_path(ends, "left", p, tl, cfg)[0][:, 0]
    rf = foot_path(ends, "right", p, tl, cfg)[0][:, 0]
    np.testing.assert_allclose(rf, [H, H, 3 * H, 3 * H, 5 * H, 5 * H], atol=1e-14)
    np.testing.assert_allclose(lf, [0, 2 * H, 2 * H, 4 * H, 4 * H, 5 * H], atol=1e-14)
    assert n == 5
    for side in ("left", "right"):
        pos, vel, acc = foot_path(tl.t, side, p, tl, cfg)
        np.testing.assert_allclose(pos[:, 1], robot.side_sign(side) * 0.05)
        assert pos[:, 2].min() == pytest.approx(robot.FOOT_HEIGHT)
        assert pos[:, 2].max() == pytest.approx(robot.FOOT_HEIGHT + Z1)
        # Continuity and rest at lift-off/touchdown.
        for k in range(1, n + 2):
            for tb in (tl.t_step[k - 1], tl.t_step[k - 1] + tl.T1):
                a = foot_path(np.array([tb - 1e-9]), side, p, tl, cfg)
                b = foot_path(np.array([tb + 1e-9]), side, p, tl, cfg)
                for x, y in zip(a, b, strict=True):
                    np.testing.assert_allclose(x, y, atol=1e-6)
                np.testing.assert_allclose(a[1], 0.0, atol=1e-6)
        t = np.linspace(0.001, tl.t_end - 0.001, 1999)
        vel = foot_path(t, side, p, tl, cfg)[1]
        acc = foot_path(t, side, p, tl, cfg)[2]
        np.testing.assert_allclose(
            vel, _fd(lambda x, sd=side: foot_path(x, sd, p, tl, cfg)[0], t), atol=1e-6
        )
        np.testing.assert_allclose(
            acc, _fd(lambda x, sd=side: foot_path(x, sd, p, tl, cfg)[1], t), atol=1e-4
        )


def test_contact_and_load_share():
    tl = make_timeline(0.7, ref.DEFAULT_CONFIG)
    c, lam = contact(tl.t, tl), load_share(tl.t, tl)
    assert np.all(c.any(-1))  # never both feet in the air
    for k in range(1, tl.n + 2):
        tk = tl.t_step[k - 1]
        mid = np.array([tk + tl.T1 / 2])
        stance_left = k % 2 == 1
        assert load_share(mid, tl)[0] == (1.0 if stance_left else 0.0)
        assert contact(mid, tl)[0].tolist() == [stance_left, not stance_left]
        # Lift-off and touchdown instants count as contact.
        assert contact(np.array([tk, tk + tl.T1]), tl).all()
    assert lam[0] == 0.5 and lam[-1] == pytest.approx(0.5)
    t = np.linspace(0.0, tl.t_end, 20001)
    assert np.abs(np.diff(load_share(t, tl))).max() < 0.01  # continuous
    assert 0.0 <= load_share(t, tl).min() and load_share(t, tl).max() <= 1.0


def test_piecewise_hermite_interpolates():
    kt = np.array([0.0, 1.0, 2.5, 3.0])
    kp, kv = np.array([0.0, 1.0, -1.0, 2.0]), np.array([0.0, 0.5, -0.2, 0.0])
    p, v, a = piecewise_hermite(kt, kt, kp, kv)
    np.testing.assert_allclose(p, kp, atol=1e-14)
    np.testing.assert_allclose(v, kv, atol=1e-13)
    np.testing.assert_allclose(a, 0.0, atol=1e-12)


# --- ZMP and support polygon --------------------------------------------------------------------
def test_static_zmp_is_com_projection():
    rng = np.random.default_rng(3)
    com = rng.uniform(-0.2, 0.3, size=(7, 13, 3))
    z = zmp(com, np.zeros_like(com), G)
    expect = np.einsum("b,kbc->kc", BODY_MASSES, com[..., :2]) / BODY_MASSES.sum()
    np.testing.assert_allclose(z, expect, atol=1e-14)


def test_cart_table_single_mass():
    rng = np.random.default_rng(4)
    x = rng.uniform(-0.1, 0.1, size=(20, 1, 3))
    x[..., 2] = rng.uniform(0.2, 0.3, size=(20, 1))
    acc = rng.uniform(-2, 2, size=(20, 1, 3))
    acc[..., 2] = 0.0
    z = zmp(x, acc, G, masses=np.array([3.0]))
    np.testing.assert_allclose(z, x[:, 0, :2] - x[:, 0, 2:] * acc[:, 0, :2] / G, atol=1e-14)


def test_convex_hull_and_signed_distance():
    left = sole_corners(np.array([0.0, 0.05]), "left")
    poly = convex_hull(left)
    assert poly.shape == (4, 2)
    centre = np.array([[0.03, 0.0556]])
    np.testing.assert_allclose(signed_distance(centre, poly), robot.SOLE_WIDTH / 2)
    # Outside: beyond the toe by 20 mm and beyond a corner.
    np.testing.assert_allclose(signed_distance(np.array([[0.13, 0.06]]), poly), -0.02)
    np.testing.assert_allclose(signed_distance(np.array([[0.14, 0.05 + 0.05 + 0.04]]), poly), -0.05)
    both = convex_hull(np.concatenate([left, sole_corners(np.array([0.1, -0.05]), "right")]))
    assert len(both) == 6  # the two staggered rectangles' hull has six corners
    assert signed_distance(np.array([[0.08, 0.0]]), both)[0] > 0.0  # between the feet: inside
    assert signed_distance(np.array([[-0.04, -0.04]]), both)[0] < 0.0


# --- torques -------------------------------------------------------------------------------------
def _static(q):
    fr = body_frames(q)
    com = fr["com"]
    zero = np.zeros_like(com)
    rot = fr["rot"]
    force, moment = body_wrenches(zero, rot, zero, zero, G)
    return fr, com, force, moment


def test_static_torques_straight_legs_by_hand():
    fr, com, force, moment = _static(np.zeros(12))
    tau_l = joint_torques_base(com, force, moment, fr["joint_pos"], fr["joint_axis"], "left")
    tau_mix = joint_torques(com, force, moment, fr["joint_pos"], fr["joint_axis"], np.array(1.0))
    np.testing.assert_allclose(tau_mix, tau_l, atol=1e-13)
    # Hand computation at q = 0: every link frame is its joint centre, unrotated.
    m, c = robot.LINK_MASSES, robot.LINK_COMS_LEFT
    mt, ct = robot.TORSO_MASS, robot.TORSO_COM
    # x of CoMs relative to any joint (all joints at x = 0): torso side of the left knee is the
    # torso, left pelvis/hip/thigh and the whole right leg (same x as the left's).
    x_knee_side = mt * ct[0] + (m[:3] * c[:3, 0]).sum() + (m * c[:, 0]).sum()
    assert tau_l[3] == pytest.approx(G * x_knee_side, abs=1e-12)  # base knee: g sum m x
    x_hip_side = mt * ct[0] + m[0] * c[0, 0] + m[1] * c[1, 0] + (m * c[:, 0]).sum()
    assert tau_l[2] == pytest.approx(G * x_hip_side, abs=1e-12)  # base HipPitch
    # Swing (right) knee holds tibia, ankle, foot: tau = -g sum m (x - x_knee).
    assert tau_l[9] == pytest.approx(-G * (m[3:] * c[3:, 0]).sum(), abs=1e-12)
    # Base left HipRoll (axis x): tau = -g sum m (y - y_hip) over the torso side.
    y_side = mt * (ct[1] - 0.05) + m[0] * c[0, 1] + (m * (-c[:, 1] - 0.10)).sum()
    assert tau_l[1] == pytest.approx(-G * y_side, abs=1e-12)


def test_knee_of_leg_holding_the_torso():
    # Squat of the left leg; only the torso weighs. tau_knee = g M (x_torso_com - x_knee).
    th = 0.4
    q = np.zeros(12)
    q[2:5] = [-th, 2 * th, -th]
    fr = body_frames(q)
    force = np.zeros((13, 3))
    force[0, 2] = robot.TORSO_MASS * G
    tau = joint_torques_base(
        fr["com"], force, np.zeros((13, 3)), fr["joint_pos"], fr["joint_axis"], "left"
    )
    x_knee = robot.THIGH_LENGTH * np.sin(th)
    assert tau[3] == pytest.approx(G * robot.TORSO_MASS * (robot.TORSO_COM[0] - x_knee), rel=1e-12)
    x_ankle = (robot.THIGH_LENGTH - robot.TIBIA_LENGTH) * np.sin(th)
    assert tau[4] == pytest.approx(G * robot.TORSO_MASS * (robot.TORSO_COM[0] - x_ankle), rel=1e-12)
    assert tau[2] == pytest.approx(G * robot.TORSO_MASS * robot.TORSO_COM[0], rel=1e-12)


def test_load_shared_torques_equal_doc_sums(table5_plan):
    pl = table5_plan
    rot = body_frames(pl["q"])["rot"]
    force, moment = body_wrenches(pl["com_acc"], rot, pl["omega"], pl["alpha"], G)
    args = (pl["com"], force, moment, pl["joint_pos"], pl["joint_axis"])
    lam = pl["load_left"][:, None]
    doc = lam * joint_torques_base(*args, "left") + (1 - lam) * joint_torques_base(*args, "right")
    np.testing.assert_allclose(pl["tau"], doc, atol=1e-11)


def test_total_ground_wrench(easy_plan):
    pl = easy_plan
    rot = body_frames(pl["q"])["rot"]
    force, moment = body_wrenches(pl["com_acc"], rot, pl["omega"], pl["alpha"], G)
    f_tot = force.sum(1)
    # Newton: the contact forces (lam W + (1 - lam) W) sum to M (a_com + g).
    m = BODY_MASSES[None, :, None]
    com_all = (m * pl["com_acc"]).sum(1) / BODY_MASSES.sum()
    np.testing.assert_allclose(f_tot, BODY_MASSES.sum() * (com_all + [0, 0, G]), atol=1e-12)
    # The ground point where the wrench of the CoM motions (no spin terms) has no horizontal
    # moment is the seed's ZMP.
    m_o = np.cross(pl["com"], force).sum(1)
    cop = np.stack([-m_o[:, 1], m_o[:, 0]], -1) / f_tot[:, 2:]
    np.testing.assert_allclose(cop, pl["zmp"], atol=1e-12)
    # In left single support the base-right solution leaves a residual at the free left foot;
    # the load-shared torque is the base-left one there.
    args = (pl["com"], force, moment, pl["joint_pos"], pl["joint_axis"])
    single_l = pl["load_left"] == 1.0
    np.testing.assert_allclose(
        pl["tau"][single_l], joint_torques_base(*args, "left")[single_l], atol=1e-11
    )


# --- derivatives ---------------------------------------------------------------------------------
def test_jets_match_time_differences():
    cfg = SimpleNamespace(**{**ref.DEFAULT_CONFIG.__dict__, "samples_per_step": 800})
    pl = ref.plan_one(EASY, cfg)
    dt = 0.7 / 800
    tl = make_timeline(0.7, cfg)
    kt = _lateral_knots(tl)
    steady = np.flatnonzero(pl["steady"])[4:-4]
    far = np.min(np.abs(pl["t"][steady, None] - kt[None]), axis=1) > 3 * dt
    i = steady[far]

    def d1(x):
        return (x[i - 2] - 8 * x[i - 1] + 8 * x[i + 1] - x[i + 2]) / (12 * dt)

    def d2(x):
        return (-x[i - 2] + 16 * x[i - 1] - 30 * x[i] + 16 * x[i + 1] - x[i + 2]) / (12 * dt**2)

    np.testing.assert_allclose(pl["qd"][i], d1(pl["q"]), atol=1e-5)
    np.testing.assert_allclose(pl["com_acc"][i], d2(pl["com"]), atol=2e-4)


def test_jet_step_converged(easy_plan, monkeypatch):
    monkeypatch.setattr(ref, "JET_STEP", 2 * ref.JET_STEP)
    coarse = ref.plan_one(EASY)
    for key, tol in (
        ("qd", 1e-9),
        ("com_acc", 2e-7),
        ("alpha", 5e-6),
        ("tau", 1e-8),
        ("zmp", 1e-9),
    ):
        np.testing.assert_allclose(coarse[key], easy_plan[key], atol=tol, err_msg=key)


def test_angular_velocity_from_joint_rates(easy_plan):
    pl = easy_plan
    for js, bs in ((range(6), range(1, 7)), (range(6, 12), range(7, 13))):
        axes = pl["joint_axis"][:, list(js)]
        qd = pl["qd"][:, list(js)]
        for link, body in enumerate(bs):
            w = (axes[:, : link + 1] * qd[:, : link + 1, None]).sum(1)
            np.testing.assert_allclose(pl["omega"][:, body], w, atol=1e-9)
    np.testing.assert_allclose(pl["omega"][:, 0], 0.0, atol=1e-12)
    np.testing.assert_allclose(pl["alpha"][:, 0], 0.0, atol=1e-6)


def test_stance_foot_is_still(easy_plan):
    pl = easy_plan
    # Achieved ankle = planned ankle (in reach), and a standing foot does not accelerate.
    assert pl["out_of_reach"].max() == 0.0
    for col, body in ((0, 6), (1, 12)):
        still = pl["contact"][:, col]
        np.testing.assert_allclose(pl["com_acc"][still, body], 0.0, atol=1e-6)
    # The upright torso accelerates exactly as the hip path.
    tl = make_timeline(EASY[0], ref.DEFAULT_CONFIG)
    hip_acc = hip_path(pl["t"], np.array(EASY), tl, ref.DEFAULT_CONFIG)[2]
    np.testing.assert_allclose(pl["com_acc"][:, 0], hip_acc, atol=1e-9)


# --- evaluation -----------------------------------------------------------------------------
def test_table5_evaluates(table5_plan):
    obj, viol = ref.evaluate_one(TABLE5)
    assert obj.shape == (3,) and obj.dtype == np.float64 and np.all(np.isfinite(obj))
    assert np.isfinite(viol) and viol >= 0.0
    d = ref.evaluate_details(TABLE5)
    terms = ("bounds", "joint_limits", "reach", "zmp", "speed", "torque", "ground")
    assert d["violation"] == pytest.approx(sum(d[k] for k in terms))
    assert d["bounds"] == 0.0 and d["joint_limits"] == 0.0 and d["ground"] == 0.0
    assert d["reach"] < 1.0  # within 10 mm of reach (the rear leg just over-stretches)
    assert d["F_v"] == pytest.approx(0.70 / 0.0798)
    assert 0.0 < d["S_mean"] < 0.1 and d["S"] == pytest.approx(d["S_mean"] * 40)
    assert 0.0 < d["E"] < 10.0 and 0.0 < d["E_torque"] < 20.0
    assert obj[0] == d["S"] and obj[1] == d["E"] and obj[2] == d["F_v"]


def test_easy_gait_is_feasible_on_reach_and_limits():
    d = ref.evaluate_details(EASY)
    assert d["reach"] == 0.0 and d["joint_limits"] == 0.0 and d["ground"] == 0.0
    assert d["speed"] == 0.0 and d["bounds"] == 0.0


def test_out_of_bounds_params():
    bad = (0.01, 0.40, -0.01, 0.21, 0.12, 0.08)
    obj, viol = ref.evaluate_one(bad)
    d = ref.evaluate_details(bad)
    assert np.all(np.isfinite(obj)) and np.isfinite(viol)
    width = ref.PARAM_UPPER - ref.PARAM_LOWER
    expect = (
        0.49 / width[0]
        + 0.088 / width[1]
        + 0.01 / width[2]
        + (0.21 - robot.LEG_LENGTH) / width[3]
        + 0.02 / width[4]
        + 0.03 / width[5]
    )
    assert d["bounds"] == pytest.approx(expect)
    assert d["reach"] > 0.0 and d["speed"] >= 0.0
    assert d["F_v"] == pytest.approx(0.05 / 0.40)  # T clamped to 0.05 s
    assert ref.evaluate_one((0.7, 0.0, 0.01, 0.19, 0.04, 0.0))[0][2] == pytest.approx(700.0)
    # Z1 < 0 (in reach) digs the swing sole 5 mm into the ground: ground = 0.5.
    d = ref.evaluate_details((0.7, 0.04, -0.005, 0.18, 0.04, 0.0))
    assert d["ground"] == pytest.approx(0.5) and d["bounds"] == pytest.approx(0.005 / 0.02)


def test_api_inputs():
    as_obj = SimpleNamespace(**dict(zip(ref.PARAM_NAMES, TABLE5, strict=True)))
    a = ref.evaluate_one(TABLE5)[0]
    np.testing.assert_array_equal(ref.evaluate_one(np.array(TABLE5))[0], a)
    np.testing.assert_array_equal(ref.evaluate_one(as_obj)[0], a)
    np.testing.assert_array_equal(ref.evaluate_one(TABLE5, ref.DEFAULT_CONFIG)[0], a)
    np.testing.assert_array_equal(ref.evaluate_one(TABLE5, {"n_steps": 5})[0], a)
    cfg = SimpleNamespace(**{**ref.DEFAULT_CONFIG.__dict__, "n_steps": 3, "samples_per_step": 20})
    pl = ref.plan_one(TABLE5, cfg)
    assert pl["t"].shape == (40 + 3 * 20 + 61,) and pl["steady"].sum() == 40
    assert len(ref.BODY_NAMES) == 13 and ref.BODY_NAMES[6] == "l_foot"
    assert ref.BODY_NAMES[-1] == "r_foot"
    np.testing.assert_allclose(ref.PARAM_LOWER, [0.5, 0, 0, 0.18, 0, -0.05])
    np.testing.assert_allclose(ref.PARAM_UPPER, [1.0, 0.312, 0.02, 0.2029, 0.1, 0.05])


def test_plan_shapes(table5_plan):
    pl = table5_plan
    k = 301
    shapes = {
        "t": (k,), "hip": (k, 3), "left_ankle": (k, 3), "right_ankle": (k, 3), "q": (k, 12),
        "qd": (k, 12), "out_of_reach": (k, 2), "com": (k, 13, 3), "com_acc": (k, 13, 3),
        "zmp": (k, 2), "zmp_ref": (k, 2), "load_left": (k,), "contact": (k, 2), "margin": (k,),
        "tau": (k, 12), "steady": (k,), "dt": (k,),
    }  # fmt: skip
    for key, shape in shapes.items():
        assert pl[key].shape == shape, key
    assert pl["contact"].dtype == bool and pl["steady"].dtype == bool
    for key in shapes:
        assert np.all(np.isfinite(pl[key])), key
    # zmp_ref sits on the stance sole centre in single support.
    single_l = pl["load_left"] == 1.0
    np.testing.assert_allclose(
        pl["zmp_ref"][single_l], pl["left_ankle"][single_l, :2] + [0.03, 0.0056], atol=1e-14
    )
