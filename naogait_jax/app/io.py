"""The results folder of a run: atomic file writes, CSV/JSON layouts, NAO exports, checkpoints.

Every file is written atomically: into a temporary file in the same folder, flushed and fsynced,
then moved over the target with ``os.replace``, so a killed run never leaves a half-written file
(a reader sees the old version or the new one).

Layout of a results folder (``naogait-run-ga --out DIR``)::

    config.json                   resolved settings (loadable again with --config)
    run_info.json                 status, command, versions, device, reference point, timings
    checkpoint.npz                last checkpoint (optimiser state + history), for --resume
    history.csv                   one row per generation (0 = initial population)
    pareto.csv                    the feasible non-dominated gaits, SI and the seed's units
    refine_history.csv            gradient refinements (nsga2+refine, hybrid)
    best_gait.json                the representative gait: parameters, objectives, diagnostics
    best_gait_joints.csv          its 12 joint angles [rad] at NAO's 100 Hz control rate
    best_gait_naoqi.json          the same for ALMotion.angleInterpolation
    best_gait_commands*.csv/json  the servo commands that walk it (the load fed forward)
    gaits/                        any other gait, exported by scripts/export_gait.py
    plots/*.png                   figures (naogait_jax.app.plots)

Floats are written in their shortest round-trip form for their dtype, so a CSV is a pure
function of the arrays (two runs with equal results give bitwise-equal files).
"""

from __future__ import annotations

import contextlib
import csv
import functools
import io as _io
import json
import os
import tempfile
import zipfile
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from naogait_jax.gait.params import PARAM_NAMES, PARAM_UNITS
from naogait_jax.gait.robot import CONTROL_RATE_HZ, JOINTS

CONFIG_FILE = "config.json"
RUN_INFO_FILE = "run_info.json"
CHECKPOINT_FILE = "checkpoint.npz"
CHECKPOINT_PREV_FILE = "checkpoint.prev.npz"  # the one before, kept until the next is written
LOCK_NAME = ".naogait.lock"  # held (flock) by the run that owns the folder
HISTORY_FILE = "history.csv"
PARETO_FILE = "pareto.csv"
REFINE_HISTORY_FILE = "refine_history.csv"
BEST_GAIT_FILE = "best_gait.json"
TRAJECTORY_FILE = "best_gait_joints.csv"
NAOQI_FILE = "best_gait_naoqi.json"
COMMANDS_FILE = "best_gait_commands.csv"
COMMANDS_NAOQI_FILE = "best_gait_commands_naoqi.json"


def export_names(prefix: str = "best_gait") -> dict[str, str]:
    """The four trajectory files of one gait, named after ``prefix`` ("best_gait": the
    representative's TRAJECTORY_FILE, NAOQI_FILE, COMMANDS_FILE, COMMANDS_NAOQI_FILE)."""
    return {
        "csv": f"{prefix}_joints.csv",
        "naoqi": f"{prefix}_naoqi.json",
        "commands_csv": f"{prefix}_commands.csv",
        "commands_naoqi": f"{prefix}_commands_naoqi.json",
    }


PLOTS_DIR = "plots"

# Column names carry their units; mm columns are the seed's units (its §3.1 and Table 5).
PARAM_COLUMNS_SI = tuple(f"{n}_{u}" for n, u in zip(PARAM_NAMES, PARAM_UNITS, strict=True))
PARAM_COLUMNS_MM = tuple(f"{n}_mm" for n in PARAM_NAMES[1:])  # T stays in s
OBJECTIVE_COLUMNS = ("S_m", "E_J", "F_v_s_per_m")
OBJECTIVE_COLUMNS_SEED = ("S_mm", "F_v_s_per_mm")
PARETO_COLUMNS = (
    PARAM_COLUMNS_SI
    + PARAM_COLUMNS_MM
    + OBJECTIVE_COLUMNS
    + OBJECTIVE_COLUMNS_SEED
    + ("violation", "representative")
)
HISTORY_COLUMNS = (
    "generation",
    "n_evals",
    "hypervolume",
    "feasible_fraction",
    "best_S_m",
    "best_E_J",
    "best_F_v_s_per_m",
    "elapsed_s",
)
TRAJECTORY_COLUMNS = ("time_s",) + JOINTS


# ----------------------------------------------------------------------------- atomic writes


def _umask() -> int:
    old = os.umask(0)
    os.umask(old)
    return old


_FILE_MODE = 0o666 & ~_umask()  # what open() would give; mkstemp's files are 0600


