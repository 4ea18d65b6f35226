"""Dynamic verification of a results folder: simulate its Pareto set and representative gait.

`verify_results(results_dir)` reads what the CLI (`naogait-run-ga`) wrote there:
``pareto.csv`` (the gaits; header names read defensively), ``best_gait.json`` (the representative
gait's parameters) and ``config.json`` (the walk's `GaitConfig`, section "gait"); it simulates
every gait (plus the seed's Table 5 gait for reference) with `naogait_jax.sim.rollout.simulate` and
writes, into the same folder:

    verify.csv                one row per simulated gait: parameters, planned violation, metrics
    verify.json               settings, versions, summary and the representative's metrics
    plots/verify_joints.png   simulated vs planned joint angles of the representative gait
    plots/verify_cop_zmp.png  its centre of pressure vs planned ZMP, and foot forces
    plots/verify_torso.png    torso height and tilt of the representative, Table 5 and others
    plots/verify_speed.png    simulated vs planned speed of all simulated gaits
    verify_best_gait.mp4      the representative walking (MuJoCo offscreen rendering; an
                              animated GIF if no mp4 encoder is installed; skipped with a
                              message where no OpenGL context can be made)

Rendering on a machine without a display uses EGL (Mesa's software rasteriser on a CPU) unless
``MUJOCO_GL`` names another backend; ``imageio`` with ``imageio-ffmpeg`` (optional: pip install
imageio imageio-ffmpeg) writes the mp4, Pillow the GIF fallback.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import math
import os
import sys
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from naogait_jax.app import sim_plots
from naogait_jax.gait.params import PARAM_NAMES, PARAM_UNITS, SEED_TABLE5, GaitConfig, GaitParams
from naogait_jax.sim import rollout as sim
from naogait_jax.sim import servo

PARETO_FILE = "pareto.csv"
BEST_GAIT_FILE = "best_gait.json"
CONFIG_FILE = "config.json"
VERIFY_CSV = "verify.csv"
VERIFY_JSON = "verify.json"
VIDEO_STEM = "verify_best_gait"
SEED_Z1 = 0.020  # [m] Table 5's 20.14 mm clamped to the seed's own bound
OBJECTIVE_COLUMNS = ("s_m", "e_j", "f_v_s_per_m")  # pareto.csv's objectives, as _norm reads them


class ResultsError(ValueError):
    """A results folder that cannot be verified (missing or unreadable files)."""


@dataclasses.dataclass
class Gait:
    """One gait to verify: label, where it came from, its parameters (6,) [SI], and extras."""

    label: str
    source: str
    x: np.ndarray
    pareto_row: int | None = None
    planned_violation: float = math.nan
    objectives: np.ndarray | None = None  # (3,) planned [S m, E J, F_v s/m], if pareto.csv has them


# --- reading the results folder ------------------------------------------------------------------
def _norm(name: str) -> str:
    return name.strip().lower().replace(" ", "").replace("[", "_").replace("]", "")


def _param_columns(header: list[str]) -> list[tuple[int, float]]:
    """(column index, scale to SI) of each parameter: T_s/T, H_m/H, ... else the *_mm columns."""
    cols = {_norm(h): i for i, h in enumerate(header)}
    out = []
    for n, u in zip(PARAM_NAMES, PARAM_UNITS, strict=True):
        for cand, scale in ((f"{n}_{u}", 1.0), (n, 1.0), (f"{n}_mm", 1e-3)):
            if _norm(cand) in cols:
                out.append((cols[_norm(cand)], scale))
                break
        else:
            raise ResultsError(f"{PARETO_FILE}: no column for parameter {n} (header {header})")
    return out


def read_pareto(path: str | os.PathLike) -> list[Gait]:
    """The gaits of a pareto.csv (empty list for a header-only file)."""
    with open(path, newline="") as f:
        rows = [r for r in csv.reader(f) if r and any(c.strip() for c in r)]
    if not rows:
        return []
    header, body = rows[0], rows[1:]
    pcols = _param_columns(header)
    norm = {_norm(h): i for i, h in enumerate(header)}
    vcol, rcol = norm.get("violation"), norm.get("representative")
    fcols = [norm.get(c) for c in OBJECTIVE_COLUMNS]
    gaits = []
    for k, r in enumerate(body):
        try:
            x = np.array([float(r[i]) * s for i, s in pcols])
        except (ValueError, IndexError) as e:
            raise ResultsError(f"{path}: row {k + 2} unreadable ({e})") from None
        g = Gait(f"pareto_{k}", "pareto", x, pareto_row=k)
        if vcol is not None and vcol < len(r) and r[vcol].strip():
            g.planned_violation = float(r[vcol])
        if all(c is not None and c < len(r) for c in fcols):
            try:
                g.objectives = np.array([float(r[c]) for c in fcols])
            except ValueError:
                g.objectives = None
        if rcol is not None and rcol < len(r) and r[rcol].strip() in ("1", "True", "true"):
            g.source = "pareto (representative)"
        gaits.append(g)
    return gaits


def read_best_gait(path: str | os.PathLike) -> Gait:
    """The representative gait of best_gait.json (its "params_SI", or "params_seed_units")."""
    try:
        with open(path) as f:
            rec = json.load(f)
    except (OSError, json.JSONDecodeError) as e:
        raise ResultsError(f"cannot read {path}: {e}") from None
    si = rec.get("params_SI")
    if isinstance(si, dict) and all(n in si for n in PARAM_NAMES):
        x = np.array([float(si[n]) for n in PARAM_NAMES])
    elif isinstance(rec.get("params_seed_units"), dict):
        mm = rec["params_seed_units"]
        x = np.array([float(mm["T_s"])] + [float(mm[f"{n}_mm"]) * 1e-3 for n in PARAM_NAMES[1:]])
    else:
        raise ResultsError(f"{path}: no params_SI with fields {PARAM_NAMES}")
    g = Gait("best", "best_gait.json", x, pareto_row=rec.get("pareto_row"))
    v = rec.get("violation")
    if isinstance(v, int | float):
        g.planned_violation = float(v)
    return g


def read_gait_config(path: str | os.PathLike) -> GaitConfig | None:
    """The GaitConfig of config.json's "gait" section (None if the file or section is absent)."""
    p = Path(path)
    if not p.is_file():
        return None
    try:
        gait = json.loads(p.read_text()).get("gait")
    except (OSError, json.JSONDecodeError, AttributeError) as e:
        raise ResultsError(f"cannot read {p}: {e}") from None
    if not isinstance(gait, dict):
        return None
    names = {f.name for f in dataclasses.fields(GaitConfig)}
    return GaitConfig(**{k: v for k, v in gait.items() if k in names})


