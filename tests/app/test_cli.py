"""The command line end to end: files, units, exports, bad arguments, resume, interrupt.

The runs use a tiny budget (pop 12, 4 generations) and a short walk (3 steps, 16 samples a
step) so that compiling stays quick; the persistent compilation cache (the CLI's default,
~/.cache/naogait_jax/jax, or $NAOGAIT_JAX_CACHE_DIR) lets the later runs skip compiling.
"""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

from naogait_jax.app import cli, io, settings
from naogait_jax.gait.robot import CONTROL_RATE_HZ, JOINTS
from naogait_jax.optim import pareto

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "scripts" / "run_ga.py"
SMALL = {
    "gait": {"n_steps": 3, "samples_per_step": 16, "start_samples": 16, "stop_samples": 16},
}
BUDGET = ["--pop", "12", "--gens", "4", "--checkpoint-every", "2"]
SEED = 6  # the budget finds 4 feasible gaits of SMALL from this seed (from 3, none)
EXPECTED_FILES = (
    io.CONFIG_FILE,
    io.RUN_INFO_FILE,
    io.CHECKPOINT_FILE,
    io.HISTORY_FILE,
    io.PARETO_FILE,
    io.BEST_GAIT_FILE,
    io.TRAJECTORY_FILE,
    io.NAOQI_FILE,
)
PLOTS = ("pareto.png", "hypervolume.png", "zmp.png", "joints.png", "paths.png")


def run_cli(args, timeout=900, **kw) -> subprocess.CompletedProcess:
    """`python scripts/run_ga.py ARGS` as a user runs it."""
    return subprocess.run(
        [sys.executable, str(SCRIPT), *map(str, args)],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=ROOT,
        **kw,
    )


def read_rows(path: Path) -> tuple[list[str], list[list[str]]]:
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    return rows[0], rows[1:]


