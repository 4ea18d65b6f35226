"""Tests of naogait_jax.sim.rollout: rollouts of planned gaits in native MuJoCo and MJX; metrics.

Short walks only (start 0.5 s, one half step, one steady step, closing step, stop 0.3 s) and
three gaits: standing in place, a slow small-step walk and an impossible gait. Both backends
share one plan compilation (same batch and grid); MJX compiles once (about 30 s on 2 CPUs).
"""

from __future__ import annotations

import math
from pathlib import Path

import mujoco
import numpy as np
import pytest

from naogait_jax.gait.params import GaitConfig, GaitParams
from naogait_jax.sim import control_grid as sim_grid
from naogait_jax.sim import metrics as sim_metrics
from naogait_jax.sim import mjx as sim_mjx
from naogait_jax.sim import model as nm
from naogait_jax.sim import rollout as sim

SHORT = GaitConfig(n_steps=2, start_duration=0.5, stop_duration=0.3)
GAITS = np.array(
    [
        [0.6, 0.0, 0.0, 0.19, 0.0, 0.0],  # stand: knees bend to Z2, no step, no sway
        [0.8, 0.02, 0.01, 0.185, 0.07, -0.035],  # slow, small steps
        [0.5, 0.30, 0.02, 0.19, 0.05, 0.0],  # impossible: 0.6 m/s, legs out of reach
    ]
)
STAND, WALK, IMPOSSIBLE = 0, 1, 2
SETTLE = 0.2  # [s]

# MJX (float32) vs native (float64) on the same rollout: tolerances of the metrics.
ATOL_RMSE = 2e-3  # [rad] joint tracking error
ATOL_COP = 4e-3  # [m]
ATOL_SLIP = 3e-3  # [m]
RTOL_ENERGY = 0.05
RTOL_PEAK = 0.05


def _params() -> GaitParams:
    return GaitParams(*GAITS.T)


@pytest.fixture(scope="module")
def native():
    return sim.simulate(_params(), SHORT, backend="native", settle_time=SETTLE, return_trace=True)


@pytest.fixture(scope="module")
def native_position():
    """The same walks under the plain position servo (the same plan program: no compile)."""
    return sim.simulate(
        _params(), SHORT, controller="position", backend="native", settle_time=SETTLE,
        return_trace=True,
    )  # fmt: skip


@pytest.fixture(scope="module")
def mjx_metrics():
    return sim.simulate(_params(), SHORT, backend="mjx", settle_time=SETTLE)


def test_initial_pose_puts_soles_on_the_floor() -> None:
    m = sim.sim_model()
    qpos = sim.initial_state(m, nm.crouch_pose(0.3), np.array([0.1, 0.02, 0.3]))
    d = mujoco.MjData(m)
    d.qpos[:] = qpos
    mujoco.mj_kinematics(m, d)
    for p in ("l", "r"):
        assert abs(d.site_xpos[nm.site_id(m, f"{p}_sole")][2]) < 1e-9
    np.testing.assert_allclose(qpos[3:7], [1.0, 0.0, 0.0, 0.0])  # upright torso


@pytest.mark.slow
def test_shapes_and_finite(native) -> None:
    metrics, trace = native
    n = len(GAITS)
    for name, v in metrics._asdict().items():
        assert v.shape == (n,), name
    ok = ~metrics.fell
    assert ok[STAND]
    for name in ("joint_rmse", "cop_rmse", "slip", "peak_torque_ratio", "energy", "max_tilt"):
        assert np.all(np.isfinite(getattr(metrics, name))), name
    assert np.all(np.isfinite(metrics.forward_speed[ok]))
    assert np.all(np.isnan(metrics.fall_time[ok]))
    k = len(trace.t)
    assert trace.q.shape == trace.q_plan.shape == (n, k, 12)
    assert trace.torso_pos.shape == (n, k, 3)
    assert trace.cop.shape == trace.zmp_plan.shape == (n, k, 2)
    assert trace.sole_pos.shape == (n, k, 2, 3)
    np.testing.assert_allclose(np.diff(trace.t), 0.01)
    assert trace.t[-1] >= trace.t_end.max() + SETTLE - 0.01
    np.testing.assert_allclose(metrics.planned_speed, GAITS[:, 1] / GAITS[:, 0], rtol=1e-6)