# --- rendering -----------------------------------------------------------------------------------
def _renderer(m, width: int, height: int):
    """An offscreen mujoco.Renderer. Without MUJOCO_GL set, use EGL (headless) rather than
    MuJoCo's GLFW default, which needs a display."""
    import mujoco

    if not os.environ.get("MUJOCO_GL"):
        import mujoco.egl
        from mujoco.rendering.classic import gl_context

        gl_context.GLContext = mujoco.egl.GLContext  # must precede the first context
    return mujoco.Renderer(m, height, width)


def render_walk(
    qpos: np.ndarray,
    t: np.ndarray,
    path: str | os.PathLike,
    *,
    fps: float = 25.0,
    width: int = 640,
    height: int = 360,
    camera: str = "track",
) -> tuple[Path | None, str]:
    """Render a walk to a video: qpos (K, nq) at times t (K,) [s] of `sim.sim_model()`.

    Writes ``path`` with suffix .mp4 (imageio + imageio-ffmpeg) or, without them, .gif (Pillow).
    Shadows and reflections are off (software OpenGL renders them slowly). Returns
    (path written or None, message): rendering problems are reported, never raised.
    """
    import mujoco

    m = sim.sim_model()
    try:
        r = _renderer(m, width, height)
    except Exception as e:  # no OpenGL here: say so, do not fail the verification
        return None, f"video skipped: no offscreen OpenGL context ({type(e).__name__}: {e})"
    d = mujoco.MjData(m)
    frames = []
    try:
        for tf in np.arange(t[0], t[-1] + 1e-9, 1.0 / fps):
            k = min(int(np.searchsorted(t, tf)), len(t) - 1)
            d.qpos[:] = qpos[k]
            mujoco.mj_forward(m, d)  # kinematics and the tracking camera's pose
            r.update_scene(d, camera=camera)
            r.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
            r.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
            frames.append(r.render().copy())
    except Exception as e:
        return None, f"video skipped: rendering failed ({type(e).__name__}: {e})"
    finally:
        r.close()
    base = Path(path).with_suffix("")
    try:
        import imageio.v2 as iio
        import imageio_ffmpeg  # noqa: F401  (the mp4 encoder)

        out = base.with_suffix(".mp4")
        with warnings.catch_warnings():  # the ffmpeg subprocess: harmless fork warning under JAX
            warnings.simplefilter("ignore", RuntimeWarning)
            with iio.get_writer(out, fps=fps, codec="libx264", quality=7, macro_block_size=8) as w:
                for f in frames:
                    w.append_data(f)
        return out, f"video: {out} ({len(frames)} frames, mp4)"
    except ImportError:
        pass
    from PIL import Image

    out = base.with_suffix(".gif")
    step = max(1, round(fps / 12.5))  # GIFs get big: at most 12.5 frames per second
    imgs = [Image.fromarray(f).quantize(colors=128) for f in frames[::step]]
    imgs[0].save(out, save_all=True, append_images=imgs[1:], duration=1000 * step / fps, loop=0)
    return out, f"video: {out} ({len(imgs)} frames, GIF: install imageio-ffmpeg for mp4)"


