"""Figures of a run (matplotlib, Agg backend, PNG): Pareto front, history, robustness, ZMP,
joints, paths.

Every function takes host (NumPy) arrays in SI units, draws in the units a reader compares
with the seed (mm, degrees), writes one PNG and returns its path. Nothing here computes a gait.
"""

from __future__ import annotations

import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only; never needs a display

import matplotlib.pyplot as plt  # noqa: E402
import matplotlib.ticker  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Rectangle  # noqa: E402

from naogait_jax.gait import robot  # noqa: E402

_OBJ_LABELS = ("S [mm]", "E [J]", "$F_v$ [s/m]")
_OBJ_SCALE = np.array([1e3, 1.0, 1.0])  # S m -> mm
_C_LEFT, _C_RIGHT, _C_HIP = "tab:blue", "tab:orange", "tab:green"
_DPI = 120


def _save(fig, path: str | os.PathLike) -> Path:
    path = Path(path)
    fig.savefig(path, dpi=_DPI, bbox_inches="tight")
    plt.close(fig)
    return path


def _log_axis(values: np.ndarray) -> bool:
    v = values[np.isfinite(values) & (values > 0)]
    return v.size > 1 and v.max() / v.min() > 30.0


# ----------------------------------------------------------------------------- Pareto front


def plot_pareto(
    path,
    F: np.ndarray,
    rep: int | None,
    *,
    population_F: np.ndarray | None = None,
    population_violation: np.ndarray | None = None,
    rep_F: np.ndarray | None = None,
    seed_F: np.ndarray | None = None,
    title: str = "",
) -> Path:
    """The Pareto set ``F (n, 3)`` [S m, E J, F_v s/m] in 3-D and its three 2-D projections.

    rep: row of the representative (marked with a star); population_F/violation: (N, 3), (N,)
    the final population (feasible dominated members drawn in grey); rep_F: (3,) the
    representative when it is not in F (no feasible gait); seed_F: (3,) the seed's Table 5
    parameters scored by our model (a cross).
    """
    F = np.asarray(F, dtype=np.float64).reshape(-1, 3) * _OBJ_SCALE
    rep_pt = (
        F[rep]
        if rep is not None
        else (None if rep_F is None else np.asarray(rep_F, np.float64) * _OBJ_SCALE)
    )
    dom = np.zeros((0, 3))
    infeasible = np.zeros((0, 3))
    if population_F is not None:
        P = np.asarray(population_F, np.float64) * _OBJ_SCALE
        v = np.zeros(len(P)) if population_violation is None else np.asarray(population_violation)
        finite = np.all(np.isfinite(P), axis=1)
        feas = (v <= 0) & finite
        # Feasible members not in the Pareto set (rows compared, order-free).
        in_front = np.array(
            [len(F) > 0 and bool(np.any(np.all(np.isclose(p, F), axis=1))) for p in P], dtype=bool
        )
        dom = P[feas & ~in_front]
        infeasible = P[~feas & finite]
    # Infeasible members are drawn only when nothing is feasible (they may lie far away).
    show_inf = infeasible if not len(F) and not len(dom) else np.zeros((0, 3))
    seed = None if seed_F is None else np.asarray(seed_F, np.float64) * _OBJ_SCALE

    fig = plt.figure(figsize=(12, 10))
    head = (
        f"Pareto front: {len(F)} feasible non-dominated gait(s)"
        if len(F)
        else "No feasible gait: the population (all infeasible) and its least-violating member"
    )
    if len(infeasible) and len(F):
        head += f"; {len(infeasible)} infeasible population members not shown"
    fig.suptitle(head + (f"\n{title}" if title else ""), fontsize=12)
    parts = [F, dom, show_inf] + ([rep_pt[None]] if rep_pt is not None else [])
    allF = np.concatenate([a for a in parts if len(a)]) if any(len(a) for a in parts) else F
    logv = _log_axis(allF[:, 2]) if len(allF) else False
    rep_label = "representative (knee)" if rep is not None else "least violation (infeasible)"

    ax3 = fig.add_subplot(2, 2, 1, projection="3d")
    zf = (lambda z: np.log10(z)) if logv else (lambda z: z)
    if len(dom):
        ax3.scatter(dom[:, 0], dom[:, 1], zf(dom[:, 2]), c="0.7", s=10, label="dominated")
    if len(show_inf):
        ax3.scatter(
            *show_inf[:, :2].T,
            zf(show_inf[:, 2]),
            c="tab:red",
            marker="x",
            s=14,
            alpha=0.5,
            label="infeasible",
        )
    if len(F):
        ax3.scatter(F[:, 0], F[:, 1], zf(F[:, 2]), c="tab:blue", s=18, label="Pareto set")
    if rep_pt is not None:
        ax3.scatter(
            *rep_pt[:2],
            zf(rep_pt[2]),
            marker="*",
            s=250,
            c="red",
            edgecolors="k",
            label=rep_label,
            depthshade=False,
        )
    ax3.set_xlabel(_OBJ_LABELS[0])
    ax3.set_ylabel(_OBJ_LABELS[1])
    ax3.set_zlabel(_OBJ_LABELS[2] + (" (log)" if logv else ""))
    if logv:  # the z data are log10 values: label the ticks with the values themselves
        ax3.zaxis.set_major_formatter(
            matplotlib.ticker.FuncFormatter(lambda z, _: f"{10.0**z:.3g}")
        )
    ax3.view_init(elev=22, azim=-50)
    ax3.legend(loc="upper left", fontsize=8)

    pairs = ((0, 1), (0, 2), (1, 2))
    for k, (i, j) in enumerate(pairs):
        ax = fig.add_subplot(2, 2, k + 2)
        if len(dom):
            ax.scatter(dom[:, i], dom[:, j], c="0.75", s=10, label="dominated (feasible)")
        if len(show_inf):
            ax.scatter(
                show_inf[:, i],
                show_inf[:, j],
                c="tab:red",
                marker="x",
                s=14,
                alpha=0.5,
                label="infeasible",
            )
        if len(F):
            ax.scatter(F[:, i], F[:, j], c="tab:blue", s=18, label="Pareto set")
        if rep_pt is not None:
            ax.scatter(
                rep_pt[i],
                rep_pt[j],
                marker="*",
                s=260,
                c="red",
                edgecolors="k",
                zorder=5,
                label=rep_label,
            )
        if seed is not None and np.all(np.isfinite(seed)):
            ax.scatter(
                seed[i],
                seed[j],
                marker="X",
                s=90,
                c="k",
                zorder=4,
                label="Table 5 params, our model",
            )
        ax.set_xlabel(_OBJ_LABELS[i])
        ax.set_ylabel(_OBJ_LABELS[j])
        if j == 2 and logv:
            ax.set_yscale("log")
        ax.grid(alpha=0.3)
        if k == 0:
            ax.legend(fontsize=8, loc="best", framealpha=0.8)
    return _save(fig, path)


