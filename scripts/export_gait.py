#!/usr/bin/env python
"""Export any gait of a results folder: python scripts/export_gait.py RUN_DIR --fastest.

One of --row N, --speed V, --fastest, --most-robust or --table; writes RUN_DIR/gaits/row_N/
(planned angles and servo commands, CSV and NAOqi JSON, and gait.json) and with --table
RUN_DIR/gaits/gait_table.csv (see naogait_jax.app.export). Exit status 2 with a one-line
message on bad arguments, an unusable folder or, for a selector, no gait that walks.
"""

from __future__ import annotations

import sys

if __name__ == "__main__":
    from naogait_jax.app.export import main

    sys.exit(main())
