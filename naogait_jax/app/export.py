"""Any gait of a results folder for the robot: pick one, write its trajectories and commands.

`python scripts/export_gait.py RUN_DIR` with one of

    --row N          Pareto row N (pareto.csv's order)
    --speed V        the walking gait whose planned speed is nearest V [m/s]
    --fastest        the fastest walking gait
    --most-robust    the most robust walking gait (the fastest of equals)
    --table          gait_table.csv: one gait per 0.025 m/s band of the front's speeds

A gait *walks* by the simulator's verdict (`sim.simulate`, 10 steady steps, --controller):
read from the folder's verify.csv where `verify.py` wrote it for the same gaits and
controller, else simulated here (the candidates in order, a few at a time, until one walks).
Robustness is pareto.csv's column (`run_ga.py --robust K` or `--robust-select K`); without it
--most-robust measures it (`ng.robustness`, --rollouts randomised robots, key = the run's
seed) and --table picks by stability (least ZMP error S).

Each exported gait gets a folder RUN_DIR/gaits/row_N/ with the representative's files under
the prefix "gait" (gait_joints.csv, gait_naoqi.json: the planned angles; gait_commands.csv,
gait_commands_naoqi.json: the servo commands, their gains and the balance loop's laws) and
gait.json (parameters, objectives, verdict, robustness, why it was picked). Exit status 2 with
a one-line message on bad arguments, an unusable folder or, for a selector, no gait that
walks (--table leaves a band without one empty).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from naogait_jax.app import io, verify
from naogait_jax.app.settings import RunSettings, UsageError, settings_from_dict
from naogait_jax.gait.params import PARAM_NAMES, PARAM_UNITS

GAITS_DIR = "gaits"
GAIT_TABLE_FILE = "gait_table.csv"
GAIT_FILE = "gait.json"
BAND = 0.025  # [m/s] the gait table's speed bands
SIM_CHUNK = 8  # gaits simulated at a time while looking for one that walks
STEADY_STEPS = 10  # of the walks verdict (verify.py's)


@dataclasses.dataclass
class Front:
    """A results folder's Pareto gaits: X (n, 6) [SI], F (n, 3) [S m, E J, F_v s/m],
    robustness (n,) or None, and the run's settings (its gait config and export gains)."""

    run_dir: Path
    X: np.ndarray
    F: np.ndarray
    robustness: np.ndarray | None
    settings: RunSettings

    @property
    def speed(self) -> np.ndarray:
        """(n,) planned speeds H / T [m/s]."""
        return self.X[:, 1] / self.X[:, 0]


def read_front(run_dir: str | Path) -> Front:
    """The Pareto gaits, robustness column and settings of a results folder (ResultsError if
    pareto.csv is missing, empty or unreadable, or config.json unusable)."""
    run_dir = Path(run_dir)
    path = run_dir / io.PARETO_FILE
    if not path.is_file():
        raise verify.ResultsError(f"{path} not found: not a results folder of run_ga.py")
    gaits = verify.read_pareto(path)
    if not gaits or any(g.objectives is None for g in gaits):
        raise verify.ResultsError(f"{path}: no gaits with objectives")
    with open(path, newline="") as f:
        cells = [(r.get("robustness") or "").strip() for r in csv.DictReader(f)]
    rob = None
    if cells and all(cells):  # a whole robustness column (run_ga.py --robust or --robust-select)
        try:
            rob = np.array([float(c) for c in cells])
        except ValueError as e:
            raise verify.ResultsError(f"{path}: robustness column unreadable ({e})") from None
    cfg_path = run_dir / io.CONFIG_FILE
    try:
        raw = json.loads(cfg_path.read_text()) if cfg_path.is_file() else {}
        settings = settings_from_dict(raw, where=str(cfg_path))
    except (OSError, json.JSONDecodeError, UsageError) as e:
        raise verify.ResultsError(f"cannot read {cfg_path}: {e}") from None
    X = np.stack([g.x for g in gaits])
    return Front(run_dir, X, np.stack([g.objectives for g in gaits]), rob, settings)


