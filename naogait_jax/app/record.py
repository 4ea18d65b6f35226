"""What a run has produced (RunRecord), its wall-time stages, and its checkpoints."""

from __future__ import annotations

import contextlib
import dataclasses
import datetime as _dt
import json
import os
import signal
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from naogait_jax.app.settings import PROG, RESOLVED, RunSettings, UsageError

CHECKPOINT_FORMAT = 1
TIMINGS: dict[str, float] = {}
"""Wall time of each stage of the last run in this process [s] (saved in run_info.json)."""


@contextlib.contextmanager
def timed(stage: str):
    t = time.perf_counter()
    try:
        yield
    finally:
        TIMINGS[stage] = TIMINGS.get(stage, 0.0) + time.perf_counter() - t


def _in_gc_callback(frame) -> bool:
    """Whether ``frame`` runs inside a garbage-collector callback (JAX registers one), where an
    exception cannot propagate."""
    while frame is not None:
        if frame.f_code.co_name == "_xla_gc_callback":
            return True
        frame = frame.f_back
    return False


@contextlib.contextmanager
def interrupts_deferred(second_interrupts: bool = False):
    """Hold SIGINT/SIGTERM back for the block (a record update that must not be torn, or a
    whole chunk), then raise KeyboardInterrupt if one came. second_interrupts: a second signal
    raises at once (a user who presses Ctrl-C twice does not wait for a long chunk). A no-op
    outside the main thread."""
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught: list[int] = []

    def handler(signum, frame):
        if second_interrupts and caught and _in_gc_callback(frame):
            # Raised here, the interrupt would be swallowed by the garbage collector (which
            # prints "Exception ignored ... KeyboardInterrupt"): deliver it again just after.
            threading.Timer(0.01, os.kill, (os.getpid(), signum)).start()
            return
        caught.append(signum)
        if second_interrupts and len(caught) > 1:
            raise KeyboardInterrupt

    sigs = [signal.SIGINT, signal.SIGTERM]
    old = {sig: signal.signal(sig, handler) for sig in sigs}
    try:
        yield
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)
    if caught:
        raise KeyboardInterrupt


# ----------------------------------------------------------------------------- run state


@dataclasses.dataclass
class RunRecord:
    """What a run has produced so far (host side); checkpointed as a whole."""

    state: Any = None  # NSGA2State (GA algorithms) after the last finished chunk
    ref_point: np.ndarray | None = None
    history: dict[str, list] = dataclasses.field(default_factory=dict)
    refine_history: dict[str, list] = dataclasses.field(default_factory=dict)
    extra_evals: int = 0  # refinement evaluations (forward + gradient) so far
    elapsed: float = 0.0  # wall time of earlier sessions [s]
    n_devices: int = 1  # devices the population was spread over in this session
    refined: bool = False  # nsga2+refine: the final refinement is done (state is refined)
    chunk: int = 1
    es_result: Any = None
    status: str = "running"

    @property
    def generation(self) -> int:
        """Generations done (GA: the state's counter; a baseline: its history's length)."""
        if self.state is not None:
            return int(self.state.generation)
        return len(self.history.get("generation", []))


_HIST_KEYS = (
    "generation",
    "n_evals",
    "hypervolume",
    "feasible_fraction",
    "best",
    "elapsed_s",
    "min_violation",
)
_REFINE_KEYS = (
    "generation",
    "n_refined",
    "hypervolume_before",
    "hypervolume_after",
    "mean_improvement",
    "n_evals_fn",
    "n_evals_grad",
)


def append_row(hist: dict[str, list], **row: Any) -> None:
    for k, v in row.items():
        hist.setdefault(k, []).append(v)


def history_arrays(hist: dict[str, list]) -> dict[str, np.ndarray]:
    out = {k: np.asarray(v) for k, v in hist.items()}
    if "best" in out:
        out["best"] = out["best"].reshape(-1, 3)
    return out