# --- the verification ----------------------------------------------------------------------------
def _write_csv(path: Path, gaits: list[Gait], metrics: sim.SimMetrics) -> None:
    fields = list(metrics._fields)
    header = ["label", "source", "pareto_row"]
    header += [f"{n}_{u}" for n, u in zip(PARAM_NAMES, PARAM_UNITS, strict=True)]
    header += ["planned_violation", *fields]
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        for i, g in enumerate(gaits):
            vals = [getattr(metrics, k)[i] for k in fields]
            vals = [int(v) if isinstance(v, np.bool_ | bool) else float(v) for v in vals]
            row = [g.label, g.source, "" if g.pareto_row is None else g.pareto_row]
            w.writerow(row + [float(v) for v in g.x] + [g.planned_violation] + vals)


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.generic | np.ndarray):
        return _jsonable(np.asarray(x).tolist())
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def verify_results(
    results_dir: str | os.PathLike,
    *,
    steady_steps: int = sim.DEFAULT_STEADY_STEPS,
    backend: str = "auto",
    include_seed: bool = True,
    max_gaits: int | None = None,
    video: bool = True,
    video_fps: float = 25.0,
    verbose: bool = True,
    **sim_kwargs: Any,
) -> dict[str, Any]:
    """Simulate a results folder's gaits and write verify.csv, verify.json, plots and a video.

    Args:
      results_dir: a folder written by the CLI (pareto.csv and/or best_gait.json needed).
      steady_steps: steady steps of each simulated walk (the folder's GaitConfig otherwise).
      backend: sim backend ("auto", "mjx", "warp", "native").
      include_seed: also simulate the seed's Table 5 gait (Z1 clamped to 0.020 m).
      max_gaits: simulate at most this many Pareto gaits (the first rows).
      video: render the representative gait.
      sim_kwargs: passed to `sim.simulate` (solver settings, kp_scale, interpolation, ...).

    Returns:
      The summary written to verify.json.

    Raises:
      ResultsError: the folder is missing or holds no readable gait.
    """
    out = Path(results_dir)
    if not out.is_dir():
        raise ResultsError(f"results folder not found: {out}")
    say = print if verbose else (lambda *a, **k: None)
    gaits: list[Gait] = []
    if (out / PARETO_FILE).is_file():
        gaits = read_pareto(out / PARETO_FILE)
        if max_gaits is not None:
            gaits = gaits[:max_gaits]
    best = read_best_gait(out / BEST_GAIT_FILE) if (out / BEST_GAIT_FILE).is_file() else None
    if best is None:
        rep = [g for g in gaits if g.source.endswith("(representative)")]
        best = rep[0] if rep else (gaits[0] if gaits else None)
        if best is None:
            raise ResultsError(f"{out}: neither {BEST_GAIT_FILE} nor a gait in {PARETO_FILE}")
        gaits.remove(best)
        best.label = "best"
    all_gaits = [best] + gaits
    if include_seed:
        x5 = np.array([float(v) for v in SEED_TABLE5._replace(Z1=SEED_Z1)])
        all_gaits.append(Gait("seed_table5", "seed Table 5 (Z1 = 20 mm)", x5))
    config = sim.sim_config(read_gait_config(out / CONFIG_FILE), steady_steps)
    X = np.stack([g.x for g in all_gaits])
    say(
        f"verify: simulating {len(all_gaits)} gaits ({backend} backend, "
        f"{steady_steps} steady steps)"
    )
    t0 = time.perf_counter()
    metrics, trace = sim.simulate(
        GaitParams(*X.T), config, backend=backend, return_trace=True, **sim_kwargs
    )
    sim_s = time.perf_counter() - t0
    _write_csv(out / VERIFY_CSV, all_gaits, metrics)

    walk_i = walking_representative(all_gaits, metrics.walks)
    r = 0 if walk_i is None else walk_i  # the gait the plots and the video show
    rep_gait = all_gaits[r]
    plots = out / "plots"
    ft = lambda i: float(metrics.fall_time[i])
    verdict = "walks" if metrics.walks[r] else "does not walk"
    best_title = f"representative gait ({rep_gait.label}, {verdict}):"
    files = [
        sim_plots.plot_joint_tracking(
            trace, r, plots / "verify_joints.png", fall_time=ft(r), title=best_title
        ),
        sim_plots.plot_cop_zmp(
            trace, r, plots / "verify_cop_zmp.png", fall_time=ft(r), title=best_title
        ),
    ]
    shown = list(range(min(len(all_gaits), 6)))
    if include_seed and len(all_gaits) - 1 not in shown:
        shown[-1] = len(all_gaits) - 1
    files.append(
        sim_plots.plot_torso(
            trace, shown, plots / "verify_torso.png", labels=[all_gaits[i].label for i in shown]
        )
    )
    files.append(
        sim_plots.plot_speed(
            metrics.forward_speed,
            metrics.planned_speed,
            metrics.fell,
            plots / "verify_speed.png",
            walks=metrics.walks,
        )
    )
    video_path, video_msg = None, "video not requested"
    if video:
        one = sim.simulate(
            GaitParams(*X[r : r + 1].T),
            config,
            backend="native",
            return_trace=True,
            record_qpos=True,
            **sim_kwargs,
        )[1]
        video_path, video_msg = render_walk(
            one.qpos[0], one.t, out / f"{VIDEO_STEM}.mp4", fps=video_fps
        )
    say(video_msg)
    row = lambda i: {k: getattr(metrics, k)[i] for k in metrics._fields}
    pareto_i = [i for i, g in enumerate(all_gaits) if g.pareto_row is not None and i > 0]
    if not pareto_i:  # no pareto.csv: the representative alone
        pareto_i = [0]
    verdict_summary = walk_summary(metrics, pareto_i)
    summary = {
        "results_dir": str(out),
        "n_gaits": len(all_gaits),
        "n_fell": int(metrics.fell.sum()),
        "n_flagged": int(metrics.flagged.sum()),
        "pareto": verdict_summary,
        "walk_thresholds": {
            "speed_ratio_tol": sim.WALK_SPEED_TOL,
            "swing_load_max": sim.WALK_SWING_LOAD,
            "net_slip_max_m_per_step": sim.WALK_NET_SLIP,
        },
        "sim_seconds": sim_s,
        "settings": {
            "backend": backend if backend != "auto" else sim.default_backend(),
            "steady_steps": steady_steps,
            "gait_config": config.to_dict(),
            **{k: v for k, v in sim_kwargs.items()},
        },
        "best": {"params_SI": dict(zip(PARAM_NAMES, map(float, X[0]), strict=True)), **row(0)},
        "representative": {
            "label": rep_gait.label,
            "pareto_row": rep_gait.pareto_row,
            "changed": r != 0,
            "chosen_by": (
                "no simulated gait walks: the planner's representative"
                if walk_i is None
                else "the planner's representative, which walks"
                if r == 0
                else "the knee point of the Pareto gaits that walk (the planner's does not)"
            ),
            "params_SI": dict(zip(PARAM_NAMES, map(float, X[r]), strict=True)),
            **row(r),
        },
        "seed_table5": row(len(all_gaits) - 1) if include_seed else None,
        "files": [str(p) for p in files] + [str(out / VERIFY_CSV)],
        "video": str(video_path) if video_path else None,
        "video_message": video_msg,
    }
    (out / VERIFY_JSON).write_text(json.dumps(_jsonable(summary), indent=2) + "\n")
    b = metrics
    say(
        f"{verdict_summary['n_walk']} of {verdict_summary['n']} Pareto gaits walk "
        f"({verdict_summary['n_fell']} fell); median speed ratio "
        f"{verdict_summary['median_speed_ratio']:.3f}, swing load "
        f"{100 * verdict_summary['median_swing_load']:.1f}% of the weight, net slip "
        f"{1e3 * verdict_summary['median_net_slip']:.1f} mm a step"
    )
    say(
        f"representative ({rep_gait.label}, {verdict}): speed {b.forward_speed[r]:.3f} m/s "
        f"(planned {b.planned_speed[r]:.3f}, ratio {b.speed_ratio[r]:.3f}), swing load "
        f"{100 * b.swing_load[r]:.1f}%, net slip {1e3 * b.net_slip[r]:.1f} mm a step, joint RMSE "
        f"{math.degrees(b.joint_rmse[r]):.2f} deg, COP RMSE {1e3 * b.cop_rmse[r]:.1f} mm"
    )
    if r != 0:
        say(
            "  the planner's representative does not walk: "
            + summary["representative"]["chosen_by"]
        )
    if include_seed:
        i = len(all_gaits) - 1
        say(
            f"seed Table 5: {'walks' if b.walks[i] else 'does not walk'}"
            + (
                f" (fell at {b.fall_time[i]:.2f} s)"
                if b.fell[i]
                else f" (speed ratio {b.speed_ratio[i]:.2f})"
            )  # fmt: skip
        )
    say(f"wrote {out / VERIFY_CSV} and plots/verify_*.png")
    return summary


