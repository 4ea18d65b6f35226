"""A second process that draws some of a run's figures while this one draws the others.

matplotlib draws on one core, and a run's five figures take about 5 s on the 2-core machines
measured, at the end of the run, when nothing else is left to do. ``start`` launches the worker
early (it imports matplotlib while the generations run); ``draw`` then hands it a list of
figures, draws the rest here, and waits. The worker imports ``naogait_jax.plots`` without the
package's ``__init__`` (which loads JAX: a second and hundreds of MB it does not need).

Nothing depends on the worker: a figure it could not draw (it failed to start, died, timed out
or raised) is drawn again here, so errors reach the caller as they would without it.
"""

from __future__ import annotations

import atexit
import pickle
import subprocess
import sys
from pathlib import Path

# (name of a naogait_jax.plots function, args, kwargs)
Job = tuple[str, tuple, dict]

_PACKAGE_DIR = Path(__file__).resolve().parent
_TIMEOUT_S = 300.0  # a worker this late is stuck: its figures are drawn here instead
_worker: subprocess.Popen | None = None


def start() -> None:
    """Launch the worker (once; a no-op if one is waiting). It waits for ``draw``'s jobs on
    its stdin and exits at end of file, so it ends with this process at the latest."""
    global _worker
    if _worker is not None:
        return
    code = f"import runpy; runpy.run_path({str(Path(__file__))!r}, run_name='__worker__')"
    try:
        _worker = subprocess.Popen(
            [sys.executable, "-c", code],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,  # a figure that fails there is drawn (and fails) here
        )
    except OSError:  # no second process: everything is drawn here
        _worker = None


def _stop() -> None:
    global _worker
    w, _worker = _worker, None
    if w is not None and w.poll() is None:
        w.kill()
        w.wait()


atexit.register(_stop)  # a worker left waiting (a run that ended before its figures)


def draw(remote: list[Job], local: list[Job]) -> None:
    """Draw every job: ``remote`` in the worker (if one was started), ``local`` here meanwhile;
    a remote job the worker did not finish is drawn here after the local ones."""
    global _worker
    from naogait_jax import plots

    w, _worker = _worker, None  # one batch a worker: a later call draws everything here
    sent = False
    try:
        if w is not None and w.poll() is None and remote:
            pipe, w.stdin = w.stdin, None  # closed here: communicate() must not flush it
            try:
                with pipe:
                    pickle.dump(remote, pipe)
                sent = True
            except (OSError, pickle.PicklingError):
                pass
        for name, args, kwargs in local + ([] if sent else remote):
            getattr(plots, name)(*args, **kwargs)
        done = []
        if sent:
            try:
                out, _ = w.communicate(timeout=_TIMEOUT_S)
                done = list(pickle.loads(out))
            except Exception:  # timed out, died, or wrote nothing readable
                done = []
    finally:
        if w is not None and w.poll() is None:
            w.kill()
            w.wait()
    if sent:
        flags = (done + [False] * len(remote))[: len(remote)]
        for (name, args, kwargs), ok in zip(remote, flags, strict=True):
            if ok is not True:
                getattr(plots, name)(*args, **kwargs)


def _serve() -> None:
    """The worker's side: import the plots, read the jobs, draw them, write one flag each."""
    import importlib.machinery
    import types

    pkg = types.ModuleType("naogait_jax")  # the package without its __init__ (no JAX)
    pkg.__path__ = [str(_PACKAGE_DIR)]
    pkg.__spec__ = importlib.machinery.ModuleSpec("naogait_jax", None, is_package=True)
    sys.modules["naogait_jax"] = pkg
    from naogait_jax import plots  # matplotlib loads now, before the jobs come

    try:
        jobs: list[Job] = pickle.load(sys.stdin.buffer)
    except EOFError:  # the run ended without figures
        return
    done: list[bool] = []
    for name, args, kwargs in jobs:
        try:
            getattr(plots, name)(*args, **kwargs)
            done.append(True)
        except Exception:
            done.append(False)
    sys.stdout.buffer.write(pickle.dumps(done))
    sys.stdout.buffer.flush()


if __name__ == "__worker__":
    _serve()