@pytest.fixture(scope="module")
def small_config(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("cfg") / "small.json"
    path.write_text(json.dumps(SMALL))
    return path


@pytest.fixture(scope="module")
def full_run(tmp_path_factory, small_config) -> Path:
    """One uninterrupted run of the tiny budget (the reference for the resume test)."""
    out = tmp_path_factory.mktemp("full") / "run"
    r = run_cli([*BUDGET, "--config", small_config, "--out", out, "--seed", str(SEED)])
    assert r.returncode == 0, r.stderr[-3000:]
    assert "Traceback" not in r.stderr
    return out


# ----------------------------------------------------------------------------- a whole run


@pytest.mark.slow
def test_run_writes_every_file(full_run):
    for name in EXPECTED_FILES:
        assert (full_run / name).is_file(), name
    for name in PLOTS:
        png = full_run / io.PLOTS_DIR / name
        assert png.is_file() and png.stat().st_size > 10_000, name
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not (full_run / io.PLOTS_DIR / "robustness.png").exists()  # no robustness column
    assert not list(full_run.glob(".*.tmp")), "temporary files left behind"


@pytest.mark.slow
def test_config_json_round_trips(full_run):
    saved = json.loads((full_run / io.CONFIG_FILE).read_text())
    s = cli.settings_from_dict(saved)
    assert (s.pop_size, s.generations, s.seed, s.algo) == (12, 4, SEED, "nsga2")
    assert s.gait.n_steps == 3 and s.gait.samples_per_step == 16
    # The default preset is the default optimiser (--preset seed gives the thesis').
    assert (s.nsga2.crossover_prob, s.nsga2.mutation_prob, s.nsga2.eta_crossover) == (0.9, 1.0, 2)
    assert s == cli.settings_from_dict(s.to_dict())  # the derived section is not read back
    info = json.loads((full_run / io.RUN_INFO_FILE).read_text())
    assert info["status"] == "complete" and info["generation"] == 4
    assert len(info["ref_point"]) == 3
    assert info["devices"] == 1  # the CPU is one device unless --devices splits it


@pytest.mark.slow
def test_pareto_csv_header_and_units(full_run):
    header, rows = read_rows(full_run / io.PARETO_FILE)
    assert header[:6] == ["T_s", "H_m", "Z1_m", "Z2_m", "Y_m", "Y1_m"]
    assert header[6:11] == ["H_mm", "Z1_mm", "Z2_mm", "Y_mm", "Y1_mm"]
    assert header[11:14] == ["S_m", "E_J", "F_v_s_per_m"]
    assert header[14:] == ["S_mm", "F_v_s_per_mm", "violation", "representative"]
    assert rows, "pareto.csv has no gait"  # the loop below would pass on an empty file
    for row in rows:
        v = dict(zip(header, map(float, row), strict=True))
        assert v["violation"] == 0.0
        assert v["H_mm"] == pytest.approx(1e3 * v["H_m"], rel=1e-6)
        assert v["S_mm"] == pytest.approx(1e3 * v["S_m"], rel=1e-6)
        assert v["F_v_s_per_m"] == pytest.approx(v["T_s"] / max(v["H_m"], 1e-3), rel=1e-4)
    assert sum(int(r[-1]) for r in rows) == 1  # exactly one representative


@pytest.mark.slow
def test_history_csv(full_run):
    header, rows = read_rows(full_run / io.HISTORY_FILE)
    assert header[8:] == ["min_violation"]
    assert header[:8] == [
        "generation",
        "n_evals",
        "hypervolume",
        "feasible_fraction",
        "best_S_m",
        "best_E_J",
        "best_F_v_s_per_m",
        "elapsed_s",
    ]
    assert [int(r[0]) for r in rows] == [0, 1, 2, 3, 4]
    evals = [int(r[1]) for r in rows]
    assert evals[0] == 12 and np.all(np.diff(evals) == 12)  # the default preset: gap 1, 12 children
    assert all(0.0 <= float(r[3]) <= 1.0 for r in rows)
    assert np.all(np.diff([float(r[7]) for r in rows]) >= 0)


@pytest.mark.slow
def test_best_gait_json(full_run):
    best = json.loads((full_run / io.BEST_GAIT_FILE).read_text())
    assert set(best["params_SI"]) == {"T", "H", "Z1", "Z2", "Y", "Y1"}
    assert best["params_seed_units"]["H_mm"] == pytest.approx(1e3 * best["params_SI"]["H"])
    assert set(best["objectives"]) == {"S_m", "E_J", "F_v_s_per_m"}
    seed_units = best["objectives_seed_units"]
    assert {"S_mm", "E_J", "E_torque_Nmm", "F_v_s_per_m", "F_v_s_per_mm"} <= set(seed_units)
    assert "E_torque" in best["diagnostics"] and best["chosen_by"]
    assert best["seed_table5"]["published_objectives"]["S_mm"] == 211.54


@pytest.mark.slow
def test_trajectory_csv_at_100_hz(full_run):
    header, rows = read_rows(full_run / io.TRAJECTORY_FILE)
    assert header == ["time_s", *JOINTS]
    data = np.array(rows, dtype=float)
    assert data.shape[1] == 13 and data.shape[0] > 100
    assert data[0, 0] == 0.0
    np.testing.assert_allclose(np.diff(data[:, 0]), 1.0 / CONTROL_RATE_HZ, atol=1e-6)
    assert np.all(np.isfinite(data)) and np.all(np.abs(data[:, 1:]) < np.pi)


@pytest.mark.slow
def test_naoqi_json_structure(full_run):
    d = json.loads((full_run / io.NAOQI_FILE).read_text())
    assert d["names"] == list(JOINTS) and len(d["names"]) == 12
    assert len(d["angleLists"]) == 12 and len(d["timeLists"]) == 12
    n = len(d["timeLists"][0])
    assert n > 100
    assert all(len(a) == n for a in d["angleLists"]) and all(len(t) == n for t in d["timeLists"])
    for times in d["timeLists"]:
        assert times[0] > 0 and np.all(np.diff(times) > 0)
    assert d["timeLists"][0][0] == pytest.approx(1.0 / CONTROL_RATE_HZ)
    assert d["isAbsolute"] is True
    # The same angles as the CSV.
    _, rows = read_rows(full_run / io.TRAJECTORY_FILE)
    np.testing.assert_allclose(np.array(d["angleLists"]).T, np.array(rows, float)[:, 1:], atol=1e-6)


# ----------------------------------------------------------------------------- resume


@pytest.mark.slow
def test_killed_run_resumes_to_the_same_result(tmp_path, full_run, small_config):
    out = tmp_path / "killed"
    args = [*BUDGET, "--config", small_config, "--out", out, "--seed", str(SEED), "--quiet"]
    r = run_cli([*args, "--stop-after-gens", "2"])  # leaves the folder as a kill would
    assert r.returncode == 3, r.stderr[-3000:]
    assert (out / io.CHECKPOINT_FILE).exists() and not (out / io.PARETO_FILE).exists()
    _, meta = io.load_checkpoint(out / io.CHECKPOINT_FILE)
    assert meta["generation"] == 2

    r = run_cli(["--resume", "--out", out, "--quiet"])
    assert r.returncode == 0, r.stderr[-3000:]
    assert (out / io.PARETO_FILE).read_bytes() == (full_run / io.PARETO_FILE).read_bytes()
    # The whole final population, not only its feasible front (which a tiny run may lack).
    a, _ = io.load_checkpoint(out / io.CHECKPOINT_FILE)
    b, _ = io.load_checkpoint(full_run / io.CHECKPOINT_FILE)
    for k in ("state_X", "state_F", "state_violation", "state_rank", "state_n_evals"):
        assert a[k].tobytes() == b[k].tobytes(), k
    _, a = read_rows(out / io.HISTORY_FILE)
    _, b = read_rows(full_run / io.HISTORY_FILE)
    drop_time = lambda rows: [row[:7] + row[8:] for row in rows]  # all but elapsed_s
    assert drop_time(a) == drop_time(b)
    best_a = json.loads((out / io.BEST_GAIT_FILE).read_text())
    best_b = json.loads((full_run / io.BEST_GAIT_FILE).read_text())
    assert best_a["params_SI"] == best_b["params_SI"]


@pytest.mark.slow
def test_ctrl_c_leaves_a_usable_folder(tmp_path, small_config):
    out = tmp_path / "interrupted"
    gens = 1_000_000  # far more than it can run before the interrupt (about 100 a second)
    args = ["--pop", "12", "--gens", str(gens), "--checkpoint-every", "2", "--chunk", "2"]
    proc = subprocess.Popen(
        [sys.executable, str(SCRIPT), *args, "--config", str(small_config), "--out", str(out)],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.time() + 600
        while time.time() < deadline and proc.poll() is None:
            ckpt = out / io.CHECKPOINT_FILE
            if ckpt.exists():
                try:
                    if io.load_checkpoint(ckpt)[1]["generation"] >= 2:
                        break
                except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
                    pass  # never half-written (atomic), but it may be replaced while read
            time.sleep(0.1)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=600)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err[-3000:]
    assert "Traceback" not in err
    info = json.loads((out / io.RUN_INFO_FILE).read_text())
    assert info["status"] == "interrupted"
    g = info["generation"]
    assert 2 <= g < gens
    _, rows = read_rows(out / io.HISTORY_FILE)
    assert int(rows[-1][0]) == g
    for name in (io.PARETO_FILE, io.BEST_GAIT_FILE, io.TRAJECTORY_FILE, io.NAOQI_FILE):
        assert (out / name).is_file(), name
    _, meta = io.load_checkpoint(out / io.CHECKPOINT_FILE)
    assert meta["generation"] == g


# ----------------------------------------------------------------------------- bad arguments


@pytest.mark.parametrize(
    "args",
    [
        ["--pop", "0"],
        ["--pop", "-5"],
        ["--pop", "ten"],
        ["--pop", "3"],  # NSGA-II needs 4
        ["--gens", "-1"],
        ["--gens", "1.5"],
        ["--seed", "x"],
        ["--algo", "simulated_annealing"],
        ["--preset", "thesis"],
        ["--checkpoint-every", "0"],
        ["--resume"],
        ["--bogus"],
    ],
)
def test_bad_arguments_exit_2_with_one_line(args, tmp_path, capsys):
    code = cli.main([*args, "--out", str(tmp_path / "o")] if "--resume" not in args else args)
    err = capsys.readouterr().err
    assert code == 2
    assert len(err.strip().splitlines()) == 1, err
    assert "Traceback" not in err and err.startswith("naogait-run-ga: error:")


@pytest.mark.parametrize(
    "config, words",
    [
        ({"popsize": 10}, "unknown setting"),
        ({"gait": {"n_step": 3}}, "unknown setting gait.n_step"),
        ({"nsga2": {"crossover": 0.7}}, "unknown setting nsga2.crossover"),
        ({"gait": {"n_steps": "three"}}, "gait.n_steps must be int"),
        ({"gait": {"n_steps": 1}}, "n_steps"),
        ({"nsga2": {"crossover_prob": 1.5}}, "crossover_prob"),
        ({"ref_point": [1, 2]}, "ref_point"),
        ([1, 2], "JSON object"),
        ({"gait": {"zmp_margin": float("nan")}}, "gait.zmp_margin must be a finite number"),
        ({"gait": {"min_speed": float("inf")}}, "gait.min_speed must be a finite number"),
        ({"ref_point": [1, float("nan"), 2]}, "ref_point must hold finite numbers"),
        ({"export": {"servo_kp": [1.0] * 11}}, "export.servo_kp must be 12 finite numbers"),
        ({"gait": {"min_clearance": 0.03}}, "min_clearance must not exceed"),
    ],
)
def test_bad_config_files_exit_2(config, words, tmp_path, capsys):
    path = tmp_path / "c.json"
    path.write_text(json.dumps(config))
    assert cli.main(["--config", str(path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and words in err, err


def test_missing_or_broken_config_file_exits_2(tmp_path, capsys):
    assert cli.main(["--config", str(tmp_path / "nope.json")]) == 2
    assert "does not exist" in capsys.readouterr().err
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    assert cli.main(["--config", str(bad)]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1


def test_unwritable_out_folder_exits_2(tmp_path, capsys):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    assert cli.main(["--out", str(blocker / "sub"), "--gens", "1"]) == 2
    err = capsys.readouterr().err
    assert "cannot write" in err and len(err.strip().splitlines()) == 1


def test_existing_run_needs_resume_or_force(tmp_path, capsys):
    (tmp_path / io.CONFIG_FILE).write_text("{}")
    assert cli.main(["--out", str(tmp_path)]) == 2
    assert "--resume" in capsys.readouterr().err


def test_resume_with_other_settings_exits_2(tmp_path, capsys):
    (tmp_path / io.CONFIG_FILE).write_text(json.dumps({"pop_size": 12}))
    assert cli.main(["--resume", "--out", str(tmp_path), "--pop", "20"]) == 2
    assert "pop_size" in capsys.readouterr().err


def test_presets_layer_under_config_and_options(tmp_path, capsys):
    from naogait_jax.optim.nsga2 import DEFAULT_PRESET, SEED_PRESET

    parse = cli.build_parser(list_baselines=False).parse_args
    assert cli.resolve_settings(parse([])).nsga2 == DEFAULT_PRESET.config
    s = cli.resolve_settings(parse(["--preset", "seed", "--pop", "20"]))
    assert (s.nsga2, s.pop_size, s.generations) == (SEED_PRESET.config, 20, 100)
    path = tmp_path / "c.json"
    path.write_text(json.dumps({"nsga2": {"mutation_prob": 0.5}}))
    s = cli.resolve_settings(parse(["--preset", "seed", "--config", str(path)]))
    assert (s.nsga2.mutation_prob, s.nsga2.crossover_prob) == (0.5, 0.7)
    (tmp_path / io.CONFIG_FILE).write_text(json.dumps({"pop_size": 12}))
    assert cli.main(["--resume", "--out", str(tmp_path), "--preset", "seed"]) == 2
    assert "--preset" in capsys.readouterr().err


def test_verify_without_verifier_or_model_exits_2(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("NAOGAIT_MODEL", str(tmp_path / "missing.xml"))
    assert cli.main(["--verify", "--out", str(tmp_path / "o"), "--gens", "1"]) == 2
    err = capsys.readouterr().err
    assert ("verify" in err or "model" in err) and len(err.strip().splitlines()) == 1


@pytest.mark.slow
def test_bad_arguments_as_a_subprocess(tmp_path):
    for args in (["--pop", "0"], ["--algo", "nope", "--out", str(tmp_path / "o")]):
        r = run_cli(args, timeout=120)
        assert r.returncode == 2
        assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr


def test_help_exits_0(capsys):
    assert cli.main(["--help"]) == 0
    assert "--resume" in capsys.readouterr().out


# ----------------------------------------------------------------------------- pieces


def test_pareto_csv_rows_in_both_unit_systems(tmp_path):
    X = np.array([[0.7, 0.0798, 0.02, 0.185, 0.0359, -0.0265], [0.9, 0.05, 0.01, 0.19, 0.02, 0.0]])
    X = X.astype(np.float32)
    F = np.array([[0.21154, 1.5, 8.77], [0.3, 0.8, 18.0]], dtype=np.float32)
    io.write_pareto_csv(tmp_path / "p.csv", X, F, np.zeros(2, np.float32), representative=1)
    d = io.read_csv(tmp_path / "p.csv")
    np.testing.assert_allclose(d["H_mm"], 1e3 * X[:, 1], rtol=1e-6)
    np.testing.assert_allclose(d["Y1_mm"], 1e3 * X[:, 5], rtol=1e-6)
    np.testing.assert_allclose(d["S_mm"], 1e3 * F[:, 0], rtol=1e-6)
    np.testing.assert_allclose(d["F_v_s_per_mm"], 1e-3 * F[:, 2], rtol=1e-6)
    np.testing.assert_array_equal(d["T_s"].astype(np.float32), X[:, 0])  # float32 round trip
    assert list(d["representative"]) == [0.0, 1.0]


def test_select_orders_dedupes_and_picks_the_knee():
    rng = np.random.default_rng(1)
    f1 = np.linspace(0, 1, 30)
    F = np.stack([f1, (1 - f1) ** 3, 1 - f1 + 0.1 * rng.random(30)], axis=1)
    X = rng.random((30, 6))
    X[5], F[5] = X[4], F[4]  # a duplicate
    v = np.zeros(30)
    sel = pareto.select(X, F, v, rank=np.zeros(30, int))
    assert len(sel.X) == 29 and np.all(np.diff(sel.F[:, 2]) >= 0)
    assert sel.rep is not None and np.array_equal(sel.rep_F, sel.F[sel.rep])
    none = pareto.select(X, F, np.arange(1, 31.0))
    assert none.rep is None and len(none.X) == 0 and none.rep_violation == 1.0


def test_knee_point_of_a_convex_front():
    # f2 = (1 - f1)^4 bulges towards the ideal near f1 = 0.2 ... 0.4; the extremes are not knees.
    f1 = np.linspace(0.0, 1.0, 41)
    F = np.stack([f1, (1.0 - f1) ** 4], axis=1)
    k = pareto.knee_point(F)
    assert k.method == pareto.KNEE_HYPERPLANE
    d = (1.0 - F.sum(axis=1)) / np.sqrt(2.0)  # hyperplane f1 + f2 = 1 in normalised units
    assert k.index == int(np.argmax(d)) and 0 < k.index < 40
    # Scaling an objective does not move the knee (normalised space).
    assert pareto.knee_point(F * np.array([1000.0, 0.01])).index == k.index


def test_knee_point_fallbacks():
    assert pareto.knee_point(np.array([[1.0, 2.0, 3.0]])).index == 0
    k = pareto.knee_point(np.array([[0.0, 1.0], [1.0, 0.0]]))
    assert k.method == pareto.KNEE_IDEAL


def test_nondominated_mask_matches_brute_force():
    rng = np.random.default_rng(0)
    F = rng.random((60, 3))
    v = np.where(rng.random(60) < 0.2, 1.0, 0.0)
    mask = pareto.nondominated_mask(F, v)
    for i in range(60):
        dominated = any(v[j] <= 0 and pareto.dominates(F[j], F[i]) for j in range(60) if j != i)
        assert mask[i] == (v[i] <= 0 and not dominated)


@pytest.mark.slow
def test_processes_checking_one_folder_at_once_do_not_collide(tmp_path):
    """The processes of a --distributed run check the results folder at the same moment: one's
    write test must not remove the other's file (it did, and a run failed to start)."""
    start = time.time() + 8.0  # both processes import first, then loop over the same second
    code = (
        "import sys, time\n"
        "from naogait_jax.app import io\n"
        "start = float(sys.argv[2])\n"
        "time.sleep(max(start - time.time(), 0.0))\n"
        "while time.time() < start + 1.5:\n"
        "    io.check_writable(sys.argv[1])\n"
    )
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", code, str(tmp_path / "run"), str(start)],
            stderr=subprocess.PIPE,
            text=True,
            cwd=ROOT,
        )
        for _ in range(2)
    ]
    errs = [p.communicate(timeout=120)[1] for p in procs]
    assert all(p.returncode == 0 for p in procs), "\n".join(errs)
    assert list((tmp_path / "run").iterdir()) == []


def test_atomic_write_and_checkpoint_round_trip(tmp_path):
    arrays = {"a": np.arange(5, dtype=np.float32), "b": np.eye(2, dtype=np.int32)}
    io.save_checkpoint(tmp_path / "c.npz", arrays, {"generation": 7, "x": [1.5, None]})
    back, meta = io.load_checkpoint(tmp_path / "c.npz")
    assert meta == {"generation": 7, "x": [1.5, None]}
    for k, v in arrays.items():
        assert back[k].dtype == v.dtype and np.array_equal(back[k], v)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.npz"]  # no temporary file left
    umask = os.umask(0)
    os.umask(umask)
    assert (tmp_path / "c.npz").stat().st_mode & 0o777 == 0o666 & ~umask  # as open() makes it


def test_format_value_is_shortest_round_trip():
    assert io.format_value(np.float32(0.7)) == "0.7"
    assert float(io.format_value(np.float32(1 / 3))) == np.float32(1 / 3)
    assert io.format_value(np.float64(np.inf)) == "inf"
    assert io.format_value(np.int32(4)) == "4"


# ----------------------------------------------------------------------------- one run a folder


def _copy_run(src: Path, dst: Path) -> Path:
    import shutil

    shutil.copytree(src, dst, ignore=shutil.ignore_patterns(io.LOCK_NAME))
    return dst


@pytest.mark.slow
def test_a_folder_in_use_is_refused_and_a_dead_holder_never_blocks(tmp_path, capsys):
    out = tmp_path / "busy"
    out.mkdir()
    holder = subprocess.Popen(
        [sys.executable, "-c", "import fcntl, sys, time; f = open(sys.argv[1], 'a+'); "
         "fcntl.flock(f, fcntl.LOCK_EX); f.write('pid 4242 on testhost'); f.flush(); "
         "print('locked', flush=True); time.sleep(120)", str(out / io.LOCK_NAME)],
        stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert holder.stdout.readline().strip() == "locked"
        assert cli.main(["--out", str(out), "--gens", "1"]) == 2
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1 and "in use by another run" in err, err
        assert "pid 4242 on testhost" in err
        assert not (out / io.CONFIG_FILE).exists()  # nothing written
    finally:
        holder.kill()  # as kill -9 would: the kernel drops its lock
        holder.wait()
    args = cli.build_parser(list_baselines=False).parse_args(["--out", str(out)])
    assert cli._lock_out(args) == out  # the stale lock file does not block
    assert str(os.getpid()) in (out / io.LOCK_NAME).read_text()


@pytest.mark.slow
def test_a_refused_resume_rewrites_nothing(tmp_path, full_run, capsys):
    out = _copy_run(full_run, tmp_path / "done")
    results = lambda: {
        p.name: p.read_bytes() for p in out.iterdir() if p.is_file() and p.name != io.LOCK_NAME
    }
    before = results()
    assert cli.main(["--resume", "--out", str(out), "--gens", "2"]) == 2  # it ran 4
    assert "past --gens" in capsys.readouterr().err
    assert results() == before


def _drop_key(path: Path, key: str) -> None:
    arrays, meta = io.load_checkpoint(path)
    del arrays[key]
    io.save_checkpoint(path, arrays, meta)


@pytest.mark.parametrize(
    "damage, words",
    [
        (lambda p: p.write_bytes(p.read_bytes()[: p.stat().st_size // 2]), "damaged or truncated"),
        (lambda p: p.write_bytes(b""), "empty file"),
        (lambda p: p.write_bytes(np.random.default_rng(0).bytes(5000)), "not an NPZ file"),
        (lambda p: _drop_key(p, "state_X"), "incomplete (no state_X)"),
        (lambda p: p.unlink(), "is missing"),
    ],
)
@pytest.mark.slow
def test_a_damaged_checkpoint_gets_one_line(damage, words, tmp_path, full_run, capsys):
    out = _copy_run(full_run, tmp_path / "run")
    damage(out / io.CHECKPOINT_FILE)
    (out / io.CHECKPOINT_PREV_FILE).unlink(missing_ok=True)  # (a rewrite makes one)
    assert cli.main(["--resume", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and words in err and "checkpoint.npz" in err, err
    assert "Traceback" not in err


@pytest.mark.slow
def test_a_damaged_checkpoint_resumes_from_the_previous_one(tmp_path, full_run):
    out = _copy_run(full_run, tmp_path / "run")
    _, prev = io.load_checkpoint(out / io.CHECKPOINT_PREV_FILE)
    assert prev["generation"] == 2  # checkpoints every 2 of 4 generations: the one before
    (out / io.CHECKPOINT_FILE).write_bytes(b"")
    r = run_cli(["--resume", "--out", out, "--quiet"])
    assert r.returncode == 0, r.stderr[-3000:]
    assert "resuming from the previous checkpoint" in r.stderr and "generation 2" in r.stderr
    assert (out / io.PARETO_FILE).read_bytes() == (full_run / io.PARETO_FILE).read_bytes()


# ----------------------------------------------------------------------------- output


@pytest.mark.slow
def test_history_has_min_violation_every_generation(full_run):
    header, rows = read_rows(full_run / io.HISTORY_FILE)
    col = header.index("min_violation")
    assert rows and all(np.isfinite(float(r[col])) for r in rows), [r[col] for r in rows]


@pytest.mark.slow
def test_summary_is_short_and_lists_only_what_was_written(tmp_path, full_run, capsys):
    out = _copy_run(full_run, tmp_path / "again")
    assert cli.main(["--resume", "--out", str(out), "--no-plots"]) == 0
    text = capsys.readouterr().out
    before_table = text.split("Pareto set:")[0]
    assert "{" not in before_table and len(before_table.strip().splitlines()) <= 2, before_table
    assert "every setting in" in before_table
    assert "plots/*.png" not in text and "best_gait_commands.csv" in text


def test_more_cpu_devices_than_cores_warns(monkeypatch):
    import jax

    class FakeCPU:
        platform = "cpu"

    monkeypatch.setattr(jax, "devices", lambda *a: [FakeCPU()] * 4)
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 1}, raising=False)
    devices, note = cli.choose_devices(4, 12)
    assert len(devices) == 4 and "more devices than cores" in note and "--devices 2" in note
    assert cli.choose_devices(2, 12)[1] is None


@pytest.mark.slow
def test_two_ctrl_c_leave_no_traceback(tmp_path, small_config):
    out = tmp_path / "twice"
    args = ["--pop", "12", "--gens", "1000000", "--checkpoint-every", "2", "--chunk", "2"]
    proc = subprocess.Popen(
        [sys.executable, str(SCRIPT), *args, "--config", str(small_config), "--out", str(out),
         "--quiet", "--no-plots"],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        deadline = time.time() + 600
        while time.time() < deadline and proc.poll() is None:
            if (out / io.CHECKPOINT_FILE).exists():
                break
            time.sleep(0.1)
        proc.send_signal(signal.SIGINT)
        time.sleep(0.3)
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=600)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err[-3000:]
    assert "Traceback" not in err and "Exception ignored" not in err, err[-3000:]


@pytest.mark.slow
@pytest.mark.parametrize("algo", [*cli.GA_ALGORITHMS, *settings.es_algorithms()])
def test_every_algo_runs_end_to_end(algo, tmp_path, small_config, capsys):
    """Each --algo choice (NSGA-II, its two refinement variants, every evosax baseline) runs the
    tiny budget to a complete results folder."""
    out = tmp_path / algo
    args = [*BUDGET, "--config", small_config, "--algo", algo, "--out", out, "--quiet"]
    code = cli.main([*map(str, args), "--no-plots"])
    assert code == 0, capsys.readouterr().err[-3000:]
    info = json.loads((out / io.RUN_INFO_FILE).read_text())
    assert info["status"] == "complete" and info["generation"] == 4
    header, rows = read_rows(out / io.PARETO_FILE)
    assert header[:6] == ["T_s", "H_m", "Z1_m", "Z2_m", "Y_m", "Y1_m"]
    assert len(rows) >= 1 or algo not in cli.GA_ALGORITHMS  # a baseline's one best may not be
    _, hist = read_rows(out / io.HISTORY_FILE)
    assert [int(r[0]) for r in hist][-1] == 4
    for name in (io.BEST_GAIT_FILE, io.TRAJECTORY_FILE, io.NAOQI_FILE, io.HISTORY_FILE):
        assert (out / name).stat().st_size > 0, name


def test_a_second_interrupt_in_a_gc_callback_is_delivered_after_it():
    """A second Ctrl-C that lands in JAX's garbage-collector callback (where an exception is
    swallowed, printing "Exception ignored") is delivered again just after it returns."""
    from naogait_jax.app import record

    where = []

    def _xla_gc_callback():  # named as JAX's: the handler cannot raise in it
        os.kill(os.getpid(), signal.SIGINT)
        for _ in range(100_000):  # the handler runs between these bytecodes
            pass
        return "returned"

    with pytest.raises(KeyboardInterrupt):
        with record.interrupts_deferred(second_interrupts=True):
            os.kill(os.getpid(), signal.SIGINT)  # the first: held until the block ends
            try:
                where.append(_xla_gc_callback())
            except KeyboardInterrupt:
                where.append("raised inside")
            time.sleep(2)  # the second, delivered again: raised here
            where.append("not raised")
    assert where == ["returned"]


@pytest.mark.slow
def test_robust_run_writes_its_robustness_and_refuses_the_gradient_algos(
    tmp_path, small_config, capsys
):
    """--robust K: a complete run whose pareto.csv has a robustness column, every Pareto gait
    meeting robust.min_robustness; the refinement variants and a changed K on --resume exit 2."""
    out = tmp_path / "robust"
    args = [*BUDGET, "--config", small_config, "--robust", "2", "--out", out, "--no-plots",
            "--seed", SEED]  # fmt: skip
    code = cli.main([*map(str, args), "--quiet"])
    assert code == 0, capsys.readouterr().err[-3000:]
    saved = json.loads((out / io.CONFIG_FILE).read_text())
    assert saved["robust"]["n_rollouts"] == 2
    header, rows = read_rows(out / io.PARETO_FILE)
    assert header[-1] == "robustness"
    assert rows, "the robust run kept no Pareto gait"
    assert all(float(r[-1]) >= saved["robust"]["min_robustness"] for r in rows)
    for extra in (["--algo", "hybrid"], ["--algo", "nsga2+refine"]):
        r = run_cli([*BUDGET, "--robust", "2", *extra, "--out", tmp_path / "x"])
        assert r.returncode == 2 and "--robust works with --algo nsga2" in r.stderr
        assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1
    r = run_cli(["--resume", "--out", out, "--robust", "3", "--gens", "6"])
    assert r.returncode == 2 and "robust" in r.stderr, r.stderr


@pytest.mark.slow
def test_robust_select_scores_the_front_and_says_what_the_robot_must_run(
    tmp_path, small_config, capsys
):
    """--robust-select K: after a plain search every Pareto gait gets its robustness in
    pareto.csv, the representative is one that reaches min_robustness where any does, and the
    commands file gives its robustness with and without the balance loop."""
    out = tmp_path / "select"
    args = [*BUDGET, "--config", small_config, "--robust-select", "4", "--out", out,
            "--seed", SEED]  # fmt: skip
    code = cli.main([*map(str, args), "--quiet"])
    assert code == 0, capsys.readouterr().err[-3000:]
    saved = json.loads((out / io.CONFIG_FILE).read_text())
    assert saved["robust"]["select"] == 4 and saved["robust"]["n_rollouts"] == 0
    header, rows = read_rows(out / io.PARETO_FILE)
    assert header[-1] == "robustness" and rows
    rob = [float(r[-1]) for r in rows]
    rep = [float(r[-1]) for r in rows if r[header.index("representative")] == "1"]
    want = saved["robust"]["min_robustness"]
    assert len(rep) == 1 and (rep[0] >= want or max(rob) < want), (rep, rob)
    loop = json.loads((out / io.COMMANDS_NAOQI_FILE).read_text())["balance"]["robustness"]
    assert loop["feedforward+balance"] == rep[0] and 0 <= loop["feedforward"] <= 1
    assert loop["n_rollouts"] == 4 and loop["key"] == SEED
    assert loop["needs_balance_loop"] == (loop["feedforward"] < want <= rep[0])
    png = out / io.PLOTS_DIR / "robustness.png"  # the front's robustness against its speed
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_config_json_says_what_the_family_defaults_resolved_to():
    """The gait's None fields are written as None (the family's default, whatever it becomes)
    and, in the derived "resolved" section, as the values the run used, with the balance
    controller's gains; reading the file back ignores that section."""
    from naogait_jax.app.settings import RunSettings
    from naogait_jax.gait.params import GaitConfig
    from naogait_jax.sim import servo

    for path, beta, swing, gains in (("seed", 0.2, "seed", servo.BalanceGains()),
                                     ("preview", 0.1, "cruise", servo.PREVIEW_GAINS)):  # fmt: skip
        s = RunSettings(gait=GaitConfig(hip_path=path))
        d = json.loads(json.dumps(io.to_jsonable(s.to_dict())))
        assert d["gait"]["double_support_fraction"] is None and d["gait"]["swing_profile"] is None
        assert d["resolved"]["gait"] == {"double_support_fraction": beta, "swing_profile": swing}
        assert d["resolved"]["balance_gains"] == gains._asdict()
        assert cli.settings_from_dict(d) == s


def test_robust_selection_picks_the_knee_of_the_robust_gaits():
    from naogait_jax.app.report import robust_selection
    from naogait_jax.optim import pareto

    F = np.array([[0.0, 1.0, 1.0], [0.1, 0.1, 0.1], [1.0, 0.0, 0.5], [0.5, 0.6, 0.0]])
    sel = pareto.select(np.arange(12.0).reshape(4, 3), F, np.zeros(4))
    assert sel.F[sel.rep].tolist() == [0.1, 0.1, 0.1]  # the knee of all four
    r = np.where((sel.F == [0.1, 0.1, 0.1]).all(axis=1), 0.5, 1.0)  # ... is not robust
    got = robust_selection(sel, r, 0.9)
    assert r[got.rep] >= 0.9 and got.rep_x.tolist() == sel.X[got.rep].tolist()
    assert "robustness >= 0.9" in got.chosen_by
    assert robust_selection(sel, np.zeros(4), 0.9) == sel  # none robust: unchanged


@pytest.mark.slow
def test_exported_commands_name_their_gains_and_the_balance_loop(full_run):
    """best_gait_commands_naoqi.json carries the servo gains the commands assume and the
    balance controller's gains and laws, for a robot-side loop to apply."""
    from naogait_jax.sim import servo

    rec = json.loads((full_run / io.COMMANDS_NAOQI_FILE).read_text())
    kp, _ = servo.servo_gains()
    assert list(rec["servo"]["kp_Nm_per_rad"].values()) == pytest.approx(kp.tolist())
    assert rec["balance"]["gains"] == servo.BalanceGains()._asdict()
    assert rec["balance"]["rate_Hz"] == 100
    assert {"attitude_feedback", "joint_tracking", "adaptive_feedforward"} <= set(rec["balance"])
