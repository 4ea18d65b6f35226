#!/usr/bin/env python
"""The walks verdict under model errors: python scripts/sensitivity.py RESULTS_DIR [options].

Simulates Pareto gaits spread over a results folder's front under servo-gain, mass, torso-CoM
and friction errors (see naogait_jax.app.sensitivity) and writes sensitivity.csv / .json there.
"""

from __future__ import annotations

import sys

if __name__ == "__main__":
    from naogait_jax.app.sensitivity import main

    sys.exit(main())