@pytest.mark.slow
def test_standing_stays_up(native_position) -> None:
    m, trace = native_position
    assert not m.fell[STAND] and not m.flagged[STAND]
    assert m.max_tilt[STAND] < math.radians(3.0)
    assert abs(m.forward_speed[STAND]) < 1e-3  # [m/s]
    assert m.slip[STAND] < 2e-3  # [m]
    assert m.joint_rmse[STAND] < math.radians(1.0)
    assert m.peak_torque_ratio[STAND] < 0.5
    # Weight on the floor at the end: the soles carry the whole robot.
    weight = trace.foot_force[STAND, -1].sum()
    np.testing.assert_allclose(weight, sim.robot.TOTAL_MASS * 9.81, rtol=0.02)


@pytest.mark.slow
def test_impossible_gait_caught(native) -> None:
    m, _ = native
    assert m.fell[IMPOSSIBLE] or m.flagged[IMPOSSIBLE]
    assert m.flagged[IMPOSSIBLE]  # its legs cannot reach: the plan itself is flagged


def _assert_agrees_with_native(a: sim.SimMetrics, b: sim.SimMetrics) -> None:
    """Float32 metrics b of an MJX implementation against native MuJoCo's (float64) a."""
    np.testing.assert_array_equal(a.fell, b.fell)
    np.testing.assert_array_equal(a.flagged, b.flagged)
    for i in (STAND, WALK):
        assert abs(a.joint_rmse[i] - b.joint_rmse[i]) < ATOL_RMSE, i
        assert abs(a.slip[i] - b.slip[i]) < ATOL_SLIP, i
        np.testing.assert_allclose(b.energy[i], a.energy[i], rtol=RTOL_ENERGY)
        np.testing.assert_allclose(b.peak_torque_ratio[i], a.peak_torque_ratio[i], rtol=RTOL_PEAK)
    assert abs(a.cop_rmse[STAND] - b.cop_rmse[STAND]) < ATOL_COP
    assert abs(a.forward_speed[STAND] - b.forward_speed[STAND]) < 1e-3


@pytest.mark.slow
def test_mjx_agrees_with_native(native, mjx_metrics) -> None:
    _assert_agrees_with_native(native[0], mjx_metrics)


# The warp conditions are strings: pytest evaluates them when the test runs, not when it collects
# the file (importing MuJoCo Warp costs each worker about 10 s).
@pytest.mark.slow
@pytest.mark.skipif("not sim.warp_available()", reason="needs warp-lang (MJX's MuJoCo Warp)")
def test_warp_agrees_with_native(native) -> None:
    b = sim.simulate(_params(), SHORT, backend="warp", settle_time=SETTLE)
    _assert_agrees_with_native(native[0], b)


@pytest.mark.skipif("not sim.warp_available()", reason="needs warp-lang (MJX's MuJoCo Warp)")
def test_warp_buffers_hold_both_soles_pressed_into_the_floor() -> None:
    # MuJoCo Warp's box-plane collision makes a contact at every corner below the floor, where
    # native MuJoCo keeps the deepest 4. Both soles sunk deeper than they are thick (as in falls)
    # give Warp 16 contacts; their rows, with every joint limit on top, must fit the buffers that
    # sim.mjx_data allots a gait, or Warp drops rows and the fall's physics is wrong.
    from mujoco.mjx.third_party import mujoco_warp as mjw

    m = sim.sim_model()
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    soles = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"{p}_sole") for p in "lr"]
    top = max(d.geom_xpos[g][2] + m.geom_size[g][2] for g in soles)
    d.qpos[nm.root_qpos_index(m) + 2] -= top + 0.005
    mujoco.mj_forward(m, d)
    assert d.ncon == 8
    dw = mjw.put_data(m, d, nconmax=64, njmax=256)
    mjw.forward(mjw.put_model(m), dw)
    nacon, nefc = int(dw.nacon.numpy()[0]), int(dw.nefc.numpy()[0])
    assert nacon == 16 <= sim_mjx._WARP_CONTACTS_PER_GAIT
    assert nefc + int(m.jnt_limited.sum()) <= sim_mjx._WARP_ROWS_PER_GAIT