def atomic_write_bytes(
    path: str | os.PathLike, data: bytes, keep_previous: str | os.PathLike | None = None
) -> Path:
    """Write ``data`` to ``path`` atomically (temp file in the same folder, then os.replace).

    keep_previous: where the file ``path`` held before goes, once the new data is on disk (so
    that at every instant one complete version exists under one of the two names)."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.chmod(tmp, _FILE_MODE)
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        if keep_previous is not None and path.exists():
            os.replace(path, keep_previous)
        os.replace(tmp, path)
    except BaseException:  # also on KeyboardInterrupt: never leave the temp file behind
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    return path


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    return atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path: str | os.PathLike, obj: Any, indent: int | None = 2) -> Path:
    return atomic_write_text(path, json.dumps(to_jsonable(obj), indent=indent) + "\n")


def check_writable(folder: str | os.PathLike) -> Path:
    """Create ``folder`` if needed and prove it writable; raises OSError with a clear message."""
    folder = Path(folder)
    # A name of this process's own: the processes of a --distributed run all check the folder
    # at once, and one's unlink must not remove another's file.
    probe = folder / f".write_test.{os.getpid()}"
    try:
        folder.mkdir(parents=True, exist_ok=True)
        atomic_write_bytes(probe, b"")
        os.unlink(probe)
    except OSError as e:
        raise OSError(
            f"cannot write to the results folder {str(folder)!r}: {e.strerror or e}"
        ) from e
    return folder


# ----------------------------------------------------------------------------- formatting


def format_value(v: Any) -> str:
    """Shortest round-trip text of a number for its own dtype (``0.7`` for float32 0.7)."""
    if isinstance(v, bool | np.bool_):
        return "1" if v else "0"
    if isinstance(v, int | np.integer):
        return str(int(v))
    if isinstance(v, float | np.floating):
        if np.isnan(v):
            return "nan"
        if np.isinf(v):
            return "inf" if v > 0 else "-inf"
        if v == 0:
            return "0"  # also -0.0
        return np.format_float_positional(v, unique=True, trim="-")
    return str(v)


def to_jsonable(obj: Any) -> Any:
    """NumPy/JAX scalars and arrays to plain Python for json (NaN/inf become null)."""
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, Path):
        return str(obj)
    if hasattr(obj, "shape") and hasattr(obj, "dtype"):
        arr = np.asarray(obj)
        return to_jsonable(arr.tolist()) if arr.ndim else to_jsonable(arr.item())
    if isinstance(obj, float):
        return obj if np.isfinite(obj) else None
    if isinstance(obj, np.generic):
        return to_jsonable(obj.item())
    return obj


def csv_text(header: Sequence[str], rows: Iterable[Sequence[Any]]) -> str:
    buf = _io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for row in rows:
        w.writerow([format_value(v) for v in row])
    return buf.getvalue()


def write_csv(path: str | os.PathLike, header: Sequence[str], rows: Iterable[Sequence[Any]]):
    return atomic_write_text(path, csv_text(header, rows))


def read_csv(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """A numeric CSV written here -> {column: (rows,) float64 array}."""
    with open(path, newline="") as f:
        r = csv.reader(f)
        header = next(r)
        rows = [[float(v) for v in row] for row in r]
    data = np.asarray(rows, dtype=np.float64).reshape(len(rows), len(header))
    return {h: data[:, i] for i, h in enumerate(header)}


# ----------------------------------------------------------------------------- results files


def pareto_rows(
    X: np.ndarray, F: np.ndarray, violation: np.ndarray, representative: int | None
) -> list[list[Any]]:
    """Rows of pareto.csv: ``X (n, 6)`` [SI], ``F (n, 3)`` [S m, E J, F_v s/m], ``violation (n,)``;
    the representative's row is flagged 1."""
    X, F, violation = np.asarray(X), np.asarray(F), np.asarray(violation)
    thousand = X.dtype.type(1000)
    rows = []
    for i in range(X.shape[0]):
        x, f = X[i], F[i]
        mm = [x[j] * thousand for j in range(1, 6)]
        seed_units = [f[0] * thousand, f[2] / thousand]
        rows.append([*x, *mm, *f, *seed_units, violation[i], int(i == representative)])
    return rows


