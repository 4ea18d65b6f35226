"""The README's library snippet runs as written."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

README = Path(__file__).resolve().parents[1] / "README.md"


def _snippet() -> str:
    (code,) = re.findall(r"## Using the library\n\n```python\n(.*?)```", README.read_text(), re.S)
    return code


@pytest.mark.slow  # plans, scores and simulates: the pipeline's compiles
def test_readme_library_snippet_runs():
    env: dict = {}
    exec(compile(_snippet(), str(README), "exec"), env)
    np.testing.assert_allclose(np.asarray(env["q"]), np.asarray(env["q6"]), atol=1e-5)
    assert env["ev"].objectives.shape == (2, 3) and env["dS"].shape == (6,)
    assert env["m"].walks.shape == (1,) and env["r"].shape == (1,)