def walking_representative(gaits: list[Gait], walks: np.ndarray) -> int | None:
    """Index in `gaits` of the representative among those that walk: gaits[0] (the planner's
    representative) if it walks, else the knee point (`pareto.knee_point`, on the planned
    objectives) of the walking Pareto gaits, else the first walking Pareto gait if the
    objectives are unknown; None if no Pareto gait walks and gaits[0] does not either."""
    from naogait_jax.optim import pareto

    if walks[0]:
        return 0
    cand = [i for i, g in enumerate(gaits) if g.pareto_row is not None and i > 0 and walks[i]]
    if not cand:
        return None
    F = [gaits[i].objectives for i in cand]
    if any(f is None or not np.all(np.isfinite(f)) for f in F):
        return cand[0]
    return cand[pareto.knee_point(np.stack(F)).index]


def walk_summary(metrics: sim.SimMetrics, rows: list[int]) -> dict[str, Any]:
    """The verdict over the gaits `rows`: counts and the medians of the walking metrics."""
    pick = lambda name: np.asarray(getattr(metrics, name))[rows]
    finite = lambda name: pick(name)[np.isfinite(pick(name))]
    med = lambda name: float(np.median(finite(name))) if finite(name).size else math.nan
    return {
        "n": len(rows),
        "n_walk": int(pick("walks").sum()),
        "n_fell": int(pick("fell").sum()),
        "median_speed_ratio": med("speed_ratio"),
        "median_swing_load": med("swing_load"),
        "median_net_slip": med("net_slip"),
        "max_net_slip": float(np.max(finite("net_slip"))) if finite("net_slip").size else math.nan,
    }


