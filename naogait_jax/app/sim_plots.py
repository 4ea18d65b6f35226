"""Figures of simulated walks (from `sim.simulate(..., return_trace=True)`).

Each function draws one figure for gait i of a `SimTrace` and saves it as a PNG (matplotlib's
Agg backend, no display needed); it returns the path written.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from naogait_jax.gait import robot  # noqa: E402
from naogait_jax.sim.metrics import FALL_HEIGHT_FRACTION, FALL_TILT_DEG, SimTrace  # noqa: E402

_PLOTTED = (1, 2, 3, 4, 5)  # LEG_JOINTS indices shown: HipYawPitch stays 0 and is left out


def _marks(ax, trace: SimTrace, i: int, fall_time: float | None) -> None:
    """Shade the steady steps and mark the walk's end and any fall."""
    a, b = trace.steady[i]
    ax.axvspan(a, b, color="0.92", zorder=0)
    ax.axvline(trace.t_end[i], color="0.5", lw=0.8, ls=":")
    if fall_time is not None and np.isfinite(fall_time):
        ax.axvline(fall_time, color="tab:red", lw=1.0, ls="--")


def plot_joint_tracking(
    trace: SimTrace,
    i: int,
    path: str | Path,
    *,
    fall_time: float | None = None,
    title: str = "",
    t_range: tuple[float, float] | None = None,
) -> Path:
    """Simulated vs planned joint angles [deg] of both legs (5 joints x 2 legs)."""
    fig, axes = plt.subplots(len(_PLOTTED), 2, figsize=(11, 9), sharex=True)
    t = trace.t
    for col, side in enumerate(robot.SIDES):
        for row, j in enumerate(_PLOTTED):
            k = 6 * col + j
            ax = axes[row, col]
            _marks(ax, trace, i, fall_time)
            ax.plot(t, np.degrees(trace.q_plan[i, :, k]), color="k", lw=1.0, label="planned")
            ax.plot(t, np.degrees(trace.q[i, :, k]), color="tab:blue", lw=1.0, label="simulated")
            ax.set_ylabel(f"{robot.JOINTS[k]}\n[deg]", fontsize=8)
            ax.tick_params(labelsize=8)
        axes[-1, col].set_xlabel("t [s]")
        axes[0, col].set_title(f"{side} leg", fontsize=10)
    if t_range is not None:
        axes[0, 0].set_xlim(*t_range)
    axes[0, 0].legend(fontsize=8, loc="best")
    err = np.degrees(np.sqrt(np.nanmean((trace.q[i] - trace.q_plan[i]) ** 2)))
    fig.suptitle(
        f"{title}  joint tracking (RMS error {err:.2f} deg; grey: steady steps, dotted: end of"
        " walk, dashed red: fall)",
        fontsize=10,
    )
    fig.tight_layout()
    return _save(fig, path)