def test_warp_backend_asks_for_warp_lang(tmp_path, monkeypatch, capsys) -> None:
    from naogait_jax.app import verify

    monkeypatch.setattr(sim, "warp_available", lambda: False)
    with pytest.raises(ValueError, match=r"naogait_jax\[warp\]"):
        sim.simulate(_params(), SHORT, backend="warp")
    with pytest.raises(SystemExit) as e:
        verify.main([str(tmp_path), "--backend", "warp"])
    assert e.value.code == 2
    assert "warp-lang" in capsys.readouterr().err


def test_mjx_model_picks_warp_graph_mode(monkeypatch) -> None:
    """On a GPU the Warp step replays one staged CUDA graph (MJX's own default captures anew at
    every step in a scan: BENCHMARKS.md); on a CPU MJX's choice stands; bad names are refused."""
    from types import SimpleNamespace

    from mujoco import mjx
    from mujoco.mjx.warp import types as warp_types

    seen = []
    monkeypatch.setattr(sim_mjx, "warp_available", lambda: True)
    monkeypatch.setattr(
        mjx, "put_model", lambda m, **kw: seen.append(kw) or SimpleNamespace(_impl=None)
    )
    modes = SimpleNamespace(**{g: g.lower() for g in sim.WARP_GRAPH_MODES})
    monkeypatch.setattr(warp_types, "GraphMode", modes)
    m = sim.sim_model()
    gpu, cpu = SimpleNamespace(platform="gpu"), SimpleNamespace(platform="cpu")
    sim.mjx_model(m, "warp", device=gpu)
    sim.mjx_model(m, "warp", "WARP", device=gpu)
    sim.mjx_model(m, "warp", device=cpu)
    sim.mjx_model(m, "jax", device=gpu)
    assert [kw.get("graph_mode") for kw in seen] == ["warp_staged", "warp", None, None]
    assert [kw["impl"] for kw in seen] == ["warp", "warp", "warp", "jax"]
    with pytest.raises(ValueError, match="graph_mode"):
        sim.mjx_model(m, "warp", "FASTEST", device=gpu)
    monkeypatch.setattr(sim_mjx, "warp_available", lambda: False)
    with pytest.raises(ValueError, match=r"naogait_jax\[warp\]"):
        sim.mjx_model(m, "warp", device=gpu)


def test_warp_sensor_masks_fit_int32() -> None:
    """MJX 4.2's Warp step passes its sensor-type bitmasks as int32: the contact sensors' bit
    (type 42, which MuJoCo Warp never reads) is cleared, a high type it reads is refused, and
    masks that fit are left alone."""
    import dataclasses

    @dataclasses.dataclass(frozen=True)
    class Stub:
        sensor_plain_types: int = 0
        sensor_maybe_plain_types: int = 0
        _impl: object = None

        def replace(self, **kw):
            return dataclasses.replace(self, **kw)

    contact, frc = int(mujoco.mjtSensor.mjSENS_CONTACT), int(mujoco.mjtSensor.mjSENS_ACTUATORFRC)
    mask = (1 << contact) | (1 << frc)
    fixed = sim_mjx._warp_int32_sensor_masks(Stub(_impl=Stub(mask, mask)))._impl
    assert fixed.sensor_plain_types == fixed.sensor_maybe_plain_types == 1 << frc
    fits = Stub(_impl=Stub(1 << frc, 0))
    assert sim_mjx._warp_int32_sensor_masks(fits) is fits
    epot = 1 << int(mujoco.mjtSensor.mjSENS_E_POTENTIAL)
    with pytest.raises(ValueError, match="backend 'mjx'"):
        sim_mjx._warp_int32_sensor_masks(Stub(_impl=Stub(0, epot | mask)))


def test_bad_arguments() -> None:
    with pytest.raises(ValueError, match="backend"):
        sim.simulate(_params(), SHORT, backend="gpu-please")
    with pytest.raises(ValueError, match="interpolation"):
        sim.simulate(_params(), SHORT, interpolation="cubic")
    with pytest.raises(ValueError, match="whole number"):
        sim.simulate(_params(), SHORT, control_rate=33.0)
    with pytest.raises(ValueError, match="warp_graph_mode"):
        sim.simulate(_params(), SHORT, backend="native", warp_graph_mode="WARP")
    with pytest.raises(ValueError, match="warp_graph_mode"):
        sim.simulate(_params(), SHORT, backend="mjx", warp_graph_mode="WARP")