def write_pareto_csv(path, X, F, violation, representative: int | None, extra=None) -> Path:
    """pareto.csv: parameters (SI and mm), objectives (SI and the seed's), violation, flag, and
    any ``extra`` columns ({name: (n,) values}, e.g. ``robustness``) after them."""
    extra = extra or {}
    rows = pareto_rows(X, F, violation, representative)
    rows = [[*r, *(float(v[i]) for v in extra.values())] for i, r in enumerate(rows)]
    return write_csv(path, [*PARETO_COLUMNS, *extra], rows)


def write_history_csv(path, history: dict[str, np.ndarray]) -> Path:
    """history.csv from ``history`` with keys generation, n_evals, hypervolume,
    feasible_fraction, best (G, 3), elapsed_s (all (G,) but best), plus any extra (G,) columns."""
    best = np.asarray(history["best"])
    extra = [k for k in history if k not in ("best",) and k not in HISTORY_COLUMNS]
    header = list(HISTORY_COLUMNS) + extra
    G = len(history["generation"])
    rows = []
    for g in range(G):
        row = [
            history["generation"][g],
            history["n_evals"][g],
            history["hypervolume"][g],
            history["feasible_fraction"][g],
            *best[g],
            history["elapsed_s"][g],
        ]
        rows.append(row + [history[k][g] for k in extra])
    return write_csv(path, header, rows)


def write_trajectory_csv(path, times: np.ndarray, q: np.ndarray) -> Path:
    """Joint trajectory CSV: ``times (K,)`` [s] from the walk's start, ``q (K, 12)`` [rad] in
    JOINTS order."""
    return write_csv(path, TRAJECTORY_COLUMNS, ([t, *row] for t, row in zip(times, q, strict=True)))


def naoqi_angle_interpolation(
    times: np.ndarray, q: np.ndarray, rate_hz: float = CONTROL_RATE_HZ
) -> dict[str, Any]:
    """Arguments of NAOqi's ``ALMotion.angleInterpolation(names, angleLists, timeLists,
    isAbsolute)`` for a joint trajectory ``q (K, 12)`` [rad] at ``times (K,)`` [s].

    NAOqi needs strictly positive, increasing key times (its time 0 is the call), so every time
    is shifted by one control period ``1 / rate_hz``: the walk's first sample is reached 10 ms
    after the call. Move the robot to ``initial_angles`` slowly beforehand (for instance
    ``angleInterpolationWithSpeed(names, initial_angles, 0.1)``) or it jumps there.
    """
    times = np.asarray(times, dtype=np.float64)
    q = np.asarray(q, dtype=np.float64)
    shift = 1.0 / rate_hz
    t = [round(float(v) + shift, 6) for v in times]
    return {
        "names": list(JOINTS),
        "angleLists": [[round(float(a), 6) for a in q[:, j]] for j in range(q.shape[1])],
        "timeLists": [list(t) for _ in range(q.shape[1])],
        "isAbsolute": True,
        "time_shift_s": shift,
        "control_rate_hz": rate_hz,
        "units": {"angles": "rad", "times": "s"},
        "initial_angles": [round(float(a), 6) for a in q[0]],
        "note": (
            "motion.angleInterpolation(d['names'], d['angleLists'], d['timeLists'], "
            "d['isAbsolute']). Times are the walk's times shifted by one control period "
            f"({shift:g} s) because NAOqi needs times > 0; move to 'initial_angles' slowly "
            "first. RHipYawPitch is coupled to LHipYawPitch on the robot (the two are equal here)."
        ),
    }


def write_naoqi_json(path, times: np.ndarray, q: np.ndarray) -> Path:
    return atomic_write_json(path, naoqi_angle_interpolation(times, q), indent=None)


# ----------------------------------------------------------------------------- gait exports


def _report_impl(x, times, config):
    """Scores, sample-grid plan and states at ``times (n,)`` of one gait ``x (6,)``.

    One ``plan_at`` over the sample grid and the given times together, so the compiled program
    holds the planner once (``plan_gait`` plus a second ``plan_at`` would compile it twice);
    the GaitPlan is assembled as ``plan_gait`` assembles it.
    """
    import jax
    import jax.numpy as jnp

    from naogait_jax.gait.objectives import score_plan
    from naogait_jax.gait.params import GaitParams
    from naogait_jax.gait.plan import gait_plan_from_states, plan_at
    from naogait_jax.gait.trajectory import sample_times, timeline

    params = GaitParams.from_array(x)
    grid = sample_times(timeline(params, config), config)
    K = grid.shape[0]
    ws = plan_at(params, jnp.concatenate([grid, times.astype(grid.dtype)]), config)
    s = jax.tree.map(lambda a: a[:K], ws)
    plan = gait_plan_from_states(s, config)
    ev = score_plan(params, plan, config)  # evaluate_one's scores, from the same plan
    traj = {"q": ws.q[K:], "qd": ws.qd[K:], "qdd": ws.qdd[K:], "tau": ws.tau[K:], "hip": ws.hip[K:]}
    return ev, plan, {**traj, "ankles": ws.ankles[K:]}