def plot_cop_zmp(
    trace: SimTrace,
    i: int,
    path: str | Path,
    *,
    fall_time: float | None = None,
    title: str = "",
    t_range: tuple[float, float] | None = None,
) -> Path:
    """Centre of pressure (contact forces) vs planned ZMP, x and y over time, with the extent of
    each simulated sole (shaded) and the normal force under each foot against the planned
    contacts. t_range [s] zooms in."""
    fig, axes = plt.subplots(3, 1, figsize=(11, 8.5), sharex=True)
    t = trace.t
    win = np.ones(len(t), bool) if t_range is None else (t >= t_range[0]) & (t <= t_range[1])
    half = (0.5 * robot.SOLE_LENGTH, 0.5 * robot.SOLE_WIDTH)  # sole rectangle half sizes
    feet = (("left", "tab:green"), ("right", "tab:orange"))
    for ax, c, name in ((axes[0], 0, "x"), (axes[1], 1, "y")):
        _marks(ax, trace, i, fall_time)
        for f, (side, color) in enumerate(feet):
            centre = trace.sole_pos[i, :, f, c]
            ax.fill_between(
                t,
                centre - half[c],
                centre + half[c],
                color=color,
                alpha=0.15,
                lw=0,
                label=f"{side} sole (simulated)",
            )
        ax.plot(t, trace.zmp_plan[i, :, c], color="k", lw=1.0, label="planned ZMP")
        ax.plot(t, trace.cop[i, :, c], color="tab:blue", lw=0.9, label="simulated COP")
        ax.set_ylabel(f"{name} [m]")
        shown = np.concatenate(
            [trace.zmp_plan[i, win, c], trace.cop[i, win, c]]
            + [trace.sole_pos[i, win, f, c] + s * half[c] for f in (0, 1) for s in (-1, 1)]
        )
        lo, hi = np.nanmin(shown), np.nanmax(shown)
        pad = 0.05 * (hi - lo) + 1e-3
        ax.set_ylim(lo - pad, hi + pad)
    axes[0].legend(fontsize=8, ncol=4, loc="upper left")
    axes[1].set_title(
        "y: the soles' shaded bands are their width; a COP on a band's edge tips", fontsize=9
    )
    ax = axes[2]
    _marks(ax, trace, i, fall_time)
    weight = robot.TOTAL_MASS * 9.81
    for f, (name, color) in enumerate((("left", "tab:green"), ("right", "tab:orange"))):
        ax.plot(t, trace.foot_force[i, :, f], color=color, lw=0.9, label=f"{name} normal force")
        on = trace.contact_plan[i, :, f]
        ax.fill_between(
            t, 0, weight * (1.0 + 0.1 * f), where=on, color=color, alpha=0.12, step="mid", lw=0
        )
    ax.axhline(weight, color="0.4", lw=0.8, ls=":")
    ax.set_ylabel("force [N]")
    ax.set_xlabel("t [s]")
    ax.legend(fontsize=8, ncol=2, loc="upper left")
    ax.set_title("normal force per foot (shaded: planned contact; dotted: body weight)", fontsize=9)
    if t_range is not None:
        ax.set_xlim(*t_range)
    fig.suptitle(f"{title}  centre of pressure vs planned ZMP", fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def plot_torso(
    trace: SimTrace,
    indices: Sequence[int],
    path: str | Path,
    *,
    labels: Sequence[str] | None = None,
    title: str = "",
    t_range: tuple[float, float] | None = None,
) -> Path:
    """Torso height (simulated and planned) and tilt of several gaits, with the fall thresholds."""
    fig, (ax_z, ax_tilt) = plt.subplots(2, 1, figsize=(10, 6.5), sharex=True)
    t = trace.t
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for n, i in enumerate(indices):
        c = colors[n % len(colors)]
        label = labels[n] if labels is not None else f"gait {i}"
        ax_z.plot(t, trace.torso_pos[i, :, 2], color=c, lw=1.1, label=label)
        ax_z.plot(t, trace.torso_z_plan[i], color=c, lw=0.8, ls="--")
        ax_z.plot(t, FALL_HEIGHT_FRACTION * trace.torso_z_plan[i], color=c, lw=0.6, ls=":")
        ax_tilt.plot(t, np.degrees(trace.tilt[i]), color=c, lw=1.1, label=label)
    ax_tilt.axhline(FALL_TILT_DEG, color="tab:red", lw=0.8, ls=":")
    ax_z.set_ylabel("torso height [m]")
    lo = min(0.0, float(np.nanmin(trace.torso_pos[list(indices), :, 2])))
    ax_z.set_ylim(max(lo, -0.05), 0.36)
    ax_z.legend(fontsize=8, loc="lower left")
    ax_z.set_title(
        f"solid: simulated, dashed: planned, dotted: fall threshold ({FALL_HEIGHT_FRACTION:g} x"
        " planned)",
        fontsize=9,
    )
    ax_tilt.set_ylabel("torso tilt [deg]")
    ax_tilt.set_ylim(0, max(2 * FALL_TILT_DEG, 5.0))
    ax_tilt.set_xlabel("t [s]")
    if t_range is not None:
        ax_tilt.set_xlim(*t_range)
    ax_tilt.set_title(
        f"torso tilt from upright (dotted: fall threshold {FALL_TILT_DEG:g} deg)", fontsize=9
    )
    fig.suptitle(f"{title}  torso height and tilt", fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def plot_speed(
    speed: np.ndarray,
    planned: np.ndarray,
    fell: np.ndarray,
    path: str | Path,
    title: str = "",
    walks: np.ndarray | None = None,
) -> Path:
    """Simulated vs planned forward speed of a set of gaits: those that walk (the verdict,
    `SimMetrics.walks`; all that stand if walks is None), those that stand but do not walk,
    and the fallen ones, marked at zero."""
    fig, ax = plt.subplots(figsize=(5.5, 5))
    top = float(np.nanmax(np.concatenate([planned, np.nan_to_num(speed)]))) * 1.1 + 1e-3
    ax.plot([0, top], [0, top], color="0.6", lw=0.8, ls="--", label="simulated = planned")
    ok = ~fell if walks is None else np.asarray(walks, bool)
    ax.scatter(planned[ok], speed[ok], s=18, color="tab:blue", label=f"walks ({ok.sum()})")
    skate = ~fell & ~ok
    if skate.any():
        ax.scatter(
            planned[skate], speed[skate], s=22, marker="s", facecolor="none",
            color="tab:orange", label=f"stands, does not walk ({skate.sum()})",
        )  # fmt: skip
    ax.scatter(
        planned[fell],
        np.zeros(fell.sum()),
        s=18,
        marker="x",
        color="tab:red",
        label=f"fell ({fell.sum()})",
    )
    ax.set_xlabel("planned speed H/T [m/s]")
    ax.set_ylabel("simulated speed [m/s]")
    ax.set_xlim(0, top)
    ax.set_ylim(-0.01, top)
    ax.legend(fontsize=8)
    ax.set_title(f"{title} forward speed, steady steps", fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def _save(fig, path: str | Path) -> Path:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(p, dpi=110)
    plt.close(fig)
    return p


__all__ = ["plot_cop_zmp", "plot_joint_tracking", "plot_speed", "plot_torso"]