def _recorded_verdicts(front: Front, controller: str) -> np.ndarray | None:
    """(n,) walks from the folder's verify.csv (NaN for rows it lacks), or None when verify.py
    did not write it for these gaits with the simulation `Verdicts` runs: this controller, 10
    steady steps, native MuJoCo, the zero-order hold and the model file's solver."""
    csv_path, json_path = front.run_dir / verify.VERIFY_CSV, front.run_dir / verify.VERIFY_JSON
    try:
        s = json.loads(json_path.read_text())["settings"]
        with open(csv_path, newline="") as f:
            rows = [r for r in csv.DictReader(f) if (r.get("source") or "").startswith("pareto")]
    except (OSError, json.JSONDecodeError, KeyError, TypeError):
        return None
    if not isinstance(s, dict):
        return None
    same = {"controller": controller, "steady_steps": STEADY_STEPS, "backend": "native",
            "interpolation": "hold"}  # fmt: skip
    solver = ("timestep", "iterations", "ls_iterations", "tolerance")
    if any(s.get(k) != v for k, v in same.items()) or any(s.get(k) is not None for k in solver):
        return None
    walks = np.full(len(front.X), np.nan)
    for r in rows:
        try:
            i = int(r["pareto_row"])
            x = np.array(
                [float(r[f"{n}_{u}"]) for n, u in zip(PARAM_NAMES, PARAM_UNITS, strict=True)]
            )
            walked = float(r["walks"])
        except (KeyError, TypeError, ValueError):
            return None
        if not (0 <= i < len(front.X) and np.allclose(x, front.X[i], rtol=1e-6, atol=1e-9)):
            return None  # written for another front
        walks[i] = walked
    return walks


class Verdicts:
    """The walks verdict of a front's gaits, from verify.csv or simulated on demand."""

    def __init__(
        self, front: Front, controller: str = "feedforward", backend: str = "native",
        walks: np.ndarray | None = None,
    ):  # fmt: skip
        """walks: (n,) known verdicts (1, 0 or NaN for unknown); default: the folder's
        verify.csv where it matches, else all unknown."""
        self.front, self.controller, self.backend = front, controller, backend
        if walks is None:
            walks = _recorded_verdicts(front, controller)
            self.source = "simulated" if walks is None else "verify.csv"
        else:
            self.source = "given"
        self.walks = np.full(len(front.X), np.nan) if walks is None else np.asarray(walks, float)
        self.metrics: dict[int, dict[str, float]] = {}

    def simulate(self, rows) -> None:
        """Simulate the given rows (those not yet known), recording verdicts and metrics."""
        from naogait_jax.gait.params import GaitParams
        from naogait_jax.sim import rollout as sim

        rows = [int(i) for i in rows if int(i) not in self.metrics]
        if not rows:
            return
        print(f"[export] simulating {len(rows)} gait(s) ({self.controller}) ...", flush=True)
        m = sim.simulate(
            GaitParams(*self.front.X[rows].T), self.front.settings.gait,
            steady_steps=STEADY_STEPS, controller=self.controller, backend=self.backend,
        )  # fmt: skip
        for k, i in enumerate(rows):
            self.metrics[i] = {f: float(np.asarray(getattr(m, f))[k]) for f in m._fields}
            self.walks[i] = self.metrics[i]["walks"]

    def first_walking(self, order) -> int | None:
        """The first row of `order` that walks (simulating SIM_CHUNK unknown ones at a time)."""
        order = [int(i) for i in order]
        for start in range(0, len(order), SIM_CHUNK):
            chunk = order[start : start + SIM_CHUNK]
            self.simulate([i for i in chunk if np.isnan(self.walks[i])])
            for i in chunk:
                if self.walks[i] == 1.0:
                    return i
        return None

    def all(self) -> np.ndarray:
        """(n,) bool: every gait's verdict (simulating the unknown ones)."""
        self.simulate(np.flatnonzero(np.isnan(self.walks)))
        return self.walks == 1.0


def measure_robustness(front: Front, n_rollouts: int) -> np.ndarray:
    """(n,) the front's robustness at n_rollouts randomised robots (key: the run's seed)."""
    from naogait_jax.gait.params import GaitParams
    from naogait_jax.sim.robustness import robustness

    s = front.settings
    print(f"[export] robustness of {len(front.X)} gaits on {n_rollouts} robots ...", flush=True)
    return np.asarray(robustness(GaitParams(*front.X.T), n_rollouts, s.seed, config=s.gait))


