"""The results of a finished run: the files of the folder, the figures and the printed summary."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from naogait_jax.app.record import RunRecord, history_arrays, timed
from naogait_jax.app.settings import RunSettings

# ----------------------------------------------------------------------------- results


def extract_results(settings: RunSettings, rec: RunRecord):
    """The final Pareto set and its representative (naogait_jax.optim.pareto.Selection)."""
    from naogait_jax.optim import pareto

    if rec.es_result is not None:  # one point: the baseline's best
        r = rec.es_result
        F, v = np.asarray(r.best_F)[None], np.asarray(r.best_violation)[None]
        sel = pareto.select(np.asarray(r.best_x)[None], F, v)
        how = f"{settings.algo}: the best point of an equal-weight sum of normalised objectives"
        return sel._replace(chosen_by=how), F, v
    s = rec.state
    F, v = np.asarray(s.F), np.asarray(s.violation)
    sel = pareto.select(np.asarray(s.X), F, v, np.asarray(s.rank))
    if sel.rep is not None:
        sel = sel._replace(chosen_by=sel.chosen_by + " (objectives normalised over the set)")
    return sel, F, v


def robust_selection(sel, robustness: np.ndarray, min_robustness: float):
    """sel (a `pareto.Selection`) with its representative the knee point of the members whose
    robustness (n,) reaches min_robustness; sel unchanged if none does or it has no members."""
    from naogait_jax.optim import pareto

    ok = np.flatnonzero(np.asarray(robustness) >= min_robustness)
    if sel.rep is None or not len(ok):
        return sel
    i = int(ok[pareto.knee_point(sel.F[ok]).index])
    how = (f"knee point of the {len(ok)} of {len(sel.X)} gaits with robustness >= "
           f"{min_robustness:g} (objectives normalised over those)")  # fmt: skip
    return sel._replace(rep=i, rep_x=sel.X[i], rep_F=sel.F[i],
                        rep_violation=float(sel.violation[i]), chosen_by=how)  # fmt: skip


def _loop_robustness(settings: RunSettings, sel, extra) -> dict[str, Any] | None:
    """With robust.select: the representative's robustness with the balance loop (the front's
    column) and without it (its rollouts on the same robots, feed-forward only), and whether
    the robot must run the loop."""
    r = extra.get("robustness")
    if not settings.robust.select or r is None or sel.rep is None:
        return None
    from naogait_jax.gait.params import GaitParams
    from naogait_jax.sim.robustness import robustness

    p = GaitParams(*np.asarray(sel.rep_x, float)[:, None])
    k, want = settings.robust.select, settings.robust.min_robustness
    ff = float(robustness(p, k, settings.seed, config=settings.gait, controller="feedforward")[0])
    closed = float(r[sel.rep])
    return {
        "feedforward": ff,
        "feedforward+balance": closed,
        "n_rollouts": k,
        "key": settings.seed,
        "needs_balance_loop": bool(ff < want <= closed),
        "note": f"shares of {k} randomised rollouts that walk (ng.robustness, the default "
        f"perturbations, 10 steady steps); the gait is robust at >= {want:g}",
    }


def write_results(
    out: Path, settings: RunSettings, rec: RunRecord, sel, population, plots: bool,
    robustness: np.ndarray | None = None,
) -> dict[str, Any]:  # fmt: skip
    """Every results file of the folder; returns the gait reports for the summary, the
    selection written ("selection") and the front's robustness ("robustness", or None).

    With robust.select, the front's robustness is measured (unless given: then it is only
    written, and sel's representative kept) and the representative chosen among the robust
    gaits (`robust_selection`)."""
    from naogait_jax.app import io
    from naogait_jax.gait.params import SEED_TABLE5, GaitParams

    hist = history_arrays(rec.history)
    io.write_history_csv(out / io.HISTORY_FILE, hist)
    if rec.refine_history:
        ref_hist = history_arrays(rec.refine_history)
        cols = list(ref_hist)
        io.write_csv(
            out / io.REFINE_HISTORY_FILE, cols, zip(*(ref_hist[c] for c in cols), strict=True)
        )
    extra = {}
    r, X = settings.robust, np.asarray(sel.X, float)
    if r.n_rollouts or r.select:
        from naogait_jax.sim.robustness import robustness as ng_robustness
    if r.select:  # after the search: the front on K robots, 10 steady steps
        if robustness is None:
            robustness = np.zeros(0) if not len(X) else ng_robustness(
                GaitParams(*X.T), r.select, settings.seed, config=settings.gait
            )  # fmt: skip
            sel = robust_selection(sel, robustness, r.min_robustness)
        extra["robustness"] = robustness
    elif r.n_rollouts:  # the constraint's own numbers (the same robots)
        extra["robustness"] = np.zeros(0) if not len(X) else ng_robustness(
            GaitParams(*X.T), r.n_rollouts, settings.seed, config=settings.gait,
            steady_steps=r.steady_steps,
        )  # fmt: skip
    io.write_pareto_csv(out / io.PARETO_FILE, sel.X, sel.F, sel.violation, sel.rep, extra)
    with timed("report_s"):  # one compiled program serves both gaits
        rep = io.gait_report(sel.rep_x, settings.gait)
        seed_x = np.asarray(GaitParams.to_array(SEED_TABLE5), sel.rep_x.dtype)
        seed = io.gait_report(seed_x, settings.gait)
    best = io.best_gait_record(sel, rep, seed, seed_x)
    best.update(algo=settings.algo, generation=rec.generation)
    io.atomic_write_json(out / io.BEST_GAIT_FILE, best)
    io.write_gait_exports(out, rep, settings.export.servo_kp, settings.export.servo_damping,
                          settings.gait, _loop_robustness(settings, sel, extra))  # fmt: skip
    if plots:
        with timed("plots_s"):
            _write_plots(out, settings, hist, sel, population, rep, seed, extra.get("robustness"))
    return {"best": best, "rep": rep, "seed": seed, "selection": sel,
            "robustness": extra.get("robustness")}  # fmt: skip


def _write_plots(out: Path, settings, hist, sel, population, rep, seed, robustness=None) -> None:
    """The run's five figures under out/plots, and with a robustness column a sixth."""
    from naogait_jax.app import io, plots
    from naogait_jax.gait.robot import JOINT_LIMITS, JOINTS

    d = out / io.PLOTS_DIR
    d.mkdir(exist_ok=True)
    title = f"{settings.algo}, pop {settings.pop_size}, {settings.generations} generations"
    pareto = dict(
        population_F=population[0],
        population_violation=population[1],
        seed_F=seed["objectives"],
        rep_F=sel.rep_F,
        title=title,
    )
    traj = rep["traj"]
    ankles = traj["ankles"]
    plots.plot_pareto(d / "pareto.png", sel.F, sel.rep, **pareto)
    plots.plot_history(d / "hypervolume.png", hist, title=title)
    if robustness is not None and len(robustness):
        r = settings.robust
        k = r.select or r.n_rollouts
        plots.plot_robustness(d / "robustness.png", sel.X[:, 1] / sel.X[:, 0], robustness,
                              r.min_robustness, sel.rep, k, title=title)  # fmt: skip
    plots.plot_zmp(d / "zmp.png", rep["plan"], title="representative gait: ZMP")
    plots.plot_joints(d / "joints.png", traj["t"], traj["q"], JOINT_LIMITS, JOINTS,
                      title="representative gait: joint angles at 100 Hz")  # fmt: skip
    plots.plot_paths(d / "paths.png", traj["t"], traj["hip"], ankles[:, 0], ankles[:, 1],
                     title="representative gait: ankle and hip paths")  # fmt: skip


