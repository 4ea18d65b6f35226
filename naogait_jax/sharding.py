"""Populations spread over several devices with JAX's own sharding (one host or many).

A population is an array (or a pytree of arrays, e.g. :class:`~naogait_jax.gait.params.GaitParams`)
whose leading axis indexes individuals. It is sharded along that axis over a 1-D device mesh
with the axis name :data:`AXIS`: each device holds ``N / n_devices`` consecutive rows. Nothing
here is a scheme of our own: a :class:`jax.sharding.NamedSharding` over a
:class:`jax.sharding.Mesh`, ``jax.lax.with_sharding_constraint`` to keep a generation loop's
carry spread, and ``jax.shard_map`` to score each device's rows where they lie (a batch function
scores rows independently, so that needs no communication at all).

Who takes sharded populations: :func:`naogait_jax.gait.objectives.evaluate` (scores stay sharded),
:func:`naogait_jax.optim.nsga2.nsga2` (``devices=``; the state stays sharded through the whole
``lax.scan``), :func:`naogait_jax.optim.refine.refine` and
:func:`naogait_jax.sim.rollout.simulate` (MJX).
Results are the same numbers as on one device.

Sizes: a population must divide evenly over the devices (:func:`shard_population` refuses
otherwise, naming the nearest sizes that do). Offspring batches of NSGA-II that do not divide
(the seed preset makes 95 children of 100 parents) are padded with copies of their first row for
scoring; the copies are dropped before survival, so they never take part in selection.

Multi-host: after ``jax.distributed.initialize`` (the CLI's ``--distributed``), ``jax.devices()``
lists every process's devices and the same code runs on all processes; :func:`to_host` gathers a
sharded result onto every host.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

#: Name of the population axis of the device mesh.
AXIS = "pop"

DevicesLike = int | Sequence[jax.Device] | Mesh | NamedSharding | None


def _device_list(devices: DevicesLike) -> list[jax.Device]:
    if devices is None:
        return list(jax.devices())
    if isinstance(devices, bool):
        raise TypeError("devices must be None, a count, a list of devices or a Mesh")
    if isinstance(devices, int):
        available = jax.devices()
        if not 1 <= devices <= len(available):
            raise ValueError(
                f"devices = {devices}: there are {len(available)} "
                f"{available[0].platform.upper()} device(s)"
            )
        return list(available[:devices])
    if isinstance(devices, NamedSharding):
        devices = devices.mesh
    if isinstance(devices, Mesh):
        return list(devices.devices.flat)
    out = list(devices)
    if not out or not all(isinstance(d, jax.Device) for d in out):
        raise TypeError("devices must be None, a count, a non-empty list of devices or a Mesh")
    return out


def population_mesh(devices: DevicesLike = None) -> Mesh:
    """1-D mesh with axis :data:`AXIS` over ``devices``.

    Args:
      devices: None (every device, all processes), a count (the first ``n`` of
        ``jax.devices()``), a sequence of devices, a Mesh or a NamedSharding (its mesh).
    """
    if isinstance(devices, Mesh) and devices.axis_names == (AXIS,):
        return devices
    return Mesh(np.array(_device_list(devices)), (AXIS,))


def population_sharding(devices: DevicesLike = None) -> NamedSharding:
    """Rows of a population over the devices: ``NamedSharding(mesh, P(AXIS))``."""
    if isinstance(devices, NamedSharding):
        return devices
    return NamedSharding(population_mesh(devices), P(AXIS))


def n_shards(sharding: NamedSharding | None) -> int:
    """Devices a population sharding spreads rows over (1 for None)."""
    return 1 if sharding is None else int(sharding.mesh.devices.size)


def check_divisible(n: int, n_dev: int, what: str = "population size") -> None:
    """Raise a ValueError naming the nearest valid sizes when ``n`` rows do not divide."""
    if n % n_dev:
        lo, hi = (n // n_dev) * n_dev, (n // n_dev + 1) * n_dev
        near = f"{lo} or {hi}" if lo > 0 else f"{hi}"
        raise ValueError(
            f"{what} {n} does not divide evenly over {n_dev} devices; use a multiple of {n_dev} "
            f"(e.g. {near}) or fewer devices"
        )


def _leaves_rows(x: Any) -> int:
    leaves = jax.tree.leaves(x)
    if not leaves:
        raise ValueError("the population has no arrays")
    rows = {np.shape(v)[0] if np.ndim(v) else None for v in leaves}
    if len(rows) != 1 or None in rows:
        raise ValueError(f"every array of a population needs the same leading axis, got {rows}")
    return rows.pop()


def _row_spec(leaf: Any) -> P:
    return P(AXIS, *([None] * (np.ndim(leaf) - 1)))


def rows_sharding(sharding: NamedSharding, ndim: int) -> NamedSharding:
    """Placement of an ``ndim``-D population array on ``sharding``'s mesh: rows split, other
    axes whole; a scalar (``ndim = 0``) is replicated."""
    spec = P(AXIS, *([None] * (ndim - 1))) if ndim else P()
    return NamedSharding(sharding.mesh, spec)


def shard_population(x: Any, devices: DevicesLike = None) -> Any:
    """Place a population along its first axis over a 1-D mesh of ``devices``.

    Args:
      x: an (N, ...) array or a pytree of arrays sharing the leading axis N (e.g. GaitParams
        with (N,) fields).
      devices: see :func:`population_mesh`; default every device.
    Returns:
      the same pytree of ``jax.Array``, each sharded ``P(AXIS)`` (a device holds N / n rows).
    Raises:
      ValueError: if N does not divide by the number of devices, or the leaves disagree on N.
    """
    sharding = population_sharding(devices)
    n = _leaves_rows(x)
    check_divisible(n, n_shards(sharding))

    def place(leaf):
        s = rows_sharding(sharding, np.ndim(leaf))
        if jax.process_count() == 1:
            return jax.device_put(leaf, s)
        host = np.asarray(leaf)  # every process passes the same population
        return jax.make_array_from_callback(host.shape, s, lambda idx: host[idx])

    return jax.tree.map(place, x)


def sharding_of(x: Any) -> NamedSharding | None:
    """The population sharding of ``x`` (its first array leaf), or None on one device.

    A concrete ``jax.Array`` split along its first axis over more than one device gives the
    ``NamedSharding(mesh, P(AXIS))`` of its 1-D mesh; anything else (a replicated or
    single-device array, numpy, a tracer) gives None.
    """
    leaves = jax.tree.leaves(x)
    if not leaves:
        return None
    leaf = leaves[0]
    if isinstance(leaf, jax.core.Tracer) or not isinstance(leaf, jax.Array):
        return None
    s = leaf.sharding
    if not isinstance(s, NamedSharding) or s.mesh.devices.size < 2 or s.mesh.devices.ndim != 1:
        return None
    spec = tuple(s.spec) + (None,) * max(0, leaf.ndim - len(s.spec))
    if leaf.ndim == 0 or spec[0] is None or any(p is not None for p in spec[1:]):
        return None
    return NamedSharding(Mesh(s.mesh.devices, (AXIS,)), P(AXIS))


def constrain(x: Any, sharding: NamedSharding | None) -> Any:
    """``with_sharding_constraint`` of every leaf's first axis (identity for None / scalars)."""
    if sharding is None:
        return x

    def one(leaf):
        if jnp.ndim(leaf) == 0:
            return leaf
        return jax.lax.with_sharding_constraint(leaf, rows_sharding(sharding, leaf.ndim))

    return jax.tree.map(one, x)


