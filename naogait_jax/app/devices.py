"""JAX set-up of a run: float64, the compilation cache, host devices, distributed runs and
the devices a population is spread over."""

from __future__ import annotations

import argparse
import os
from pathlib import Path
from typing import Any

from naogait_jax.app.settings import UsageError

CACHE_ENV_VAR = "NAOGAIT_JAX_CACHE_DIR"
DEFAULT_CACHE_DIR = "~/.cache/naogait_jax/jax"


# ----------------------------------------------------------------------------- JAX set-up


def setup_jax(x64: bool) -> str | None:
    """float64 if asked; the persistent compilation cache (``$NAOGAIT_JAX_CACHE_DIR``, default
    ~/.cache/naogait_jax/jax; "off" disables it). Returns the cache folder in use."""
    import jax

    jax.config.update("jax_enable_x64", bool(x64))
    where = os.environ.get(CACHE_ENV_VAR, DEFAULT_CACHE_DIR)
    if where.strip().lower() in ("", "0", "off", "none", "false"):
        return None
    path = Path(where).expanduser()
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None  # a cache is an optimisation: run without it
    jax.config.update("jax_compilation_cache_dir", str(path))
    # Cache everything that takes noticeable time: the gait programs take tens of seconds.
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.2)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return str(path)


HOST_DEVICES_FLAG = "--xla_force_host_platform_device_count"


def split_host(n: int) -> None:
    """Make the host CPU ``n`` XLA devices (unless $XLA_FLAGS already sets a count).

    An XLA CPU device computes on one core; as ``n`` devices, ``n`` cores each score their share
    of a sharded population (``--devices N`` on a machine without accelerators). Takes effect
    only before JAX starts its CPU backend, so the CLI calls it before anything else; on a GPU
    machine it changes nothing that runs there.
    """
    flags = os.environ.get("XLA_FLAGS", "")
    if HOST_DEVICES_FLAG not in flags and n > 1:
        os.environ["XLA_FLAGS"] = f"{flags} {HOST_DEVICES_FLAG}={n}".strip()


DISTRIBUTED_ENV = ("JAX_COORDINATOR_ADDRESS", "JAX_NUM_PROCESSES", "JAX_PROCESS_ID")


def init_distributed(args: argparse.Namespace) -> None:
    """``jax.distributed.initialize`` for --distributed (flags, else environment, else the
    cluster's auto-detection); a bad or missing setting is a UsageError."""
    given = [args.coordinator, args.num_processes, args.process_id]
    if not args.distributed:
        if any(v is not None for v in given):
            raise UsageError("--coordinator, --num-processes and --process-id need --distributed")
        return
    import jax

    env = [os.environ.get(k) for k in DISTRIBUTED_ENV]
    values = [g if g is not None else e for g, e in zip(given, env, strict=True)]
    kwargs: dict[str, Any] = {}
    if any(v is not None for v in values):
        if any(v is None for v in values):
            raise UsageError(
                "--distributed needs all of --coordinator, --num-processes and --process-id "
                f"(or ${', $'.join(DISTRIBUTED_ENV)}), or none of them on a SLURM/MPI cluster"
            )
        try:
            n, i = int(values[1]), int(values[2])
        except ValueError:
            raise UsageError(f"bad process count or id: {values[1]!r}, {values[2]!r}") from None
        if not 0 <= i < n:
            raise UsageError(f"the process id must be in 0..{n - 1}, got {i}")
        kwargs = dict(coordinator_address=str(values[0]), num_processes=n, process_id=i)
    try:
        jax.distributed.initialize(**kwargs)
    except (RuntimeError, ValueError) as e:
        raise UsageError(f"--distributed: {e}") from None


def choose_devices(requested: int | None, pop_size: int) -> tuple[list, str | None]:
    """The devices to spread the population over, and a note when not all are used.

    Without --devices: all devices (every process's, in a distributed run) if the population
    divides evenly over them, else the largest count that it divides over (one host only).
    """
    import jax

    from naogait_jax import sharding as shd

    avail = jax.devices()
    where = f"{len(avail)} {avail[0].platform.upper()} device(s)"
    if requested is not None:
        if requested > len(avail):
            raise UsageError(f"--devices {requested}: there are {where}")
        try:
            shd.check_divisible(pop_size, requested)
        except ValueError as e:
            raise UsageError(f"--devices {requested}: {e}") from None
        if jax.process_count() > 1 and requested != len(avail):
            raise UsageError(f"a distributed run uses every device: --devices {len(avail)}")
        cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
        if avail[0].platform == "cpu" and cores and requested > cores:
            # Each CPU device computes on a core of its own: more devices than cores only adds
            # the sharding's communication (4 on 2 cores ran 3.3x slower than 1).
            return list(avail[:requested]), (
                f"--devices {requested} on {cores} CPU cores: more devices than cores runs "
                f"slower, not faster; use --devices {cores} or fewer"
            )
        return list(avail[:requested]), None
    if jax.process_count() > 1:
        try:
            shd.check_divisible(pop_size, len(avail))
        except ValueError as e:
            raise UsageError(f"distributed run over {where}: {e}") from None
        return list(avail), None
    n = max(k for k in range(1, len(avail) + 1) if pop_size % k == 0)
    note = None
    if n < len(avail):
        note = f"using {n} of {where}: the population of {pop_size} divides evenly over {n}"
    return list(avail[:n]), note


def place_state(state, devices: list | None):
    """An NSGA2State (e.g. a loaded checkpoint) with its population sharded over ``devices``."""
    from naogait_jax import sharding as shd

    if devices is None or len(devices) < 2:
        return state
    rows = ("X", "F", "violation", "rank", "crowding")
    placed = shd.shard_population({k: getattr(state, k) for k in rows}, devices)
    return state._replace(**placed)
