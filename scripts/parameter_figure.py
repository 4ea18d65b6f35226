"""Draw docs/figures/parameters.png: what T, H, Z1, Z2, Y and Y1 mean in the paths of a walk.

python scripts/parameter_figure.py [OUT.png]
"""

from __future__ import annotations

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import naogait_jax as ng  # noqa: E402
from naogait_jax.gait import robot  # noqa: E402


def main(argv: list[str]) -> int:
    out = (
        Path(argv[0])
        if argv
        else Path(__file__).resolve().parent.parent / "docs/figures/parameters.png"
    )
    p = ng.GaitParams(T=0.8, H=0.06, Z1=0.02, Z2=0.185, Y=0.08, Y1=-0.03)
    cfg = ng.DEFAULT_CONFIG
    t = np.linspace(0.0, 6.0, 1200)
    s = ng.plan_at(p, t, cfg)
    hip, ank = np.asarray(s.hip), np.asarray(s.ankles)
    t1 = cfg.start_duration + p.T  # start of step 2 (a steady step)
    T1 = (1 - cfg.beta) * p.T
    fig, ax = plt.subplots(3, 1, figsize=(9, 9), sharex=True)
    ax[0].plot(t, 1e3 * hip[:, 0], label="hip x")
    ax[0].plot(t, 1e3 * ank[:, 0, 0], label="left ankle x")
    ax[0].plot(t, 1e3 * ank[:, 1, 0], label="right ankle x")
    ax[0].annotate(
        "", (t1 + p.T, 2e3 * p.H), (t1 + p.T, 1e3 * p.H), arrowprops=dict(arrowstyle="<->")
    )
    ax[0].text(t1 + p.T + 0.05, 1.5e3 * p.H, "H (per step)")
    ax[0].set_ylabel("forward [mm]")
    ax[0].legend(loc="upper left")
    ax[1].plot(t, 1e3 * (ank[:, 0, 2] - robot.FOOT_HEIGHT), label="left ankle height")
    ax[1].plot(t, 1e3 * (ank[:, 1, 2] - robot.FOOT_HEIGHT), label="right ankle height")
    ax[1].axhline(1e3 * p.Z1, ls=":", c="k")
    ax[1].text(0.1, 1e3 * p.Z1 + 1, "Z1 at mid-swing")
    for k in range(7):
        a = cfg.start_duration + k * p.T
        ax[1].axvspan(a, a + T1, color="0.9", lw=0)
    ax[1].text(t1 + 0.05, 24, "single support T1 | double support T2 = T - T1", fontsize=8)
    ax[1].set_ylabel("ankle lift [mm]")
    ax[1].set_ylim(-2, 30)
    ax[1].legend(loc="upper right")
    ax[2].plot(t, 1e3 * hip[:, 1], label="hip y (left +)")
    yb, ym = 0.5 * (p.Y + p.Y1), 0.5 * p.Y
    for v, lab in [(ym, "Y/2 (mid single support)"), (yb, "(Y + Y1)/2 (lift-off, touchdown)")]:
        for sgn in (1, -1):
            ax[2].axhline(1e3 * sgn * v, ls=":", c="k", lw=0.8)
        ax[2].text(5.0, 1e3 * v + 1.5, lab, fontsize=8)
    for k in range(7):
        a = cfg.start_duration + k * p.T
        ax[2].axvspan(a, a + T1, color="0.9", lw=0)
    ax[2].set_ylabel("lateral [mm]")
    ax[2].set_xlabel("time [s]")
    ax[2].legend(loc="upper left")
    ax[0].set_title(
        f"Gait parameters on one walk: T={p.T} s, H={1e3 * p.H:.0f} mm, Z1={1e3 * p.Z1:.0f} mm, "
        f"Z2={1e3 * p.Z2:.0f} mm (hip-ankle height), Y={1e3 * p.Y:.0f} mm, Y1={1e3 * p.Y1:.0f} mm",
        fontsize=9,
    )
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
