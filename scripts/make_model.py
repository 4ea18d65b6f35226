"""Write models/nao_lower.xml from naogait_jax.gait.robot (with --check: test that it is current).

Usage:
  python scripts/make_model.py            # (re)write the model file
  python scripts/make_model.py --check    # exit 1 if the committed file differs from the generator
  python scripts/make_model.py -o PATH    # write elsewhere
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from naogait_jax.sim.model import DEFAULT_MODEL_PATH, mjcf_text


def main(argv: list[str] | None = None) -> int:
    """Parse arguments, then write or check the model file; returns the exit status."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-o", "--output", type=Path, default=DEFAULT_MODEL_PATH)
    parser.add_argument(
        "--check", action="store_true", help="exit 1 if the file is missing or out of date"
    )
    args = parser.parse_args(argv)
    text = mjcf_text()
    if args.check:
        current = args.output.read_text() if args.output.is_file() else None
        if current != text:
            print(
                f"{args.output} is out of date: run python scripts/make_model.py", file=sys.stderr
            )
            return 1
        print(f"{args.output} is up to date")
        return 0
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(text)
    print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