def pick(front: Front, verdicts: Verdicts, how: str, value: float | None = None) -> tuple[int, str]:
    """(Pareto row, why) of the gait `how` names: "row" (value = the row), "speed" (the walking
    gait nearest value m/s), "fastest" or "most-robust" (needs front.robustness). ResultsError
    when no gait qualifies."""
    n, v = len(front.X), front.speed
    if how == "row":
        i = int(value)
        if not 0 <= i < n:
            raise verify.ResultsError(f"--row {i}: the front has rows 0 to {n - 1}")
        return i, f"Pareto row {i}"
    if how == "speed":
        order, why = np.argsort(np.abs(v - value), kind="stable"), f"walks, nearest {value:g} m/s"
    elif how == "fastest":
        order, why = np.argsort(-v, kind="stable"), "the fastest that walks"
    elif how == "most-robust":
        order = np.lexsort((-v, -front.robustness))
        why = "the most robust that walks (the fastest of equals)"
    else:
        raise ValueError(f"unknown selector {how!r}")
    i = verdicts.first_walking(order)
    if i is None:
        raise verify.ResultsError(f"no gait of the front walks ({verdicts.controller})")
    return i, why


def gait_table(front: Front, walks: np.ndarray, band: float = BAND) -> list[dict[str, Any]]:
    """One row per speed band [lo, lo + band) across the front's planned speeds: the walking
    gait a walk engine would play there (the most robust where robustness is known, then the
    least ZMP error S), or row None where no gait of the band walks, with its planned speed
    and robustness (None where unknown). walks (n,) bool."""
    # Each gait's band index, computed once (a speed a hair under a band edge, 0.15 - 1e-11,
    # counts as on it), so that every gait lies in exactly one band.
    k_of = np.floor(front.speed / band + 1e-9).astype(int)
    k0 = int(k_of.min())
    rob = front.robustness
    out = []
    for k in range(k0, int(k_of.max()) + 1):
        lo, hi = k * band, (k + 1) * band
        inside = np.flatnonzero((k_of == k) & walks)
        row = None
        if len(inside):
            keys = (front.F[inside, 0],) if rob is None else (front.F[inside, 0], -rob[inside])
            row = int(inside[np.lexsort(keys)[0]])
        out.append({
            "speed_lo_mps": round(lo, 6), "speed_hi_mps": round(hi, 6), "pareto_row": row,
            "planned_speed_mps": None if row is None else float(front.speed[row]),
            "robustness": None if row is None or rob is None else float(rob[row]),
        })  # fmt: skip
    return out


def write_gait_table(front: Front, verdicts: Verdicts) -> Path:
    """Export the gait of every band of `gait_table` and write RUN_DIR/gaits/gait_table.csv
    (with each band's folder; empty cells where a band has no gait); returns its path."""
    table = gait_table(front, verdicts.all())
    rows = [r["pareto_row"] for r in table if r["pareto_row"] is not None]
    verdicts.simulate(rows)  # their metrics for gait.json, in one batch
    for r in table:
        i, r["folder"] = r["pareto_row"], ""
        if i is not None:
            band = f"{r['speed_lo_mps']:g}-{r['speed_hi_mps']:g} m/s"
            folder = export_gait(front, i, f"gait table, band {band}", verdicts)
            r["folder"] = str(folder.relative_to(front.run_dir / GAITS_DIR))
            print(_summary(front, i, folder, verdicts))
    path = front.run_dir / GAITS_DIR / GAIT_TABLE_FILE
    cols = list(table[0])
    blank = lambda v: "" if v is None else v
    io.write_csv(path, cols, ([blank(r[c]) for c in cols] for r in table))
    print(f"wrote {path}: {len(rows)} of {len(table)} bands have a gait that walks")
    return path


def export_gait(front: Front, row: int, why: str, verdicts: Verdicts) -> Path:
    """Write RUN_DIR/gaits/row_N/ (the trajectory files and gait.json) for Pareto row `row`;
    returns the folder."""
    s = front.settings
    verdicts.simulate([row])  # its metrics for gait.json, whatever the source of the verdict
    x = front.X[row]
    rep = io.gait_report(x, s.gait)
    folder = front.run_dir / GAITS_DIR / f"row_{row}"
    folder.mkdir(parents=True, exist_ok=True)
    rob = None if front.robustness is None else float(front.robustness[row])
    names = io.write_gait_exports(folder, rep, s.export.servo_kp, s.export.servo_damping,
                                  s.gait, prefix="gait")  # fmt: skip
    si, mm = io.params_dicts(x)
    m = verdicts.metrics[row]
    rec = {
        "chosen_by": why,
        "pareto_row": row,
        "params_SI": si,
        "params_seed_units": mm,
        "planned_speed_mps": float(front.speed[row]),
        "objectives": dict(zip(io.OBJECTIVE_COLUMNS, map(float, front.F[row]), strict=True)),
        "violation": rep["violation"],
        "verdict": {
            "walks": bool(m["walks"]),
            "controller": verdicts.controller,
            "steady_steps": STEADY_STEPS,
            **{
                k: m[k]
                for k in (
                    "forward_speed",
                    "speed_ratio",
                    "swing_load",
                    "net_slip",
                    "joint_rmse",
                    "peak_torque_ratio",
                    "fell",
                )
            },  # fmt: skip
        },
        "robustness": rob,
        "gait_config": s.gait.to_dict(),
        "files": names,
    }
    io.atomic_write_json(folder / GAIT_FILE, rec)
    return folder


