#!/usr/bin/env python
"""Verify a results folder in MuJoCo: python scripts/verify.py RESULTS_DIR [options].

Simulates the folder's Pareto set, its representative gait (best_gait.json) and the seed's
Table 5 gait; writes verify.csv, verify.json, plots/verify_*.png and a video of the
representative gait into the folder (see naogait_jax.app.verify). Exit status 2 with a one-line
message on bad arguments or an unusable folder.
"""

from __future__ import annotations

import os
import sys

os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering; must precede importing mujoco


def main(argv: list[str] | None = None) -> int:
    from naogait_jax.app.verify import main as verify_main

    return verify_main(argv)


if __name__ == "__main__":
    sys.exit(main())