def test_sim_config() -> None:
    assert sim.sim_config().n_steps == sim.DEFAULT_STEADY_STEPS + 1
    assert sim.sim_config(SHORT).n_steps == SHORT.n_steps
    assert sim.sim_config(SHORT, 4).n_steps == 5


# --- verification of a results folder ------------------------------------------------------------
def _write_results(folder, X: np.ndarray, best: np.ndarray, config: GaitConfig) -> None:
    import json

    folder.mkdir(parents=True, exist_ok=True)
    # Header as the CLI writes it, but shuffled and padded: the reader goes by names.
    header = ["H_mm", " T_s", "Z1_m", "Z2_m", "Y_m", "Y1_m", "violation", "representative"]
    rows = [[x[1] * 1e3, x[0], x[2], x[3], x[4], x[5], 0.5, int(i == 0)] for i, x in enumerate(X)]
    text = "\n".join(",".join(str(v) for v in r) for r in [header, *rows])
    (folder / "pareto.csv").write_text(text + "\n")
    si = dict(zip(("T", "H", "Z1", "Z2", "Y", "Y1"), map(float, best), strict=True))
    (folder / "best_gait.json").write_text(json.dumps({"params_SI": si, "violation": 0.25}))
    (folder / "config.json").write_text(json.dumps({"gait": config.to_dict(), "other": 1}))


def test_read_results_folder(tmp_path) -> None:
    from naogait_jax.app import verify

    _write_results(tmp_path, GAITS[:2], GAITS[1], SHORT)
    gaits = verify.read_pareto(tmp_path / "pareto.csv")
    assert len(gaits) == 2
    np.testing.assert_allclose(gaits[1].x, GAITS[1], rtol=1e-12)
    assert gaits[0].source.endswith("(representative)") and gaits[0].planned_violation == 0.5
    best = verify.read_best_gait(tmp_path / "best_gait.json")
    np.testing.assert_allclose(best.x, GAITS[1])
    assert verify.read_gait_config(tmp_path / "config.json") == SHORT
    (tmp_path / "pareto.csv").write_text("T_s,H_m\n")
    with pytest.raises(verify.ResultsError, match="Z1"):
        verify.read_pareto(tmp_path / "pareto.csv")


def test_verify_cli_bad_folder(tmp_path) -> None:
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parents[2] / "scripts" / "verify.py"
    res = subprocess.run(
        [sys.executable, str(script), str(tmp_path / "absent")], capture_output=True, text=True
    )
    assert res.returncode == 2
    assert res.stderr.strip().count("\n") == 0 and "not found" in res.stderr


def test_verify_cli_bad_solver_settings(tmp_path, capsys) -> None:
    from naogait_jax.app import verify

    bad_args = (
        (["--iterations", "0"], "must be >= 1"),
        (["--ls-iterations", "-1"], "must be >= 1"),
        (["--tolerance", "0"], "must be positive"),
    )
    for bad, says in bad_args:
        with pytest.raises(SystemExit) as e:
            verify.main([str(tmp_path), *bad])
        assert e.value.code == 2
        assert says in capsys.readouterr().err


def test_sim_model_solver_overrides() -> None:
    m = sim.sim_model(iterations=3, ls_iterations=2, tolerance=1e-6)
    assert (m.opt.iterations, m.opt.ls_iterations, m.opt.tolerance) == (3, 2, 1e-6)
    assert sim.sim_model().opt.tolerance == nm.load_model().opt.tolerance


@pytest.mark.slow
def test_verify_results_end_to_end(tmp_path, native) -> None:
    from naogait_jax.app import verify

    # Same config, batch size and longest walk as the `native` fixture: no new compilation.
    _write_results(tmp_path, GAITS[[STAND]], GAITS[WALK], SHORT)
    summary = verify.verify_results(
        tmp_path, steady_steps=1, video=False, verbose=False, settle_time=SETTLE
    )
    assert summary["n_gaits"] == 3 and summary["video"] is None
    lines = (tmp_path / "verify.csv").read_text().strip().splitlines()
    assert len(lines) == 4 and lines[0].startswith("label,source,pareto_row,T_s")
    assert lines[1].startswith("best,") and lines[3].startswith("seed_table5,")
    for name in ("joints", "cop_zmp", "torso", "speed"):
        assert (tmp_path / "plots" / f"verify_{name}.png").stat().st_size > 10_000
    m, _ = native
    assert summary["best"]["fell"] == bool(m.fell[WALK])
    np.testing.assert_allclose(summary["best"]["joint_rmse"], m.joint_rmse[WALK], rtol=1e-9)