# ----------------------------------------------------------------------------- history


def plot_history(path, history: dict[str, np.ndarray], title: str = "") -> Path:
    """Hypervolume, feasible fraction, least violation and the best of each objective per
    generation.

    history: generation (G,), hypervolume (G,), feasible_fraction (G,), best (G, 3) [SI],
    optionally min_violation (G,) (NaN where not recorded).
    """
    g = np.asarray(history["generation"])
    hv = np.asarray(history["hypervolume"], np.float64)
    feas = np.asarray(history["feasible_fraction"], np.float64)
    best = np.asarray(history["best"], np.float64).reshape(-1, 3) * _OBJ_SCALE
    vmin = np.asarray(history.get("min_violation", np.full(len(g), np.nan)), np.float64)
    style = "o-" if len(g) < 30 else "-"

    def note(ax, text):
        ax.text(0.5, 0.7, text, transform=ax.transAxes, ha="center", color="0.4")

    fig = plt.figure(figsize=(13, 7.5))
    gs = fig.add_gridspec(2, 3)
    fig.suptitle("Optimisation history" + (f": {title}" if title else ""), fontsize=12)
    ax = fig.add_subplot(gs[0, 0])
    ax.plot(g, hv, style, c="tab:purple", ms=4)
    ax.set_ylabel("hypervolume [m · J · s/m]")
    ax.set_title("hypervolume of the feasible front\n(fixed reference point)", fontsize=10)
    if not np.any(np.isfinite(hv)):
        note(ax, "not available for this algorithm")
    elif not np.any(hv > 0):
        note(ax, "0: no feasible gait yet")
    ax = fig.add_subplot(gs[0, 1])
    ax.plot(g, 100 * feas, style, c="tab:gray", ms=4)
    ax.set_ylim(-3, 103)
    ax.set_ylabel("feasible [%]")
    ax.set_title("feasible share of the population", fontsize=10)
    ax = fig.add_subplot(gs[0, 2])
    ok = np.isfinite(vmin)
    ax.plot(g[ok], vmin[ok], "o-", c="tab:red", ms=4)
    ax.set_ylabel("least violation (0 = feasible)")
    ax.set_title("least constraint violation in the population", fontsize=10)
    if ok.any() and np.all(vmin[ok] > 0) and vmin[ok].max() > 20 * vmin[ok].min():
        ax.set_yscale("log")
    if not ok.any():
        note(ax, "not recorded")
    for k in range(3):
        ax = fig.add_subplot(gs[1, k])
        y = np.where(np.isfinite(best[:, k]), best[:, k], np.nan)
        ax.plot(g, y, style, c=("tab:red", "tab:blue", "tab:green")[k], ms=4)
        ax.set_ylabel("best feasible " + _OBJ_LABELS[k])
        if not np.any(np.isfinite(y)):
            note(ax, "no feasible gait yet")
            ax.set_yticks([])
    for ax in fig.axes:
        ax.set_xlabel("generation")
        ax.grid(alpha=0.3)
        if len(g) > 1:
            ax.set_xlim(g.min() - 0.02 * np.ptp(g), g.max() + 0.02 * np.ptp(g))
    fig.tight_layout()
    return _save(fig, path)