def replicate(x: Any, sharding: NamedSharding | None) -> Any:
    """Constrain every leaf to be replicated on the mesh (small per-generation metrics)."""
    if sharding is None:
        return x
    rep = NamedSharding(sharding.mesh, P())
    return jax.tree.map(lambda leaf: jax.lax.with_sharding_constraint(leaf, rep), x)


def map_rows(fn: Callable, sharding: NamedSharding | None) -> Callable:
    """``fn`` applied to each device's rows where they lie (``jax.shard_map``), for use in jit.

    ``fn`` must score rows independently (as every batch function does): a device's rows are
    passed as a batch of ``N / n`` and its outputs (leading axis ``N / n``) stay on it. The
    argument's leading axis must divide by the device count (see :func:`pad_rows`).
    """
    if sharding is None:
        return fn
    mesh = sharding.mesh
    n_dev = mesh.devices.size

    def wrapped(*args):
        in_specs = jax.tree.map(_row_spec, args)
        # Output specs by rank, from fn's shapes on one device's rows (the shapes shard_map
        # traces it with, so a jitted fn is traced once for both).
        local = jax.tree.map(
            lambda a: jax.ShapeDtypeStruct((a.shape[0] // n_dev, *a.shape[1:]), a.dtype), args
        )
        out_shape = jax.eval_shape(fn, *local)
        out_specs = jax.tree.map(_row_spec, out_shape)
        # check_vma=False: a row function may start loop carries from constants (any scan
        # over joints or time does), which the varying-axis check would reject.
        return jax.shard_map(
            fn, mesh=mesh, in_specs=in_specs, out_specs=out_specs, check_vma=False
        )(*args)

    return wrapped


def pad_rows(x: Any, multiple: int) -> tuple[Any, int]:
    """Pad a population's leading axis to a multiple with copies of its first row.

    Returns ``(padded, n)`` with ``n`` the original row count (slice ``[:n]`` to undo).
    """
    n = _leaves_rows(x)
    extra = -n % multiple
    if extra == 0:
        return x, n

    def pad(leaf):
        fill = jnp.broadcast_to(leaf[:1], (extra,) + leaf.shape[1:])
        return jnp.concatenate([leaf, fill])

    return jax.tree.map(pad, x), n


def to_host(x: Any) -> Any:
    """numpy copies of every leaf, gathered from all processes where a leaf spans several."""
    from jax.experimental import multihost_utils

    def one(leaf):
        if isinstance(leaf, jax.Array) and not leaf.is_fully_addressable:
            return np.asarray(multihost_utils.process_allgather(leaf, tiled=True))
        return np.asarray(leaf)

    return jax.tree.map(one, x)


def is_main_process() -> bool:
    """True on the process that writes results (process 0; always True on one host)."""
    return jax.process_index() == 0