# A gait of an earlier Pareto set (0.093 m/s); LOW_LIFT keeps the energy optimum's lift of 0.7
# mm, which the position servo's sag under the weight swallows; LIFT is the default clearance.
FRONT_GAIT = np.array([0.90, 0.0931, 0.0, 0.1801, 0.0599, -0.0202])
LOW_LIFT, LIFT = 0.0007, 0.015


@pytest.mark.slow
def test_verdict_plain_servo_skates_feedforward_walks() -> None:
    gaits = np.stack([FRONT_GAIT] * 3)
    gaits[:, 2] = (LOW_LIFT, LIFT, LIFT)
    p = GaitParams(*gaits.T)
    plain = sim.simulate(p, steady_steps=4, controller="position", backend="native")
    ff = sim.simulate(p, steady_steps=4, backend="native")  # feedforward: the default
    assert not plain.walks[0] and not plain.walks[1]  # the verdict can fail ...
    assert not plain.fell.any()  # ... where "did it fall?" alone reads as success
    assert plain.swing_load[0] > 4 * sim.WALK_SWING_LOAD  # the swing foot stays loaded
    assert ff.walks[1] and ff.walks[2]
    assert abs(ff.speed_ratio[1] - 1.0) < sim.WALK_SPEED_TOL
    assert ff.swing_load[1] < sim.WALK_SWING_LOAD and ff.net_slip[1] < sim.WALK_NET_SLIP


# 0.25 m/s on the fast family (docs/gait_model.md, "Preview hip path"): T = 0.25 s, H = 62.5 mm.
QUARTER = np.array([0.25, 0.0625, 0.015, 0.14, 0.111, 0.0])


@pytest.mark.slow
def test_fast_family_walks_a_quarter_metre_a_second() -> None:
    """The preview hip path with its family's cruise swing walks a NAO walking engine's speed."""
    p = GaitParams(*QUARTER[:, None])
    m = sim.simulate(p, GaitConfig(hip_path="preview"), steady_steps=4, backend="native")
    assert m.walks[0] and not m.fell[0]
    assert m.forward_speed[0] > 0.23  # [m/s] 0.237 measured (ratio 0.95)


def test_walk_metrics_on_a_made_up_rollout() -> None:
    """swing_load and net_slip against hand-computed values on a synthetic trace."""
    # One gait, 7 ticks; left foot planned in contact at ticks 0-2 and 5-6, right throughout.
    contact = np.ones((1, 7, 2), bool)
    contact[0, 3:5, 0] = False
    sole = np.zeros((1, 7, 2, 2))
    sole[0, :, 0, 0] = [0.0, 0.001, 0.003, 0.1, 0.2, 0.2, 0.204]  # left: creeps 3 mm, then 4 mm
    sole[0, :, 1, 1] = [0.0, 0.0, 0.0, 0.002, 0.002, 0.002, 0.002]  # right: creeps 2 mm
    alive = np.ones((1, 7), bool)
    # Phases: left 0-2 (3 mm), left 5-6 (4 mm), right 0-6 (2 mm); one lift-off.
    np.testing.assert_allclose(sim_metrics._net_slip(contact, sole, alive), [0.009], atol=1e-12)
    force = np.zeros((1, 7, 2))
    force[0, :, 0] = [25.0, 25.0, 25.0, 2.0, 4.0, 25.0, 25.0]
    ref = sim_grid._Reference(
        t=np.arange(7) * 0.01, q=None, ctrl=None, hip=None, sole=None, zmp=None,
        contact=contact, flagged=None, steady=np.array([[0.0, 1.0]]), t_end=None,
        planned_speed=None,
    )  # fmt: skip
    weight = sim.robot.TOTAL_MASS * 9.81
    load = sim_metrics._swing_load(ref, force, alive, GaitConfig())
    np.testing.assert_allclose(load, [3.0 / weight], rtol=1e-12)