# The report program runs twice a results folder, but compiles as long as the optimiser's whole
# evaluation: compiled without XLA's backend optimisations it compiles in half the time (8.4 ->
# 4.3 s on 2 cores) and still runs in ~10 ms. On the CPU, without XLA's MLIR fusion emitters
# too (the older loop emitter): 3.2 s instead of 5.2 s (3.5 instead of 8.0 s of CPU time, which
# the generations it compiles beside have to share), and it runs in 14 ms instead of 17. Its
# scores match the optimised program's to float rounding (test_report_matches_evaluate).
REPORT_COMPILER_OPTIONS = {
    "xla_backend_optimization_level": 0,
    "xla_llvm_disable_expensive_passes": True,
}
REPORT_CPU_COMPILER_OPTIONS = {"xla_cpu_use_fusion_emitters": False}


@functools.lru_cache(maxsize=1)
def _report_jit():
    from naogait_jax import xla_options

    return xla_options.jit(
        _report_impl,
        static_argnames=("config",),
        compiler_options=REPORT_COMPILER_OPTIONS,
        cpu_compiler_options=REPORT_CPU_COMPILER_OPTIONS,
    )


def rate_grid_length(T: float, config, rate_hz: float = CONTROL_RATE_HZ) -> int:
    """Samples of a walk of step period ``T`` [s] on a ``rate_hz`` grid, both ends included
    (``trajectory.rate_grid_length``, imported here on first use: this module loads no JAX)."""
    from naogait_jax.gait import trajectory

    return trajectory.rate_grid_length(T, config, rate_hz)


def gait_report(x: np.ndarray, config) -> dict[str, Any]:
    """Everything the results folder shows of one gait ``x (6,)`` [SI], as host arrays.

    Returns objectives (3,) [S m, E J, F_v s/m], violation, diagnostics (dict of floats, see
    ``Evaluation``), plan (GaitPlan as a dict, its sample grid) and traj: t (K,) [s] at NAO's
    100 Hz control rate (``plan.sample_rate_times``), q (K, 12) [rad], qd (K, 12) [rad/s],
    tau (K, 12) [N m], hip (K, 3), ankles (K, 2, 3) [m] from ``plan.plan_at``.

    One compiled program per GaitConfig: the 100 Hz grid is padded to the longest walk the
    bounds allow (and cut after), so every gait shares it and the persistent compilation cache
    serves later runs.
    """
    import jax
    import jax.numpy as jnp

    from naogait_jax.gait.params import GaitParams, param_bounds
    from naogait_jax.gait.plan import sample_rate_times

    dt = jnp.result_type(float)
    x = np.asarray(x)
    times = sample_rate_times(GaitParams(*map(float, x)), CONTROL_RATE_HZ, config)
    n_max = max(
        rate_grid_length(max(float(param_bounds(config)[1].T), float(x[0])), config), len(times)
    )
    padded = np.concatenate([times, np.full(n_max - len(times), times[-1])])
    ev, plan, traj = _report_jit()(jnp.asarray(x, dt), jnp.asarray(padded, dt), config)
    ev, plan, traj = jax.device_get((ev, plan, traj))
    traj = {key: np.asarray(v)[: len(times)] for key, v in traj.items()}
    traj["t"] = times
    return {
        "objectives": np.asarray(ev.objectives),
        "violation": float(ev.violation),
        "diagnostics": {key: float(v) for key, v in ev.diagnostics.items()},
        "plan": {k: np.asarray(v) for k, v in plan._asdict().items()},
        "traj": traj,
    }


def params_dicts(x: np.ndarray) -> tuple[dict[str, float], dict[str, float]]:
    """``x (6,)`` [SI] -> ({T, H, ...} in s and m, {T_s, H_mm, ...} in the seed's s and mm)."""
    si = {n: float(v) for n, v in zip(PARAM_NAMES, x, strict=True)}
    mm = {("T_s" if n == "T" else f"{n}_mm"): (v if n == "T" else v * 1e3) for n, v in si.items()}
    return si, mm


