"""Populations sharded over several devices: 4 simulated CPU devices, in subprocesses.

The device count is fixed when JAX starts, so the checks run in a child process
(``tests/_sharded_checks.py`` with ``XLA_FLAGS=--xla_force_host_platform_device_count=4``) and
the rest of the suite keeps its one device. Each test asserts on one check's results.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from naogait_jax.sharding import check_divisible

pytestmark = pytest.mark.slow  # every check runs in subprocesses over several XLA devices

ROOT = Path(__file__).resolve().parents[1]
CHECKS = Path(__file__).resolve().parent / "_sharded_checks.py"
SCRIPT = ROOT / "scripts" / "run_ga.py"
N_DEV = 4
ONE_DEVICE_FLAG = "--xla_force_host_platform_device_count"

# Sharded vs one device on the same gaits: the scores are the same function of each row; only
# the batch a device vectorises over differs, so at most float32 rounding may differ.
EVAL_RTOL = 1e-5
REFINE_ATOL = 1e-6


def _env(n_dev: int = N_DEV) -> dict[str, str]:
    flags = [f for f in os.environ.get("XLA_FLAGS", "").split() if ONE_DEVICE_FLAG not in f]
    env = dict(os.environ, XLA_FLAGS=" ".join([*flags, f"{ONE_DEVICE_FLAG}={n_dev}"]))
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")])
    env["JAX_PLATFORMS"] = "cpu"
    return env


@pytest.fixture(scope="module")
def results() -> dict:
    names = ["placement", "evaluate", "nsga2", "loop", "refine", "simulate"]
    r = subprocess.run(
        [sys.executable, str(CHECKS), *names],
        capture_output=True,
        text=True,
        env=_env(),
        cwd=ROOT,
        timeout=900,
    )
    assert r.returncode == 0, r.stderr[-4000:]
    return json.loads(r.stdout.strip().splitlines()[-1])


def _spread_over_all(spread: dict) -> None:
    assert spread == {"n_devices": N_DEV, "n_blocks": N_DEV}, spread


def test_divisibility_message() -> None:
    check_divisible(100, 4)
    with pytest.raises(ValueError, match=r"102 does not divide evenly over 4 devices.*100 or 104"):
        check_divisible(102, 4)
    with pytest.raises(ValueError, match=r"e\.g\. 8\)"):
        check_divisible(3, 8)


def test_shard_population_places_rows_on_every_device(results) -> None:
    r = results["placement"]
    _spread_over_all(r["spread"])
    assert r["found"]
    assert "10 does not divide evenly over 4 devices" in r["error"]
    assert "8 or 12" in r["error"]


def test_evaluate_sharded_equals_one_device(results) -> None:
    r = results["evaluate"]
    assert r["objectives_rel"] <= EVAL_RTOL
    assert r["violation_abs"] <= 1e-6
    _spread_over_all(r["spread"])  # the scores stay where the gaits are


def test_nsga2_sharded_equals_one_device(results) -> None:
    """TNK with the seed preset: 95 children a generation padded to 96 for 4 devices; the
    padding never reaches selection, so the whole run is bitwise the one-device run."""
    r = results["nsga2"]
    assert all(r["same"].values()), r["same"]
    assert r["hv_same"]
    _spread_over_all(r["spread"])
    assert "102 does not divide evenly over 4 devices" in r["error"]


def test_generation_loop_stays_on_the_devices(results) -> None:
    """A chunk of generations runs with host transfers disallowed, its compiled program holds
    the collectives of the sort, and no host callback; the population stays spread."""
    r = results["loop"]
    assert r["generation"] == 10
    assert r["collectives"] > 0
    assert r["host_calls"] == 0
    _spread_over_all(r["spread"])


def test_refine_sharded_equals_one_device(results) -> None:
    r = results["refine"]
    assert r["X_abs"] <= REFINE_ATOL and r["F_abs"] <= REFINE_ATOL
    _spread_over_all(r["spread"])


def test_simulate_sharded_mjx_agrees_with_native(results) -> None:
    """Gaits sharded over 4 devices, rolled out by MJX, against native MuJoCo (float64); the
    tolerances of tests/test_sim.py's one-device MJX-vs-native comparison."""
    r = {k: np.asarray(v) for k, v in results["simulate"].items()}
    np.testing.assert_array_equal(r["fell"][0], r["fell"][1])
    np.testing.assert_array_equal(r["flagged"][0], r["flagged"][1])
    walking = [0, 1, 2]  # the fourth gait is impossible (flagged): no agreement is expected
    np.testing.assert_allclose(r["joint_rmse"][1, walking], r["joint_rmse"][0, walking], atol=2e-3)
    np.testing.assert_allclose(r["slip"][1, walking], r["slip"][0, walking], atol=3e-3)
    np.testing.assert_allclose(r["energy"][1, walking], r["energy"][0, walking], rtol=0.05)
    np.testing.assert_allclose(
        r["peak_torque_ratio"][1, walking], r["peak_torque_ratio"][0, walking], rtol=0.05
    )
    assert r["joint_rmse"][1, 1] == r["joint_rmse"][1, 2]  # the same gait on two devices