# 20 gaits spread over the front of `run_ga.py --pop 100 --seed 0`, 4 that do not walk and a
# sweep of foot lift across the swing-load limit: Table 5 (its planned ZMP leaves the support
# polygon: it falls), a gait without lift or sway (it drags its feet at 83% of its speed), one
# without sway and a short fast one (both fall); then FRONT_GAIT with 55 mm of sway and lifts of
# 0, 4 and 10 mm (swing load 8.5%, 0.7% and 0.0% of the weight, by both backends). With the
# rotors fed forward the swing load of lifts of 0.5-2 mm is not monotone (2.6-6.3%, the sole
# chattering on the floor), so the sweep steps over that range.
SWEEP_LIFT = np.array([0.0, 0.004, 0.010])  # [m]
SWEEP_GAIT = FRONT_GAIT.copy()
SWEEP_GAIT[4] = 0.055  # [m] sway
VERDICT_GAITS = np.vstack(
    [
        np.loadtxt(
            Path(__file__).parents[1] / "data" / "front_sample.csv", delimiter=",", skiprows=1
        ),  # fmt: skip
        [0.70, 0.0798, 0.020, 0.185, 0.0359, -0.0265],
        [0.80, 0.06, 0.0, 0.185, 0.0, 0.0],
        [0.80, 0.06, 0.015, 0.185, 0.0, 0.0],
        [0.60, 0.10, 0.015, 0.19, 0.03, -0.02],
        np.column_stack(
            [np.tile(SWEEP_GAIT[:2], (3, 1)), SWEEP_LIFT, np.tile(SWEEP_GAIT[3:], (3, 1))]
        ),  # fmt: skip
    ]
)
TABLE5, DRAGS, NO_SWAY, SHORT_FAST = 20, 21, 22, 23
FALLS = [TABLE5, NO_SWAY, SHORT_FAST]
SWEEP = np.arange(24, 27)
FALL_TIMES = {TABLE5: 2.58, NO_SWAY: 2.13, SHORT_FAST: 1.99}  # [s] native MuJoCo, 4 steady steps


@pytest.fixture(scope="module")
def verdicts():
    """The verdict gaits walked on native MuJoCo and on MJX (feed-forward, 4 steady steps)."""
    p = GaitParams(*VERDICT_GAITS.T)
    return sim.simulate(p, steady_steps=4, backend="native"), sim.simulate(
        p, steady_steps=4, backend="mjx"
    )


@pytest.mark.slow
def test_falls_are_detected_and_timed_on_both_backends(verdicts) -> None:
    for m in verdicts:
        assert m.fell[FALLS].all() and not np.delete(m.fell, FALLS).any()
        assert not m.walks[FALLS].any()
        np.testing.assert_allclose(m.fall_time[FALLS], list(FALL_TIMES.values()), atol=0.05)
        assert np.isnan(np.delete(m.fall_time, FALLS)).all()
        assert np.isnan(m.forward_speed[FALLS]).all()  # they fall within the steady steps


@pytest.mark.slow
def test_each_criterion_fails_a_gait_of_the_sample(verdicts) -> None:
    """Gaits that fail the verdict on a criterion the others pass: the low-lift gait on its
    swing load alone; the one without lift or sway on speed and swing load; the sweep of lift
    crosses the swing-load limit once."""
    a, _ = verdicts
    low = SWEEP[0]
    assert not a.walks[low] and not a.fell[low] and not a.flagged[low]
    assert a.swing_load[low] > sim.WALK_SWING_LOAD
    assert (
        abs(a.speed_ratio[low] - 1) <= sim.WALK_SPEED_TOL and a.net_slip[low] <= sim.WALK_NET_SLIP
    )
    assert a.speed_ratio[DRAGS] < 1 - sim.WALK_SPEED_TOL and not a.fell[DRAGS]
    np.testing.assert_array_equal(a.walks[SWEEP], [False, True, True])
    assert np.all(np.diff(a.swing_load[SWEEP]) < 0)  # the higher the lift, the lighter the swing
    assert a.walks[:20].all()  # the whole front sample walks


@pytest.mark.slow
def test_mjx_walks_verdict_agrees_with_native(verdicts, verdicts_agree) -> None:
    a, b = verdicts
    assert 0 < a.walks.sum() < len(VERDICT_GAITS)  # both verdicts occur in the sample
    verdicts_agree(a, b)
    np.testing.assert_array_equal(a.walks[SWEEP], b.walks[SWEEP])  # across the threshold too
    np.testing.assert_allclose(b.fall_time[FALLS], a.fall_time[FALLS], atol=0.02)  # [s]


