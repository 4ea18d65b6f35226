"""Shared timing helper for the project's benchmarks.

Conventions every benchmark follows:

* JAX code is compiled ahead of time (``jax.jit(f).lower(*args).compile()``) and the compile
  time is reported on its own, never mixed into run times.
* Each measured call is warmed up first, then repeated; results are blocked on with
  ``jax.block_until_ready`` so asynchronous dispatch is not mistaken for speed; the median is
  the headline figure (min and all samples are kept).
* Every record carries the environment (device kind, jax/jaxlib/numpy/python versions, CPU) and
  is written to ``benchmarks/results/<name>.json`` atomically (temporary file, then
  ``os.replace``), so a crashed run never leaves a half-written record.

Usage::

    from _timing import aot_compile, measure, environment, print_environment, write_record
    compiled, compile_s = aot_compile(step, x0)
    t = measure(lambda i: compiled(x0), warmup=2, repeat=10)
    write_record("mybench", {"env": environment(), "step": {"compile_s": compile_s, **t.as_dict()}})
"""

from __future__ import annotations

import json
import os
import platform
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

import jax
import numpy as np

from naogait_jax import xla_options

RESULTS_DIR = Path(__file__).resolve().parent / "results"


class Timing(NamedTuple):
    """Wall-clock samples of one measured call, in seconds."""

    median_s: float
    min_s: float
    samples_s: list[float]
    warmup: int
    repeat: int

    def as_dict(self) -> dict[str, Any]:
        return self._asdict()


def _cpu_model() -> str:
    """The CPU's name, with its family, model and widest vector ISA where /proc/cpuinfo gives
    them: virtual machines often name only the vendor ("AMD EPYC"), and the generation sets the
    float32 peak that BENCHMARKS.md divides by."""
    fields: dict[str, str] = {}
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if not line.strip():
                    break  # the first processor's block is enough
                key, _, value = line.partition(":")
                fields[key.strip()] = value.strip()
    except OSError:
        pass
    name = fields.get("model name") or platform.processor() or platform.machine()
    flags = set((fields.get("flags") or fields.get("Features", "")).split())  # x86 or Arm
    simd = next((f for f in ("avx512f", "avx2", "avx", "sse4_2", "asimd") if f in flags), None)
    detail = [simd] if simd else []
    if "cpu family" in fields:
        detail.insert(0, f"family {fields['cpu family']}, model {fields.get('model', '?')}")
    return f"{name} ({'; '.join(detail)})" if detail else name


def environment() -> dict[str, Any]:
    """Versions and hardware this process runs on."""
    import jaxlib

    dev = jax.devices()[0]
    return {
        "platform": dev.platform,
        "device_kind": dev.device_kind,
        "device_count": jax.device_count(),
        "jax": jax.__version__,
        "jaxlib": jaxlib.__version__,
        "numpy": np.__version__,
        "python": platform.python_version(),
        "cpu": _cpu_model(),
        "cpu_count": os.cpu_count(),
        "x64": bool(jax.config.jax_enable_x64),
        "argv": sys.argv,
        "time_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }


def print_environment(env: dict[str, Any] | None = None) -> dict[str, Any]:
    """Print the environment block at the top of a benchmark's output; returns it."""
    env = environment() if env is None else env
    print(
        f"device: {env['device_kind']} ({env['platform']} x{env['device_count']}) | "
        f"jax {env['jax']} jaxlib {env['jaxlib']} numpy {env['numpy']} "
        f"python {env['python']} | cpu: {env['cpu']}, {env['cpu_count']} cores"
    )
    return env


def aot_compile(
    fn: Callable, *args: Any, library_options: bool = True, **jit_kwargs: Any
) -> tuple[Any, float]:
    """Compile ``fn`` for ``args`` ahead of time, as the library compiles its programs.

    Args:
      fn: the function (already closed over its static values, or pass ``static_argnums`` etc.
        in ``jit_kwargs``; the compiled object then takes only the non-static arguments).
      args: example arguments (shapes and dtypes matter, values do not).
      library_options: compile with the library's XLA options (``naogait_jax.xla_options``),
        as its own top-level programs are; False: XLA's defaults (as ``sim.mjx``'s MJX
        rollouts are).
    Returns:
      ``(compiled, seconds spent lowering and compiling)``.
    """
    t0 = time.perf_counter()
    jit = xla_options.jit if library_options else jax.jit
    compiled = jit(fn, **jit_kwargs).lower(*args).compile()
    return compiled, time.perf_counter() - t0


def measure(call: Callable[[int], Any], *, warmup: int = 1, repeat: int = 5) -> Timing:
    """Time ``call(i)`` (``i`` = 0, 1, ... counts warm-up calls first), blocking on its result.

    Args:
      call: receives the call index (to vary a seed, say) and returns what it computed.
      warmup: untimed calls first. repeat: timed calls.
    Returns:
      :class:`Timing` of the ``repeat`` timed calls.
    """
    if repeat < 1:
        raise ValueError("repeat must be >= 1")
    for i in range(warmup):
        jax.block_until_ready(call(i))
    samples = []
    for i in range(warmup, warmup + repeat):
        t0 = time.perf_counter()
        jax.block_until_ready(call(i))
        samples.append(time.perf_counter() - t0)
    return Timing(statistics.median(samples), min(samples), samples, warmup, repeat)


def xla_cost(stage: Any) -> dict[str, float]:
    """XLA's cost analysis of a lowered or compiled program: flops, transcendentals and bytes
    accessed (0 where a backend counts nothing; a loop's body is counted once)."""
    ca = stage.cost_analysis()
    ca = (ca[0] if isinstance(ca, list) else ca) or {}
    return {
        "flops": float(ca.get("flops", 0.0)),
        "transcendentals": float(ca.get("transcendentals", 0.0)),
        "bytes": float(ca.get("bytes accessed", 0.0)),
    }


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray | jax.Array):
        return _jsonable(np.asarray(x).tolist())
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, float) and not np.isfinite(x):
        return str(x)  # JSON has no inf/nan
    return x


def write_record(name: str, record: dict[str, Any], results_dir: Path | None = None) -> Path:
    """Write ``record`` as ``<results_dir>/<name>.json`` atomically; returns the path."""
    out_dir = RESULTS_DIR if results_dir is None else Path(results_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / f"{name}.json"
    fd, tmp = tempfile.mkstemp(prefix=f".{name}.", suffix=".tmp", dir=out_dir)
    try:
        with os.fdopen(fd, "w") as f:
            json.dump(_jsonable(record), f, indent=2)
            f.write("\n")
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path