def save_checkpoint(out: Path, settings: RunSettings, rec: RunRecord) -> None:
    from naogait_jax.app import io
    from naogait_jax.sharding import to_host

    arrays: dict[str, np.ndarray] = {}
    for name, value in zip(rec.state._fields, to_host(tuple(rec.state)), strict=True):
        arrays[f"state_{name}"] = value
    arrays["ref_point"] = np.asarray(rec.ref_point, np.float64)
    for k, v in history_arrays(rec.history).items():
        arrays[f"hist_{k}"] = v
    for k, v in history_arrays(rec.refine_history).items():
        arrays[f"refine_{k}"] = v
    meta = {
        "format": CHECKPOINT_FORMAT,
        "settings": settings.to_dict(),
        "generation": rec.generation,
        "extra_evals": rec.extra_evals,
        "elapsed_s": rec.elapsed,
        "refined": rec.refined,
        "chunk": rec.chunk,
        "saved_at": _dt.datetime.now().isoformat(timespec="seconds"),
    }
    io.save_checkpoint(out / io.CHECKPOINT_FILE, arrays, meta)


def load_checkpoint(out: Path, settings: RunSettings) -> RunRecord:
    """The RunRecord to resume ``out`` from: its checkpoint.npz, or, where that one is missing
    or damaged, the previous one (checkpoint.prev.npz), saying so on stderr. UsageError naming
    the files when neither is a whole checkpoint, or when the checkpoint's settings differ."""
    from naogait_jax.app import io

    reasons = []
    for name in (io.CHECKPOINT_FILE, io.CHECKPOINT_PREV_FILE):
        path = out / name
        if not path.exists():
            reasons.append(f"{str(path)!r} is missing")
            continue
        try:
            rec = _read_checkpoint(path, settings)
        except io.CheckpointError as e:
            reasons.append(f"{str(path)!r} is {e}")
            continue
        if reasons:
            print(
                f"[{PROG}] {reasons[0]}: resuming from the previous checkpoint "
                f"{str(path)!r} at generation {rec.generation}",
                file=sys.stderr,
            )
        return rec
    raise UsageError(f"cannot resume: {'; '.join(reasons)} (use --force to start again)")


def _read_checkpoint(path: Path, settings: RunSettings) -> RunRecord:
    """One checkpoint file's RunRecord; io.CheckpointError if the file is not a whole one."""
    import jax.numpy as jnp

    from naogait_jax.app import io
    from naogait_jax.optim.nsga2 import NSGA2State

    arrays, meta = io.load_checkpoint(path)
    keys = [f"state_{n}" for n in NSGA2State._fields] + ["ref_point"]
    missing = [k for k in keys if k not in arrays]
    missing += [k for k in ("settings", "extra_evals", "elapsed_s", "refined", "chunk")
                if k not in meta]  # fmt: skip
    if missing:
        raise io.CheckpointError(f"incomplete (no {', '.join(missing)})")
    saved = dict(meta.get("settings", {}))
    now = settings.to_dict()
    for d in (saved, now):  # generations may grow; "resolved" is derived (older runs lack it)
        d.pop("generations", None)
        d.pop(RESOLVED, None)
    if json.dumps(saved, sort_keys=True) != json.dumps(io.to_jsonable(now), sort_keys=True):
        raise UsageError(
            f"the checkpoint {str(path)!r} was made with other settings than its "
            "config.json; start a new run instead"
        )
    if meta.get("generation", 0) > settings.generations:
        raise UsageError(
            f"the checkpoint is at generation {meta['generation']}, past --gens "
            f"{settings.generations}"
        )
    dt = jnp.result_type(float)
    fields = {}
    for name in NSGA2State._fields:
        a = arrays[f"state_{name}"]
        fields[name] = jnp.asarray(a, dt if np.issubdtype(a.dtype, np.floating) else a.dtype)
    rec = RunRecord(
        state=NSGA2State(**fields),
        ref_point=arrays["ref_point"],
        extra_evals=int(meta["extra_evals"]),
        elapsed=float(meta["elapsed_s"]),
        refined=bool(meta["refined"]),
        chunk=int(meta["chunk"]),
    )
    for k in _HIST_KEYS:
        if f"hist_{k}" in arrays:
            rec.history[k] = list(arrays[f"hist_{k}"])
    for k in _REFINE_KEYS:
        if f"refine_{k}" in arrays:
            rec.refine_history[k] = list(arrays[f"refine_{k}"])
    return rec