def test_walking_representative() -> None:
    from naogait_jax.app import verify

    def gait(label, row, F):
        return verify.Gait(label, "pareto", np.zeros(6), row, objectives=np.asarray(F, float))

    # best (row 1 again), then rows 0-3 of a front; rows 0 and 3 walk, the planner's does not.
    front = [[1.0, 4.0, 1.0], [2.0, 2.0, 2.0], [3.0, 1.0, 2.5], [1.2, 3.0, 1.4]]
    gaits = [gait("best", 1, front[1])] + [gait(f"p{i}", i, f) for i, f in enumerate(front)]
    walks = np.array([False, True, False, False, True])
    i = verify.walking_representative(gaits, walks)
    assert i in (1, 4) and walks[i]  # a walking Pareto gait, never the planner's
    assert verify.walking_representative(gaits, np.array([True] * 5)) == 0  # it walks: kept
    assert verify.walking_representative(gaits, np.zeros(5, bool)) is None


@pytest.mark.slow
def test_exported_commands_are_what_the_simulation_sends() -> None:
    from naogait_jax.app import io
    from naogait_jax.gait.params import DEFAULT_CONFIG
    from naogait_jax.sim import servo

    x = FRONT_GAIT.copy()
    x[2] = LIFT
    rep = io.gait_report(x, DEFAULT_CONFIG)
    cmd = io.servo_command_trajectory(rep)  # (K, 12) at 100 Hz
    ref = sim_grid._reference(GaitParams(*x[:, None]), DEFAULT_CONFIG, 100.0, 0.0, sim.sim_model())
    k = min(len(cmd), ref.ctrl.shape[1])
    assert k > 500
    np.testing.assert_allclose(cmd[:k], ref.ctrl[0, :k], atol=2e-5)  # [rad], float32 plans
    q = rep["traj"]["q"]
    assert np.abs(cmd - q).max() > math.radians(1.0)  # the load is fed forward ...
    kp, b = servo.servo_gains()
    stiff = io.servo_command_trajectory(rep, kp=2 * kp, damping=b)  # ... through the gains
    lo, hi = sim.robot.JOINT_LIMITS.T
    inside = (cmd > lo + 1e-3) & (cmd < hi - 1e-3)
    np.testing.assert_allclose((stiff - q)[inside], (cmd - q)[inside] / 2, atol=1e-9)


