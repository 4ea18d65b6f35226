"""The package as a user installs it: a wheel, imported from another folder, simulates."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# Run from a folder outside the source tree, with only the wheel's files on the path first.
CHECK = """
import sys, numpy as np
import naogait_jax as ng
from naogait_jax.sim import model
assert ng.__file__.startswith(sys.argv[1]), ng.__file__  # the wheel's copy, not the source's
assert not model.DEFAULT_MODEL_PATH.is_file()  # no models/ folder beside an installed package
x = np.array([0.9, 0.0931, 0.0, 0.1801, 0.0599, -0.0202])  # a gait of the default front
m = ng.simulate(ng.GaitParams(*x[:, None]), steady_steps=2, backend="native")
assert m.walks.all(), m
print("walks", float(m.forward_speed[0]))
"""


@pytest.mark.slow
def test_a_wheel_installed_elsewhere_simulates(tmp_path):
    wheels, site, work = tmp_path / "wheels", tmp_path / "site", tmp_path / "work"
    work.mkdir()
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check", "-q"]
    build = [*pip, "wheel", "--no-deps", "--no-build-isolation", "-w", str(wheels), str(ROOT)]
    r = subprocess.run(build, capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    (wheel,) = wheels.glob("naogait_jax-*.whl")
    r = subprocess.run([*pip, "install", "--no-deps", "--target", str(site), str(wheel)],
                       capture_output=True, text=True, timeout=600)  # fmt: skip
    assert r.returncode == 0, r.stderr[-3000:]
    env = {k: v for k, v in os.environ.items() if k not in ("NAOGAIT_MODEL", "PYTHONPATH")}
    env["PYTHONPATH"] = str(site)
    r = subprocess.run([sys.executable, "-c", CHECK, str(site)], capture_output=True, text=True,
                       timeout=900, cwd=work, env=env)  # fmt: skip
    assert r.returncode == 0, r.stderr[-3000:]
    assert r.stdout.startswith("walks"), r.stdout
