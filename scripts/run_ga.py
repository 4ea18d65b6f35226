#!/usr/bin/env python
"""Optimise NAO gaits from the command line: a thin wrapper of `naogait_jax.app.cli.main`.

python scripts/run_ga.py --pop 100            # the seed's preset, results in runs/<time>/
python scripts/run_ga.py --help
"""

import sys

from naogait_jax.app.cli import main

if __name__ == "__main__":
    sys.exit(main())