# ----------------------------------------------------------------------------- robustness


def plot_robustness(
    path, speed: np.ndarray, robustness: np.ndarray, min_robustness: float,
    rep: int | None = None, n_rollouts: int | None = None, title: str = "",
) -> Path:  # fmt: skip
    """The front's robustness against its planned speed: speed (n,) [m/s], robustness (n,) the
    share of randomised rollouts that walk; min_robustness the line a robust gait reaches; rep
    the representative's row."""
    v, r = np.asarray(speed, float), np.asarray(robustness, float)
    ok = r >= min_robustness
    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    ax.scatter(v[ok], r[ok], s=22, c="tab:green", label=f"robust (>= {min_robustness:g})")
    ax.scatter(v[~ok], r[~ok], s=22, c="tab:red", label="not robust")
    if rep is not None:
        ax.scatter(v[rep], r[rep], s=160, facecolors="none", edgecolors="k", lw=1.5,
                   label="representative")  # fmt: skip
    if ok.any():
        i = int(np.argmax(np.where(ok, v, -np.inf)))
        arrow = dict(arrowstyle="->")
        ax.annotate(f"fastest robust: {v[i]:.3f} m/s", (v[i], r[i]), xytext=(-20, -55),
                    textcoords="offset points", ha="right", arrowprops=arrow)  # fmt: skip
    ax.axhline(min_robustness, c="0.5", ls="--", lw=1)
    ax.set_ylim(-0.03, 1.05)
    ax.set_xlabel("planned speed H / T [m/s]")
    k = f" of {n_rollouts}" if n_rollouts else ""
    ax.set_ylabel(f"robustness (share{k} randomised rollouts that walk)")
    ax.set_title("Robustness of the Pareto gaits" + (f": {title}" if title else ""), fontsize=11)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower left", fontsize=9)
    fig.tight_layout()
    return _save(fig, path)


# ----------------------------------------------------------------------------- ZMP