def _verdict_words(m: dict[str, float]) -> str:
    """'walks at 0.130 m/s', 'does not walk (fell)' or 'does not walk (0.120 m/s)'."""
    if m["walks"]:
        return f"walks at {m['forward_speed']:.3f} m/s"
    if m["fell"] or not math.isfinite(m["forward_speed"]):
        return "does not walk (fell)"
    return f"does not walk ({m['forward_speed']:.3f} m/s)"


def _summary(front: Front, row: int, folder: Path, verdicts: Verdicts) -> str:
    x, m = front.X[row], verdicts.metrics[row]
    rob = "" if front.robustness is None else f", robustness {front.robustness[row]:.2f}"
    S, E, F_v = front.F[row]
    return (
        f"row {row}: T {x[0]:.3f} s, H {1e3 * x[1]:.1f} mm, Z1 {1e3 * x[2]:.1f} mm, "
        f"Z2 {1e3 * x[3]:.1f} mm, Y {1e3 * x[4]:.1f} mm, Y1 {1e3 * x[5]:.1f} mm; "
        f"S {S:.4f} m, E {E:.3f} J, F_v {F_v:.3f} s/m; plans {front.speed[row]:.3f} m/s, "
        f"{_verdict_words(m)}{rob} -> {folder}"
    )


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # type: ignore[override]
        self.exit(2, f"export_gait: {message} (see --help)\n")


def main(argv: list[str] | None = None) -> int:
    """`scripts/export_gait.py RUN_DIR (--row N | --speed V | --fastest | --most-robust |
    --table)`: exit 0, or 2 with a one-line message."""
    from naogait_jax.sim import servo

    ap = _Parser(description="Export a gait of a results folder (naogait_jax.app.export).")
    ap.add_argument("run_dir", help="folder written by run_ga.py")
    which = ap.add_mutually_exclusive_group(required=True)
    which.add_argument("--row", type=int, help="Pareto row (pareto.csv's order)")
    which.add_argument("--speed", type=float, help="the walking gait nearest this speed [m/s]")
    which.add_argument("--fastest", action="store_true", help="the fastest walking gait")
    which.add_argument("--most-robust", action="store_true", help="the most robust walking gait")
    which.add_argument("--table", action="store_true",
                       help=f"gait_table.csv: a gait for each {BAND} m/s band")  # fmt: skip
    ap.add_argument("--controller", choices=servo.CONTROLLERS, default="feedforward",
                    help="the controller of the walks verdict (verify.py's default)")  # fmt: skip
    ap.add_argument(
        "--rollouts", type=int, default=32,
        help="robots to measure --most-robust on, without a robustness column",
    )  # fmt: skip
    args = ap.parse_args(argv)
    if args.speed is not None and not (math.isfinite(args.speed) and args.speed > 0):
        ap.error("--speed must be a positive speed in m/s")
    if args.rollouts < 1:
        ap.error("--rollouts must be >= 1")
    try:
        front = read_front(args.run_dir)
        verdicts = Verdicts(front, args.controller)
        if args.most_robust and front.robustness is None:
            front.robustness = measure_robustness(front, args.rollouts)
        if args.table:
            write_gait_table(front, verdicts)
            return 0
        if args.row is not None:
            how, value = "row", args.row
        elif args.speed is not None:
            how, value = "speed", args.speed
        else:
            how, value = ("fastest" if args.fastest else "most-robust"), None
        row, why = pick(front, verdicts, how, value)
        folder = export_gait(front, row, why, verdicts)
        print(_summary(front, row, folder, verdicts))
    except (OSError, verify.ResultsError) as e:
        print(f"export_gait: {e}", file=sys.stderr)
        return 2
    return 0