def seed_units(F: np.ndarray, diagnostics: dict[str, float]) -> dict[str, float]:
    """Objectives ``F (3,)`` [S m, E J, F_v s/m] beside the seed's units (S mm, E_torque N mm,
    F_v s/mm); the seed's E is an averaged torque, our ``E_torque`` diagnostic."""
    return {
        "S_mm": float(F[0]) * 1e3,
        "E_J": float(F[1]),
        "E_torque_Nmm": diagnostics.get("E_torque", float("nan")) * 1e3,
        "F_v_s_per_m": float(F[2]),
        "F_v_s_per_mm": float(F[2]) * 1e-3,
    }


def best_gait_record(sel, rep: dict[str, Any], seed: dict[str, Any], seed_x) -> dict[str, Any]:
    """Contents of best_gait.json from a ``pareto.Selection`` and the ``gait_report`` of the
    representative (``rep``) and of the seed's Table 5 parameters ``seed_x`` (``seed``)."""
    from naogait_jax.gait.params import SEED_TABLE5_OBJECTIVES

    si, mm = params_dicts(sel.rep_x)
    seed_si, seed_mm = params_dicts(np.asarray(seed_x, np.float64))
    named = lambda F: dict(zip(OBJECTIVE_COLUMNS, (float(v) for v in F), strict=True))
    return {
        "chosen_by": sel.chosen_by,
        "pareto_row": sel.rep,
        "n_pareto": int(len(sel.X)),
        "params_SI": si,
        "params_seed_units": mm,
        "objectives": named(sel.rep_F),
        "objectives_seed_units": seed_units(sel.rep_F, rep["diagnostics"]),
        "violation": sel.rep_violation,
        "diagnostics": rep["diagnostics"],
        "diagnostics_units": "S_mean m, E_torque N m, speed_mps m/s; violation terms are "
        "dimensionless (docs/gait_model.md)",
        "seed_table5": {
            "params_SI": seed_si,
            "params_seed_units": seed_mm,
            "published_objectives": SEED_TABLE5_OBJECTIVES,
            "published_F_v_as_T_over_H_s_per_mm": seed_si["T"] / (seed_si["H"] * 1e3),
            "our_model_objectives": named(seed["objectives"]),
            "our_model_seed_units": seed_units(seed["objectives"], seed["diagnostics"]),
            "our_model_violation": seed["violation"],
            "our_model_diagnostics": seed["diagnostics"],
        },
        "trajectory_files": export_names(),
    }


def servo_command_trajectory(report: dict[str, Any], kp=None, damping=None) -> np.ndarray:
    """(K, 12) [rad] the servo commands of a `gait_report`'s 100 Hz trajectory: the planned
    angles with the load fed forward (`servo.commands`) for servo gains kp [N m/rad] and damping
    [N m s/rad] ((12,) each in JOINTS order; None: the model's), clipped to the joint ranges."""
    from naogait_jax.gait import robot
    from naogait_jax.sim import servo

    traj = report["traj"]
    cmd = servo.commands(
        traj["q"], traj["qd"], traj["qdd"], traj["tau"], "feedforward", kp, damping
    )
    return np.clip(cmd, robot.JOINT_LIMITS[:, 0], robot.JOINT_LIMITS[:, 1])


