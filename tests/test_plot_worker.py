"""The plot worker: figures drawn in a second process, and drawn here whenever it cannot."""

import subprocess
import sys

import numpy as np
import pytest

from naogait_jax import plot_worker, plots
from naogait_jax.robot import JOINT_LIMITS, JOINTS

T = np.linspace(0.0, 1.0, 101)
Q = np.zeros((101, 12))


@pytest.fixture(autouse=True)
def _no_worker_left():
    yield
    plot_worker._stop()


def _joints_job(path):
    return ("plot_joints", (path, T, Q, JOINT_LIMITS, JOINTS), {"title": "test"})


def _recorder(calls, name):
    def record(path, *args, **kwargs):
        calls.append(name)
        path.write_bytes(b"drawn here")

    return record


def test_worker_draws_its_jobs_and_this_process_the_others(tmp_path, monkeypatch) -> None:
    calls = []
    plot_worker.start()
    worker = plot_worker._worker
    assert worker is not None
    # Locally, plot_joints only records: a figure drawn in the worker never calls it.
    monkeypatch.setattr(plots, "plot_joints", _recorder(calls, "joints"))
    monkeypatch.setattr(plots, "plot_local", _recorder(calls, "local"), raising=False)
    there = _joints_job(tmp_path / "joints.png")
    plot_worker.draw([there], [("plot_local", (tmp_path / "local.png",), {})])
    assert calls == ["local"]
    assert (tmp_path / "joints.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"  # the worker's
    assert worker.returncode == 0 and plot_worker._worker is None  # one batch a worker


def test_a_job_the_worker_cannot_draw_is_drawn_here(tmp_path, monkeypatch) -> None:
    calls = []
    # The worker's plots module has no such function: it reports the job undone.
    monkeypatch.setattr(plots, "plot_only_here", _recorder(calls, "only here"), raising=False)
    plot_worker.start()
    plot_worker.draw([("plot_only_here", (tmp_path / "a.png",), {})], [])
    assert calls == ["only here"]
    # Its error reaches the caller as it would without a worker.
    plot_worker.start()
    with pytest.raises(AttributeError, match="plot_nowhere"):
        plot_worker.draw([("plot_nowhere", (tmp_path / "b.png",), {})], [])


def test_without_a_worker_everything_is_drawn_here(tmp_path, monkeypatch) -> None:
    calls = []
    monkeypatch.setattr(plots, "plot_joints", _recorder(calls, "joints"))
    plot_worker.draw([_joints_job(tmp_path / "j.png")], [])
    assert calls == ["joints"]


def test_a_dead_worker_changes_nothing(tmp_path, monkeypatch) -> None:
    calls = []
    monkeypatch.setattr(plots, "plot_joints", _recorder(calls, "joints"))
    plot_worker.start()
    plot_worker._worker.kill()
    plot_worker._worker.wait()
    plot_worker.draw([_joints_job(tmp_path / "j.png")], [])
    assert calls == ["joints"]


def test_the_worker_loads_no_jax() -> None:
    """It imports the plots without the package's __init__, and ends at end of input."""
    code = (
        "import runpy, sys; "
        f"runpy.run_path({plot_worker.__file__!r}, run_name='__worker__'); "
        "print(sorted(m for m in ('jax', 'matplotlib', 'naogait_jax.plots') if m in sys.modules))"
    )
    r = subprocess.run(
        [sys.executable, "-c", code], stdin=subprocess.DEVNULL, capture_output=True, text=True
    )
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "['matplotlib', 'naogait_jax.plots']"