def _footholds(sole: np.ndarray, contact: np.ndarray) -> np.ndarray:
    """Distinct sole-centre positions (k, 2) [m] while a foot is on the ground."""
    pts = np.round(np.asarray(sole)[np.asarray(contact, bool)], 5)
    if not len(pts):
        return np.zeros((0, 2))
    _, idx = np.unique(pts, axis=0, return_index=True)
    return np.asarray(sole)[np.asarray(contact, bool)][np.sort(idx)]


def plot_zmp(path, plan: dict[str, np.ndarray], title: str = "ZMP") -> Path:
    """Planned and ideal ZMP over the support polygons (top view) and their distance in time.

    plan: a GaitPlan as a dict of host arrays (t (K,), zmp, zmp_ref, left_sole, right_sole
    (K, 2) [m], contact (K, 2) bool, steady (K,) bool, margin (K,) [m]).
    """
    t = np.asarray(plan["t"])
    zmp, ref = np.asarray(plan["zmp"]) * 1e3, np.asarray(plan["zmp_ref"]) * 1e3
    contact = np.asarray(plan["contact"], bool)
    steady = np.asarray(plan["steady"], bool)
    fig = plt.figure(figsize=(13, 8.5))
    gs = fig.add_gridspec(2, 1, height_ratios=[1.6, 1])
    ax = fig.add_subplot(gs[0])
    L, W = robot.SOLE_LENGTH * 1e3, robot.SOLE_WIDTH * 1e3
    for side, col, k in (("left", _C_LEFT, 0), ("right", _C_RIGHT, 1)):
        holds = _footholds(plan[f"{side}_sole"], contact[:, k]) * 1e3
        for i, c in enumerate(holds):
            # Outlines: successive footholds overlap when the step is shorter than the foot.
            ax.add_patch(
                Rectangle(
                    (c[0] - L / 2, c[1] - W / 2),
                    L,
                    W,
                    fc="none",
                    ec=col,
                    lw=1.3,
                    ls=("-", "--")[i % 2],
                    label=f"{side} sole at its footholds" if i == 0 else None,
                )
            )
            ax.plot(*c, "+", c=col, ms=9, mew=1.5)
            ax.annotate(
                str(i + 1), c, textcoords="offset points", xytext=(4, 4), color=col, fontsize=8
            )
    ax.plot(ref[:, 0], ref[:, 1], "--", c="k", lw=1.5, label="ideal ZMP (reference)")
    ax.plot(zmp[:, 0], zmp[:, 1], "-", c="tab:red", lw=1.5, label="planned ZMP")
    ax.plot(
        zmp[steady, 0],
        zmp[steady, 1],
        ".",
        c="tab:red",
        ms=3,
        label="steady-step samples (scored in S)",
    )
    ax.set_aspect("equal")
    ax.set_xlabel("x (forward) [mm]")
    ax.set_ylabel("y (left) [mm]")
    ax.set_title(f"{title}: top view over the footholds", fontsize=11)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper left", ncol=2, bbox_to_anchor=(0.0, -0.12))

    ax = fig.add_subplot(gs[1])
    dist = np.linalg.norm(zmp - ref, axis=1)
    ax.plot(t, dist, c="tab:red", label="|planned - ideal| [mm]")
    if "margin" in plan:
        ax.plot(
            t,
            np.asarray(plan["margin"]) * 1e3,
            c="tab:gray",
            label="ZMP distance inside the support polygon [mm]",
        )
    ax.axhline(0, c="k", lw=0.8)
    if steady.any():
        ax.axvspan(
            t[steady].min(), t[steady].max(), color="tab:green", alpha=0.08, label="steady steps"
        )
    ax.set_xlabel("time [s]")
    ax.set_ylabel("[mm]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper right")
    fig.tight_layout()
    return _save(fig, path)


# ----------------------------------------------------------------------------- joints