def _run_ga(args: list[str], n_dev: int = N_DEV, timeout: int = 900):
    return subprocess.run(
        [sys.executable, str(SCRIPT), *args],
        capture_output=True,
        text=True,
        env=_env(n_dev),
        cwd=ROOT,
        timeout=timeout,
    )


def test_cli_devices_bad_values(tmp_path) -> None:
    r = _run_ga(["--pop", "10", "--gens", "1", "--devices", "4", "--out", str(tmp_path / "a")])
    assert r.returncode == 2
    assert "--devices 4" in r.stderr and "10 does not divide evenly" in r.stderr
    r = _run_ga(["--pop", "8", "--gens", "1", "--devices", "9", "--out", str(tmp_path / "b")])
    assert r.returncode == 2 and "there are 4 CPU device(s)" in r.stderr
    r = _run_ga(["--pop", "8", "--coordinator", "localhost:1", "--out", str(tmp_path / "c")])
    assert r.returncode == 2 and "need --distributed" in r.stderr
    assert "Traceback" not in r.stderr


def test_cli_devices_splits_the_cpu() -> None:
    """Without $XLA_FLAGS, --devices N makes the host N CPU devices before JAX starts."""
    env = _env()
    env["XLA_FLAGS"] = " ".join(f for f in env["XLA_FLAGS"].split() if ONE_DEVICE_FLAG not in f)
    code = (
        "import jax; from naogait_jax.app import devices; devices.split_host(3); "
        "print(len(jax.devices()), jax.devices()[0].platform)"
    )
    r = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=ROOT, timeout=300
    )
    assert r.returncode == 0, r.stderr[-3000:]
    assert r.stdout.split() == ["3", "cpu"]


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


def test_cli_distributed_two_processes(tmp_path) -> None:
    """--distributed: two processes of 2 CPU devices each (gloo collectives), one population
    over all 4; process 0 writes the results folder, process 1 nothing there."""
    out = tmp_path / "run"
    coord = f"localhost:{_free_port()}"
    args = ["--pop", "8", "--gens", "2", "--out", str(out), "--no-plots", "--quiet"]
    # JAX waits 2 min (default) for the other process's CPU topology; a loaded 2-core CI host
    # has missed that, so allow 6.
    env = dict(
        _env(2),
        JAX_CPU_GET_LOCAL_TOPOLOGY_TIMEOUT_MINUTES="6",
        JAX_CPU_GET_GLOBAL_TOPOLOGY_TIMEOUT_MINUTES="8",
    )
    procs = [
        subprocess.Popen(
            [
                sys.executable,
                str(SCRIPT),
                *args,
                "--distributed",
                "--coordinator",
                coord,
                "--num-processes",
                "2",
                "--process-id",
                str(i),
            ],  # fmt: skip
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
            cwd=ROOT,
        )
        for i in range(2)
    ]
    results = [p.communicate(timeout=900) for p in procs]
    # The first lines too: when one process fails early, the end of both logs is only the
    # shutdown barrier's timeout.
    clip = lambda e: e if len(e) <= 4000 else f"{e[:2000]}\n[...]\n{e[-2000:]}"
    errs = "\n".join(
        f"process {i}: rc {p.returncode}\n{clip(e)}"
        for i, (p, (_, e)) in enumerate(zip(procs, results, strict=True))
    )
    assert all(p.returncode == 0 for p in procs), errs
    info = json.loads((out / "run_info.json").read_text())
    assert info["devices"] == 4 and info["status"] == "complete"
    assert (out / "pareto.csv").exists()
    assert not list(tmp_path.glob("naogait_process*"))