# ----------------------------------------------------------------------------- printing


def _table(rows: list[list[str]], header: list[str]) -> str:
    widths = [max(len(str(r[i])) for r in [header, *rows]) for i in range(len(header))]
    line = lambda r: "  ".join(str(c).rjust(w) for c, w in zip(r, widths, strict=True))
    return "\n".join([line(header), line(["-" * w for w in widths]), *map(line, rows)])


def print_summary(
    out: Path, settings: RunSettings, rec: RunRecord, res, reports: dict[str, Any],
    plots: bool = True,
) -> None:  # fmt: skip
    from naogait_jax.app import io
    from naogait_jax.gait.params import SEED_TABLE5, SEED_TABLE5_OBJECTIVES

    n = len(res.X)
    print()
    print(
        f"Pareto set: {n} feasible non-dominated gait(s) after {rec.generation} generations "
        f"({settings.algo}, pop {settings.pop_size}, seed {settings.seed})"
    )
    if n:
        header = ["", "T s", "H mm", "Z1 mm", "Z2 mm", "Y mm", "Y1 mm", "S mm", "E J", "F_v s/m"]
        rows = []
        for i in range(min(n, 10)):
            x, f = res.X[i], res.F[i]
            rows.append(
                [
                    "*" if i == res.rep else str(i),
                    f"{x[0]:.3f}",
                    *(f"{v * 1e3:.2f}" for v in x[1:]),
                    f"{f[0] * 1e3:.2f}",
                    f"{f[1]:.4g}",
                    f"{f[2]:.4g}",
                ]
            )
        print(_table(rows, header))
        if n > 10:
            print(f"... {n - 10} more rows in pareto.csv")
    r = reports.get("robustness")
    if r is not None and len(r) and res.rep is not None:
        v = res.X[:, 1] / res.X[:, 0]
        ok = r >= settings.robust.min_robustness
        fastest = f"{v[ok].max():.3f} m/s" if ok.any() else "none"
        print(f"Robustness (share of randomised rollouts that walk): {ok.sum()} of {n} gaits "
              f">= {settings.robust.min_robustness:g}, the fastest of them {fastest}; the "
              f"representative (row {res.rep}, {v[res.rep]:.3f} m/s) {r[res.rep]:.2f}")  # fmt: skip
    rep, seed = reports["rep"], reports["seed"]
    ours = io.seed_units(res.rep_F, rep["diagnostics"])
    theirs = io.seed_units(seed["objectives"], seed["diagnostics"])
    pub = SEED_TABLE5_OBJECTIVES
    sx = SEED_TABLE5
    print()
    print(f"Representative gait ({res.chosen_by}) beside the seed's Table 5:")
    f3 = lambda v: f"{v:.3f}"
    f2 = lambda v: f"{v:.2f}"
    rows = [["T [s]", f3(res.rep_x[0]), f3(sx.T), f3(sx.T)]]
    for j, name in enumerate(("H", "Z1", "Z2", "Y", "Y1"), start=1):
        rows.append([f"{name} [mm]", f2(res.rep_x[j] * 1e3), f2(sx[j] * 1e3), f2(sx[j] * 1e3)])
    rows += [
        ["S [mm]", f2(ours["S_mm"]), f2(pub["S_mm"]), f2(theirs["S_mm"])],
        ["E [J]", f"{ours['E_J']:.4g}", "-", f"{theirs['E_J']:.4g}"],
        [
            "E_torque [N mm] (seed's E)",
            f"{ours['E_torque_Nmm']:.5g}",
            f"{pub['E_Nmm']:.5g}",
            f"{theirs['E_torque_Nmm']:.5g}",
        ],
        [
            "F_v [s/m]",
            f"{ours['F_v_s_per_m']:.4g}",
            f"{pub['F_v'] * 1e3:.4g}",
            f"{theirs['F_v_s_per_m']:.4g}",
        ],
        [
            "F_v [s/mm]",
            f"{ours['F_v_s_per_mm']:.5f}",
            f"{pub['F_v']:.5f} (T/H {sx.T / (sx.H * 1e3):.5f})",
            f"{theirs['F_v_s_per_mm']:.5f}",
        ],
        ["violation (0 = feasible)", f"{res.rep_violation:.4g}", "-", f"{seed['violation']:.4g}"],
    ]
    print(_table(rows, ["", "ours", "Table 5 (published)", "Table 5 params, our model"]))
    print()
    print(
        f"Results in {out.resolve()}/:\n  config.json, run_info.json, pareto.csv, history.csv, "
        "best_gait.json, best_gait_joints.csv (100 Hz), best_gait_naoqi.json (ALMotion."
        "angleInterpolation), best_gait_commands.csv and best_gait_commands_naoqi.json (the "
        "servo commands with the load fed forward: play these on a robot)"
        + (", plots/*.png" if plots else "")
        + (", checkpoint.npz" if rec.state is not None else "")
        + (", refine_history.csv" if rec.refine_history else "")
    )