def plot_joints(
    path,
    t: np.ndarray,
    q: np.ndarray,
    limits: np.ndarray,
    names: tuple[str, ...] = robot.JOINTS,
    title: str = "joint angles",
) -> Path:
    """The 12 joint angles ``q (K, 12)`` [rad] against their ``limits (12, 2)`` [rad], in degrees.

    One row per leg joint, left leg in the left column; each panel is zoomed on the motion and
    draws a limit where it falls inside the view; the text gives the closest approach.
    """
    t = np.asarray(t)
    qd = np.degrees(np.asarray(q))
    lim = np.degrees(np.asarray(limits))
    n_leg = qd.shape[1] // 2
    fig, axes = plt.subplots(n_leg, 2, figsize=(12, 2.0 * n_leg + 1), sharex=True)
    fig.suptitle(title, fontsize=12)
    for j in range(qd.shape[1]):
        ax = axes[j % n_leg, j // n_leg]
        y = qd[:, j]
        lo, hi = lim[j]
        span = max(y.max() - y.min(), 2.0)
        view = (y.min() - 0.35 * span, y.max() + 0.35 * span)
        ax.plot(t, y, c=_C_LEFT if j < n_leg else _C_RIGHT, lw=1.4)
        for b in (lo, hi):
            if view[0] <= b <= view[1]:
                ax.axhline(b, c="tab:red", ls="--", lw=1)
        ax.axhspan(view[0], lo, color="tab:red", alpha=0.08)
        ax.axhspan(hi, view[1], color="tab:red", alpha=0.08)
        ax.set_ylim(*view)
        margin = min(y.min() - lo, hi - y.max())
        ax.text(
            0.01,
            0.95,
            f"limits [{lo:.0f}, {hi:.0f}]°, closest {margin:.1f}°",
            transform=ax.transAxes,
            va="top",
            fontsize=7.5,
            color="tab:red" if margin < 0 else "0.3",
        )
        ax.set_ylabel(f"{names[j]}\n[deg]", fontsize=9)
        ax.grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    fig.tight_layout()
    return _save(fig, path)


# ----------------------------------------------------------------------------- paths


def plot_paths(
    path,
    t: np.ndarray,
    hip: np.ndarray,
    left_ankle: np.ndarray,
    right_ankle: np.ndarray,
    title: str = "paths",
) -> Path:
    """Ankle and hip paths (K, 3) [m] at times ``t (K,)``: x-z side views and y, x over time."""
    t = np.asarray(t)
    hip, la, ra = (np.asarray(a) * 1e3 for a in (hip, left_ankle, right_ankle))
    fig, axes = plt.subplots(2, 2, figsize=(13, 8))
    fig.suptitle(title, fontsize=12)
    ax = axes[0, 0]
    ax.plot(la[:, 0], la[:, 2], c=_C_LEFT, label="left ankle")
    ax.plot(ra[:, 0], ra[:, 2], c=_C_RIGHT, label="right ankle")
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("z [mm]")
    ax.set_title("ankle centres, side view", fontsize=10)
    ax.legend(fontsize=8, loc="best", framealpha=0.8)
    ax = axes[0, 1]
    ax.plot(hip[:, 0], hip[:, 2], c=_C_HIP, label="hip midpoint")
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("z [mm]")
    ax.set_title("hip midpoint, side view", fontsize=10)
    ax.legend(fontsize=8, loc="best", framealpha=0.8)
    ax = axes[1, 0]
    ax.plot(t, la[:, 1], c=_C_LEFT, label="left ankle")
    ax.plot(t, ra[:, 1], c=_C_RIGHT, label="right ankle")
    ax.plot(t, hip[:, 1], c=_C_HIP, label="hip midpoint")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("y (left) [mm]")
    ax.set_title("lateral positions", fontsize=10)
    ax.legend(fontsize=8, loc="best", framealpha=0.8)
    ax = axes[1, 1]
    ax.plot(t, la[:, 0], c=_C_LEFT, label="left ankle")
    ax.plot(t, ra[:, 0], c=_C_RIGHT, label="right ankle")
    ax.plot(t, hip[:, 0], c=_C_HIP, label="hip midpoint")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("x (forward) [mm]")
    ax.set_title("forward positions", fontsize=10)
    ax.legend(fontsize=8, loc="best", framealpha=0.8)
    for ax in axes.flat:
        ax.grid(alpha=0.3)
    fig.tight_layout()
    return _save(fig, path)