# --- command line --------------------------------------------------------------------------------
class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (exit status 2)."""

    def error(self, message: str):  # type: ignore[override]
        self.exit(2, f"verify: {message} (see --help)\n")


def main(argv: list[str] | None = None) -> int:
    """`scripts/verify.py RESULTS_DIR [options]`: exit 0, or 2 with a one-line message on bad
    arguments or an unusable folder."""
    ap = _Parser(
        description="Simulate a results folder's gaits in MuJoCo (naogait_jax.app.verify)."
    )
    ap.add_argument("results_dir", help="folder written by naogait-run-ga")
    ap.add_argument("--steady-steps", type=int, default=sim.DEFAULT_STEADY_STEPS)
    ap.add_argument("--backend", choices=sim.BACKENDS, default="auto")
    ap.add_argument("--max-gaits", type=int, default=None, help="first N Pareto gaits only")
    ap.add_argument("--no-seed", action="store_true", help="skip the seed's Table 5 gait")
    ap.add_argument("--no-video", action="store_true")
    ap.add_argument("--interpolation", choices=("hold", "linear"), default="hold")
    ap.add_argument(
        "--controller",
        choices=servo.CONTROLLERS,
        default="feedforward",
        help="servo commands: the load fed forward (default), plus torso-attitude feedback, or "
        "the planned angles alone (position)",
    )
    ap.add_argument("--timestep", type=float, default=None, help="physics timestep [s]")
    ap.add_argument("--iterations", type=int, default=None, help="Newton iterations (model: 8)")
    ap.add_argument("--ls-iterations", type=int, default=None, help="line search (model: 4)")
    ap.add_argument("--tolerance", type=float, default=None, help="solver tolerance (model: 1e-8)")
    args = ap.parse_args(argv)
    if args.steady_steps < 1 or (args.max_gaits is not None and args.max_gaits < 0):
        ap.error("--steady-steps must be >= 1 and --max-gaits >= 0")
    if args.timestep is not None and not args.timestep > 0:
        ap.error("--timestep must be positive")
    if any(v is not None and v < 1 for v in (args.iterations, args.ls_iterations)):
        ap.error("--iterations and --ls-iterations must be >= 1")
    if args.tolerance is not None and not args.tolerance > 0:
        ap.error("--tolerance must be positive")
    if args.backend == "warp" and not sim.warp_available():
        ap.error("--backend warp needs NVIDIA's warp-lang (pip install 'naogait_jax[warp]')")
    names = ("timestep", "iterations", "ls_iterations", "tolerance")
    extra = {k: v for k in names if (v := getattr(args, k)) is not None}
    try:
        verify_results(
            args.results_dir,
            steady_steps=args.steady_steps,
            backend=args.backend,
            include_seed=not args.no_seed,
            max_gaits=args.max_gaits,
            video=not args.no_video,
            interpolation=args.interpolation,
            controller=args.controller,
            **extra,
        )
    except ResultsError as e:
        print(f"verify: {e}", file=sys.stderr)
        return 2
    return 0