@pytest.mark.skipif("sim.warp_available()", reason="the message is about warp-lang being absent")
def test_no_warp_message_without_the_warp_extra() -> None:
    import subprocess
    import sys

    code = (
        "from naogait_jax.sim import rollout as sim; "
        "sim.warp_available(); sim.mjx_model(sim.sim_model())"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "warp" not in (r.stdout + r.stderr).lower(), r.stdout + r.stderr


@pytest.mark.slow
def test_balance_feedback_zero_gains_is_the_open_loop_and_rights_a_forward_torso(
    front_sample,
) -> None:
    from naogait_jax.sim import servo

    gaits = front_sample[[0, 3]]
    p = GaitParams(*gaits.T)
    lean = sim.ModelError(torso_com=(0.010, 0.0, 0.0))  # 10 mm further forward than planned
    ff = sim.simulate(p, steady_steps=4, backend="native", model_error=lean)
    zero = servo.BalanceGains(*([0.0] * len(servo.BalanceGains._fields)))
    same = sim.simulate(
        p, steady_steps=4, backend="native", model_error=lean,
        controller="feedforward+balance", balance_gains=zero,
    )  # fmt: skip
    for name in ("forward_speed", "joint_rmse", "swing_load", "net_slip", "energy"):
        # (tick by tick the solver starts each tick without its warm start: rounding only)
        np.testing.assert_allclose(getattr(same, name), getattr(ff, name), rtol=1e-6, err_msg=name)
    bal = sim.simulate(
        p, steady_steps=4, backend="native", model_error=lean, controller="feedforward+balance"
    )
    assert not ff.walks.any() and bal.walks.all()
    nominal = sim.simulate(p, steady_steps=4, backend="native")
    nominal_bal = sim.simulate(
        p, steady_steps=4, backend="native", controller="feedforward+balance"
    )
    assert nominal.walks.all() and nominal_bal.walks.all()
    assert np.all(np.abs(nominal_bal.forward_speed / nominal.forward_speed - 1) < 0.02)


@pytest.mark.slow
def test_mjx_balance_feedback_agrees_with_native(front_sample) -> None:
    gaits = front_sample[[0, 10]]
    p = GaitParams(*gaits.T)
    kw = dict(steady_steps=2, controller="feedforward+balance",
              model_error=sim.ModelError(torso_com=(0.010, 0.0, 0.0)))  # fmt: skip
    a = sim.simulate(p, backend="native", **kw)
    b = sim.simulate(p, backend="mjx", **kw)
    np.testing.assert_array_equal(a.walks, b.walks)
    np.testing.assert_allclose(b.forward_speed, a.forward_speed, atol=3e-3)
    np.testing.assert_allclose(b.joint_rmse, a.joint_rmse, atol=ATOL_RMSE)


@pytest.mark.slow
def test_tracking_and_adaptation_take_up_a_softer_servos_lag(front_sample) -> None:
    """Servos 30% softer than the commands assume lag their plan. The balance controller's
    joint tracking (`BalanceGains.leg_pitch`) takes up part of that lag and its adaptive
    feed-forward (`feedforward_rate`) more; each with the right sign: the joints follow the
    plan closer with it than without it, and further with it reversed."""
    from naogait_jax.sim import servo

    p = GaitParams(*front_sample[[0, 3]].T)
    kw = dict(steady_steps=2, backend="native", controller="feedforward+balance",
              model_error=sim.ModelError(kp_scale=0.7))  # fmt: skip
    on = servo.BalanceGains()
    no_track = dict(leg_pitch=0.0, leg_pitch_rate=0.0)
    variants = {
        "on": on,
        "no adaptation": on._replace(feedforward_rate=0.0),
        "neither": on._replace(feedforward_rate=0.0, **no_track),
        "tracking reversed": on._replace(feedforward_rate=0.0, **no_track)._replace(
            leg_pitch=-on.leg_pitch
        ),
        "adaptation reversed": on._replace(feedforward_rate=-on.feedforward_rate, **no_track),
    }
    rmse = {k: sim.simulate(p, balance_gains=g, **kw).joint_rmse for k, g in variants.items()}
    assert np.all(rmse["no adaptation"] < 0.9 * rmse["neither"]), rmse
    assert np.all(rmse["on"] < 0.9 * rmse["no adaptation"]), rmse
    assert np.all(rmse["tracking reversed"] > rmse["neither"]), rmse
    assert np.all(rmse["adaptation reversed"] > rmse["neither"]), rmse


def test_feedforward_commands_give_the_load_the_rotor_and_the_back_emf() -> None:
    """At the planned motion a servo commanded `servo.commands` gives kp (q_cmd - q) = tau +
    J qdd + b qd, each joint with the model file's gains and armature; the HipYawPitch pair
    (one motor) the pair's sum through one command."""
    from naogait_jax.sim import servo

    m = nm.load_model()
    dofs = [m.jnt_dofadr[nm.joint_id(m, j)] for j in sim.robot.JOINTS]
    kp, b = servo.servo_gains()
    J = m.dof_armature[dofs]
    np.testing.assert_allclose(servo.rotor_inertia(), J, rtol=1e-12)  # what the model carries
    rng = np.random.default_rng(0)
    q, qd, qdd, tau = (rng.normal(size=(5, 12)) * s for s in (0.3, 2.0, 40.0, 3.0))
    q[:, 6] = q[:, 0]  # the plan keeps the pair's angles equal
    cmd = servo.commands(q, qd, qdd, tau)
    need = tau + J * qdd + b * qd
    rest = [k for k in range(12) if k not in servo.HIP_YAW_PITCH]
    np.testing.assert_allclose((kp * (cmd - q))[:, rest], need[:, rest], rtol=1e-12, atol=1e-12)
    i, j = servo.HIP_YAW_PITCH
    pair = kp[i] * (cmd[:, i] - q[:, i]) + kp[j] * (cmd[:, j] - q[:, j])
    np.testing.assert_allclose(pair, need[:, i] + need[:, j], rtol=1e-12, atol=1e-12)
