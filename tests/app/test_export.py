"""scripts/export_gait.py: picking a gait of a front, the gait table, and the exported files."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from naogait_jax.app import export, io
from naogait_jax.app.settings import RunSettings

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "scripts" / "export_gait.py"


def _front(speeds, robustness=None, S=None) -> export.Front:
    """A front whose gaits plan the given speeds (T = 0.8 s) and the given S objectives."""
    v = np.asarray(speeds, float)
    X = np.tile([0.8, 0.0, 0.015, 0.18, 0.05, -0.02], (len(v), 1))
    X[:, 1] = v * 0.8
    F = np.stack([np.ones_like(v) if S is None else np.asarray(S, float), v, 1 / v], -1)
    rob = None if robustness is None else np.asarray(robustness, float)
    return export.Front(Path("."), X, F, rob, RunSettings())


def _verdicts(front, walks) -> export.Verdicts:
    return export.Verdicts(front, walks=walks)  # known verdicts: nothing is simulated


def test_each_selector_picks_its_gait():
    f = _front([0.10, 0.20, 0.30, 0.25, 0.15], robustness=[0.9, 1.0, 1.0, 1.0, 0.5])
    v = _verdicts(f, [1, 1, 0, 1, 1])  # the fastest plan (row 2) does not walk
    assert export.pick(f, v, "row", 2)[0] == 2  # a row is exported as asked, walking or not
    assert export.pick(f, v, "fastest")[0] == 3
    assert export.pick(f, v, "speed", 0.29)[0] == 3  # nearest that walks, not row 2
    assert export.pick(f, v, "speed", 0.16)[0] == 4
    assert export.pick(f, v, "most-robust")[0] == 3  # 1.0 at 0.25 m/s beats 1.0 at 0.20
    with pytest.raises(export.verify.ResultsError, match="rows 0 to 4"):
        export.pick(f, v, "row", 5)
    with pytest.raises(export.verify.ResultsError, match="no gait"):
        export.pick(f, _verdicts(f, np.zeros(5)), "fastest")


def test_gait_table_has_a_band_for_every_speed_of_the_front():
    speeds = [0.151, 0.160, 0.180, 0.190, 0.262, 0.240]
    f = _front(speeds, robustness=[1.0, 0.9, 0.8, 1.0, 1.0, 0.7], S=[1, 2, 3, 4, 5, 6])
    walks = np.array([True, True, True, True, False, True])
    table = export.gait_table(f, walks)
    lo = [r["speed_lo_mps"] for r in table]
    np.testing.assert_allclose(lo, [0.15, 0.175, 0.2, 0.225, 0.25])
    assert [r["pareto_row"] for r in table] == [0, 3, None, 5, None]  # most robust; walking
    f.robustness = None  # without robustness: the least ZMP error S
    assert [r["pareto_row"] for r in export.gait_table(f, walks)][:2] == [0, 2]
    for r in table:
        inside = [v for v in speeds if r["speed_lo_mps"] <= v < r["speed_hi_mps"]]
        assert r["pareto_row"] is None or speeds[r["pareto_row"]] in inside


def test_a_speed_a_hair_under_a_band_edge_is_in_that_band():
    f = _front([0.15 - 2e-11, 0.16, 0.19])
    table = export.gait_table(f, np.ones(3, bool))
    assert [r["pareto_row"] for r in table] == [0, 2] and table[0]["speed_lo_mps"] == 0.15


def _verify_files(folder: Path, X: np.ndarray, settings: dict, walks) -> None:
    """verify.csv and verify.json as verify.py writes them (the columns export reads)."""
    cols = ["label", "source", "pareto_row", "T_s", "H_m", "Z1_m", "Z2_m", "Y_m", "Y1_m", "walks"]
    rows = [["best", "best_gait.json", 0, *X[0], 1]]
    rows += [
        [f"pareto_{i}", "pareto", i, *x, w] for i, (x, w) in enumerate(zip(X, walks, strict=True))
    ]
    io.write_csv(folder / "verify.csv", cols, rows)
    io.atomic_write_json(folder / "verify.json", {"settings": settings})


def test_verdicts_come_from_verify_csv_only_for_the_same_simulation(tmp_path):
    f = _front([0.10, 0.20, 0.30])
    f.run_dir = tmp_path
    same = {"backend": "native", "steady_steps": 10, "interpolation": "hold",
            "controller": "feedforward"}  # fmt: skip
    _verify_files(tmp_path, f.X, same, [1, 0, 1])
    v = export.Verdicts(f)
    assert v.source == "verify.csv" and v.walks.tolist() == [1.0, 0.0, 1.0]
    assert export.Verdicts(f, "feedforward+balance").source == "simulated"  # another controller
    for other in ({"steady_steps": 4}, {"backend": "mjx"}, {"timestep": 0.001}):
        _verify_files(tmp_path, f.X, {**same, **other}, [1, 0, 1])
        assert export.Verdicts(f).source == "simulated", other
    moved = f.X.copy()
    moved[1, 1] += 1e-3  # written for another front
    _verify_files(tmp_path, moved, same, [1, 0, 1])
    assert export.Verdicts(f).source == "simulated"


def test_unreadable_files_are_one_line_and_exit_2(tmp_path, capsys):
    f = _front([0.10, 0.20])
    cols = ["T_s", "H_m", "Z1_m", "Z2_m", "Y_m", "Y1_m", "S_m", "E_J", "F_v_s_per_m", "robustness"]
    rows = [[*x, *F, r] for x, F, r in zip(f.X, f.F, ("1", "n/a"), strict=True)]
    text = io.csv_text(cols, rows)
    (tmp_path / io.PARETO_FILE).write_text(text)
    assert export.main([str(tmp_path), "--fastest"]) == 2
    assert "robustness" in capsys.readouterr().err
    short = text.replace(",n/a\n", "\n").replace(",1\n", "\n", 1)  # rows without the cell
    (tmp_path / io.PARETO_FILE).write_text(short)
    assert export.read_front(tmp_path).robustness is None  # no whole column: not known


def test_bad_input_is_one_line_and_exit_2(tmp_path):
    for args in ([str(tmp_path / "absent"), "--fastest"], [str(tmp_path), "--speed", "-1"],
                 [str(tmp_path)], [str(tmp_path), "--row", "1", "--fastest"]):  # fmt: skip
        r = subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True, text=True,
                           timeout=300)  # fmt: skip
        assert r.returncode == 2, (args, r.stderr)
        assert r.stderr.strip().count("\n") == 0 and "Traceback" not in r.stderr, r.stderr


@pytest.fixture(scope="module")
def front_folder(tmp_path_factory, front_sample) -> Path:
    """A results folder of five gaits of a default front (as run_ga.py writes it)."""
    import naogait_jax as ng

    out = tmp_path_factory.mktemp("export") / "run"
    out.mkdir()
    X = front_sample[[0, 5, 10, 15, 19]].astype(np.float32)
    ev = ng.evaluate(ng.GaitParams.from_array(X))
    io.write_pareto_csv(out / io.PARETO_FILE, X, np.asarray(ev.objectives), np.zeros(5), 0)
    io.atomic_write_json(out / io.CONFIG_FILE, io.to_jsonable(RunSettings().to_dict()))
    return out


@pytest.mark.slow
def test_fastest_export_replays_in_the_simulator_and_walks(front_folder):
    """`--fastest` writes the gait's files; its servo commands are what the simulator sends
    that gait (to float32 planning), and the simulator's verdict, in gait.json, is that it
    walks. Then the gait table covers the front's speeds."""
    from naogait_jax.gait.params import DEFAULT_CONFIG, GaitParams
    from naogait_jax.sim import control_grid, rollout

    r = subprocess.run([sys.executable, str(SCRIPT), str(front_folder), "--fastest"],
                       capture_output=True, text=True, timeout=1200)  # fmt: skip
    assert r.returncode == 0, r.stderr[-3000:]
    front = export.read_front(front_folder)
    row = int(np.argmax(front.speed))  # the front sample's gaits all walk: the fastest plan
    folder = front_folder / export.GAITS_DIR / f"row_{row}"
    assert f"row {row}:" in r.stdout and "walks at" in r.stdout
    rec = json.loads((folder / export.GAIT_FILE).read_text())
    assert rec["verdict"]["walks"] and rec["chosen_by"] == "the fastest that walks"
    for name in io.export_names("gait").values():
        assert (folder / name).is_file(), name
    with open(folder / "gait_commands.csv", newline="") as f:
        rows = list(csv.reader(f))[1:]
    cmd = np.array([[float(c) for c in r[1:]] for r in rows])
    x = front.X[row]
    ref = control_grid._reference(GaitParams(*x[:, None]), DEFAULT_CONFIG, 100.0, 0.0,
                                  rollout.sim_model())  # fmt: skip
    k = min(len(cmd), ref.ctrl.shape[1])
    assert k > 500
    np.testing.assert_allclose(cmd[:k], ref.ctrl[0, :k], atol=2e-5)
    assert export.main([str(front_folder), "--table"]) == 0
    with open(front_folder / export.GAITS_DIR / export.GAIT_TABLE_FILE, newline="") as f:
        table = list(csv.DictReader(f))
    assert float(table[0]["speed_lo_mps"]) <= front.speed.min()
    assert float(table[-1]["speed_hi_mps"]) > front.speed.max()
    for r in table:  # the front sample walks: every band that holds a gait has one, exported
        lo, hi = float(r["speed_lo_mps"]), float(r["speed_hi_mps"])
        if np.any((front.speed >= lo) & (front.speed < hi)):
            assert (front_folder / export.GAITS_DIR / r["folder"] / export.GAIT_FILE).is_file(), r