def write_gait_exports(
    out: str | os.PathLike, report: dict[str, Any], kp=None, damping=None, config=None,
    robustness: dict[str, Any] | None = None, prefix: str = "best_gait",
) -> dict[str, str]:  # fmt: skip
    """A gait's joint trajectory (100 Hz) as CSV and NAOqi JSON: the planned angles
    (best_gait_joints.csv, best_gait_naoqi.json) and the servo commands that walk them on servos
    of gains kp, damping (best_gait_commands.csv, best_gait_commands_naoqi.json, which names
    the gains it assumes; see `servo_command_trajectory`) and the balance loop's laws with the
    gains of config's gait family (`servo.family_gains`). robustness: what the commands file
    says about the loop, e.g. {"feedforward": share, "feedforward+balance": share, ...} of the
    gait's randomised rollouts, and whether the gait needs the loop. prefix: the files' names
    (`export_names`; "best_gait" the representative's). Returns those names."""
    from naogait_jax.sim import servo

    out = Path(out)
    names = export_names(prefix)
    traj = report["traj"]
    write_trajectory_csv(out / names["csv"], traj["t"], traj["q"])
    write_naoqi_json(out / names["naoqi"], traj["t"], traj["q"])
    cmd = servo_command_trajectory(report, kp, damping)
    kp0, b0 = servo.servo_gains()
    kp = kp0 if kp is None else np.asarray(kp, float)
    damping = b0 if damping is None else np.asarray(damping, float)
    write_trajectory_csv(out / names["commands_csv"], traj["t"], cmd)
    rec = naoqi_angle_interpolation(traj["t"], cmd)
    rec["servo"] = {
        "controller": "feedforward: q_cmd = q_plan + (tau_plan + rotor_inertia * qdd_plan "
        "+ damping * qd_plan) / kp",
        "rotor_inertia_kg_m2": dict(zip(JOINTS, map(float, servo.rotor_inertia()), strict=True)),
        "kp_Nm_per_rad": dict(zip(JOINTS, map(float, kp), strict=True)),
        "damping_Nms_per_rad": dict(zip(JOINTS, map(float, damping), strict=True)),
        "note": (
            "Commands for position servos of these gains (set them with the run's "
            "export.servo_kp / export.servo_damping); on servos of other gains the load "
            "compensation is off by their ratio. best_gait_naoqi.json holds the planned angles."
        ),
    }
    # What a robot-side loop at 100 Hz adds to these commands (the simulation's
    # "feedforward+balance", docs/simulation.md), so that it can apply the same feedback.
    rec["balance"] = {
        "gains": servo.family_gains(config)._asdict(),
        "rate_Hz": 100,
        "tilt": "torso tilt about world x (roll) and y (pitch) [rad] (IMU), its rate (gyro)",
        "attitude_feedback": "ankle/hip pitch and roll commands += gain * tilt + rate_gain * rate",
        "joint_tracking": "hip, knee, ankle pitch += leg_pitch * (q_plan - q) + "
        "leg_pitch_rate * (qd_plan - qd)",
        "adaptive_feedforward": "u = command - q_plan; s += feedforward_rate * dt * sum(e u) / "
        f"(sum(u^2) + {servo.FF_EPS}), e = q_plan - q, s in {list(servo.FF_SCALE_RANGE)}, from "
        "1; command += (s - 1) u",
        "lean": "l += dt * (lean_pitch * pitch, lean_roll * roll), each within "
        f"+-{servo.LEAN_RANGE} rad, from 0; the ankle pitch and roll of each leg the plan has "
        "on the ground += l",
    }
    if robustness is not None:
        rec["balance"]["robustness"] = robustness
    atomic_write_json(out / names["commands_naoqi"], rec, indent=None)
    return names


# ----------------------------------------------------------------------------- checkpoints


def save_checkpoint(path, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> Path:
    """Write ``arrays`` and ``meta`` (JSON-able) to an NPZ atomically (no pickles)."""
    buf = _io.BytesIO()
    payload = {k: np.asarray(v) for k, v in arrays.items()}
    payload["__meta__"] = np.asarray(json.dumps(to_jsonable(meta)))
    np.savez(buf, **payload)
    path = Path(path)
    return atomic_write_bytes(path, buf.getvalue(), path.with_name(CHECKPOINT_PREV_FILE))


class CheckpointError(ValueError):
    """A checkpoint file that is damaged, truncated or not a checkpoint."""


def load_checkpoint(path) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Inverse of :func:`save_checkpoint`: ``(arrays, meta)``. Raises CheckpointError (with the
    reason) for a file that is not a whole checkpoint."""
    try:
        with np.load(path, allow_pickle=False) as z:
            if not hasattr(z, "files") or "__meta__" not in z.files:
                raise CheckpointError("not a checkpoint (no metadata)")
            arrays = {k: z[k] for k in z.files if k != "__meta__"}
            meta = json.loads(str(z["__meta__"]))
    except CheckpointError:
        raise
    except ValueError as e:
        if "pickle" in str(e):  # what NumPy says of bytes that are no .npy/.npz
            raise CheckpointError("not an NPZ file") from None
        raise CheckpointError(f"unreadable ({e})") from None
    except (OSError, EOFError, KeyError, zipfile.BadZipFile, json.JSONDecodeError) as e:
        reason = "empty file" if isinstance(e, EOFError) else f"{type(e).__name__}: {e}"
        raise CheckpointError(f"damaged or truncated ({reason})") from None
    if not isinstance(meta, dict):
        raise CheckpointError("not a checkpoint (bad metadata)")
    return arrays, meta
