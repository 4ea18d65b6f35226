"""The command line: optimise NAO gaits and write a results folder (``naogait-run-ga``).

``python scripts/run_ga.py --pop 100`` runs NSGA-II with the default preset
(:data:`naogait_jax.nsga2.DEFAULT_PRESET`; ``--preset seed`` gives the thesis' crossover 0.7,
mutation 0.01 per gene, generation gap 0.95) on the gait problem and writes the folder described
in :mod:`naogait_jax.io`. This is the only place where the problem-agnostic
optimisers (nsga2, refine, hybrid, es) meet the gait model.

Settings come from three layers, later ones winning: the defaults (:class:`RunSettings`, or the
``--preset``'s NSGA-II settings, population and generations), a JSON
file (``--config``; sections ``gait`` = :class:`naogait_jax.params.GaitConfig`, ``nsga2`` =
:class:`naogait_jax.nsga2.NSGA2Config`, ``refine``, ``hybrid``, ``es``; unknown keys are an
error), and the command-line options. The resolved settings are printed and saved as
``config.json``, which ``--config`` accepts again.

Runs are chunked: NSGA-II generations run ``chunk`` at a time (``nsga2_run`` with
``separate_fn=True``: variation, the gait evaluation and survival are three compiled programs,
and the evaluation's is the initial population's, so the costly gait pipeline compiles once),
and the state is checkpointed atomically at chunk boundaries every ``checkpoint_every``
generations. Every generation's randomness is ``fold_in(run_key, g)``,
so a run resumed from a checkpoint (``--resume``) ends bitwise where an uninterrupted run ends.
Ctrl-C (or SIGTERM) lets the running chunk finish, writes the results and exits 130; a second
Ctrl-C stops at once with the last finished chunk's results.

Exit codes: 0 done; 2 bad arguments or settings (one line on stderr); 3 stopped by
``--stop-after-gens`` (a testing hook that leaves the folder as a killed run would);
130 interrupted.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import datetime as _dt
import functools
import importlib.util
import json
import math
import os
import signal
import socket
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

PROG = "naogait-run-ga"
GA_ALGORITHMS: tuple[str, ...] = ("nsga2", "nsga2+refine", "hybrid")
CACHE_ENV_VAR = "NAOGAIT_JAX_CACHE_DIR"
DEFAULT_CACHE_DIR = "~/.cache/naogait_jax/jax"
CHECKPOINT_FORMAT = 1
_T_IMPORT = time.perf_counter()  # the CLI's import: total_s counts from here
TIMINGS: dict[str, float] = {}
"""Wall time of each stage of the last run in this process [s] (saved in run_info.json)."""


@contextlib.contextmanager
def _timed(stage: str):
    t = time.perf_counter()
    try:
        yield
    finally:
        TIMINGS[stage] = TIMINGS.get(stage, 0.0) + time.perf_counter() - t


@contextlib.contextmanager
def _interrupts_deferred(second_interrupts: bool = False):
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


class UsageError(Exception):
    """Bad arguments or settings: reported as one line on stderr, exit code 2."""


def es_algorithms() -> tuple[str, ...]:
    """Names of the evosax baselines (empty if evosax cannot be imported)."""
    try:
        from naogait_jax.es import ES_ALGORITHMS
    except ImportError:
        return ()
    return tuple(ES_ALGORITHMS)


# ----------------------------------------------------------------------------- settings


@dataclasses.dataclass(frozen=True)
class RefineSettings:
    """Gradient refinement of the final Pareto set (``--algo nsga2+refine``), optax Adam.

    steps: gradient steps; learning_rate: Adam step as a fraction of each bound's width;
    penalty: weight of the violation penalty; eps, temperature: see naogait_jax.refine;
    n_refine: refine at most this many first-front members (None: all).
    """

    steps: int = 100
    learning_rate: float = 0.01
    penalty: float = 10.0
    eps: float = 1.0
    temperature: float = 0.0
    n_refine: int | None = None


@dataclasses.dataclass(frozen=True)
class ExportSettings:
    """The servo gains the exported commands assume (best_gait_commands.*): servo_kp [N m/rad]
    and servo_damping [N m s/rad], 12 values each in JOINTS order, or null for the model's
    (`naogait_jax.servo.servo_gains`). A real NAO's differ from the model's: measure them."""

    servo_kp: list[float] | None = None
    servo_damping: list[float] | None = None


@dataclasses.dataclass(frozen=True)
class HybridSettings:
    """NSGA-II with a refinement of the first front every ``grad_every`` generations."""

    grad_every: int = 10
    grad_steps: int = 5
    learning_rate: float = 0.01
    penalty: float = 10.0
    eps: float = 1.0
    temperature: float = 0.0
    n_refine: int | None = None


@dataclasses.dataclass(frozen=True)
class ESSettings:
    """evosax baselines on an equal-weight sum of normalised objectives (naogait_jax.es)."""

    penalty: float = 100.0
    bound_penalty: float = 1.0
    std_init: float = 0.2


def _default_nsga2():
    from naogait_jax.nsga2 import DEFAULT_PRESET

    return DEFAULT_PRESET.config


def _default_gait():
    from naogait_jax.params import GaitConfig

    return GaitConfig()


def _default_preset():
    from naogait_jax.nsga2 import DEFAULT_PRESET

    return DEFAULT_PRESET


@dataclasses.dataclass(frozen=True)
class RunSettings:
    """Everything that fixes a run's result (saved as config.json).

    algo: nsga2, nsga2+refine, hybrid or an evosax baseline name; pop_size: N; generations: G;
    seed: PRNG seed; checkpoint_every: generations between checkpoints; chunk: generations per
    compiled call (progress granularity); x64: run in float64; ref_point: (3,) hypervolume
    reference point [S m, E J, F_v s/m], or None for the problem's (`objectives.reference_point`,
    fixed by its bounds and constraints, so that runs compare).
    """

    algo: str = "nsga2"
    pop_size: int = dataclasses.field(default_factory=lambda: _default_preset().pop_size)
    generations: int = dataclasses.field(default_factory=lambda: _default_preset().generations)
    seed: int = 0
    checkpoint_every: int = 10
    chunk: int = 5
    x64: bool = False
    ref_point: list[float] | None = None
    gait: Any = dataclasses.field(default_factory=_default_gait)
    nsga2: Any = dataclasses.field(default_factory=_default_nsga2)
    refine: RefineSettings = dataclasses.field(default_factory=RefineSettings)
    hybrid: HybridSettings = dataclasses.field(default_factory=HybridSettings)
    es: ESSettings = dataclasses.field(default_factory=ESSettings)
    export: ExportSettings = dataclasses.field(default_factory=ExportSettings)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def _section_classes() -> dict[str, type]:
    from naogait_jax.nsga2 import NSGA2Config
    from naogait_jax.params import GaitConfig

    return {
        "gait": GaitConfig,
        "nsga2": NSGA2Config,
        "refine": RefineSettings,
        "hybrid": HybridSettings,
        "es": ESSettings,
        "export": ExportSettings,
    }


_TOP_TYPES = {
    "algo": "str",
    "pop_size": "int",
    "generations": "int",
    "seed": "int",
    "checkpoint_every": "int",
    "chunk": "int",
    "x64": "bool",
    "ref_point": "list[float] | None",
}


def _coerce(value: Any, annotation: str, where: str) -> Any:
    """Check a JSON value against a field annotation such as ``"float | None"``."""
    kinds = {k.strip() for k in str(annotation).split("|")}
    if value is None:
        if "None" in kinds:
            return None
        raise UsageError(f"{where} must not be null")
    if "bool" in kinds and isinstance(value, bool):
        return value
    if "int" in kinds and isinstance(value, int) and not isinstance(value, bool):
        return int(value)
    if "float" in kinds and isinstance(value, int | float) and not isinstance(value, bool):
        if not math.isfinite(value):  # JSON's NaN / Infinity: no setting means that
            raise UsageError(f"{where} must be a finite number, got {json.dumps(value)}")
        return float(value)
    if "str" in kinds and isinstance(value, str):
        return value
    if "list[float]" in kinds and isinstance(value, list):
        if all(isinstance(v, int | float) and not isinstance(v, bool) for v in value):
            if not all(math.isfinite(v) for v in value):
                raise UsageError(f"{where} must hold finite numbers, got {json.dumps(value)}")
            return [float(v) for v in value]
    want = " or ".join(sorted(kinds - {"None"})) + (" or null" if "None" in kinds else "")
    raise UsageError(f"{where} must be {want}, got {json.dumps(value)}")


def _build_section(cls: type, base: Any, values: Any, where: str) -> Any:
    if not isinstance(values, dict):
        raise UsageError(f"{where} must be a JSON object")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    changes = {}
    for key, value in values.items():
        if key not in fields:
            raise UsageError(f"unknown setting {where}.{key}; valid: {', '.join(fields)}")
        changes[key] = _coerce(value, fields[key].type, f"{where}.{key}")
    try:
        return dataclasses.replace(base, **changes)
    except ValueError as e:  # the dataclass's own validation (GaitConfig)
        raise UsageError(f"{where}: {e}") from None


def settings_from_dict(
    d: Any, base: RunSettings | None = None, where: str = "config"
) -> RunSettings:
    """Overlay a settings dict (config.json layout) on ``base``; unknown keys are an error."""
    base = RunSettings() if base is None else base
    if not isinstance(d, dict):
        raise UsageError(f"{where} must be a JSON object")
    sections = _section_classes()
    changes: dict[str, Any] = {}
    for key, value in d.items():
        if key in sections:
            changes[key] = _build_section(sections[key], getattr(base, key), value, key)
        elif key in _TOP_TYPES:
            changes[key] = _coerce(value, _TOP_TYPES[key], key)
        else:
            valid = ", ".join([*_TOP_TYPES, *sections])
            raise UsageError(f"unknown setting {key!r} in {where}; valid: {valid}")
    return dataclasses.replace(base, **changes)


def validate_settings(s: RunSettings) -> None:
    """Raise UsageError for settings no optimiser would accept (before anything compiles)."""
    if s.algo not in GA_ALGORITHMS:  # importing evosax costs a second: only when needed
        valid = GA_ALGORITHMS + es_algorithms()
        if s.algo not in valid:
            raise UsageError(f"unknown algorithm {s.algo!r}; valid: {', '.join(valid)}")
    if s.algo in GA_ALGORITHMS and s.pop_size < 4:
        raise UsageError(f"population size must be at least 4 for {s.algo}, got {s.pop_size}")
    if s.pop_size < 1:
        raise UsageError(f"population size must be positive, got {s.pop_size}")
    if s.generations < 0:
        raise UsageError(f"generations must be >= 0, got {s.generations}")
    for name in ("checkpoint_every", "chunk"):
        if getattr(s, name) < 1:
            raise UsageError(f"{name} must be a positive integer, got {getattr(s, name)}")
    if s.ref_point is not None and (
        len(s.ref_point) != 3 or not all(math.isfinite(v) for v in s.ref_point)
    ):
        raise UsageError(
            f"ref_point must be 3 finite numbers [S m, E J, F_v s/m], got {s.ref_point}"
        )
    for name, low_ok, want in (("servo_kp", False, "> 0"), ("servo_damping", True, ">= 0")):
        v = getattr(s.export, name)
        if v is not None and not (
            len(v) == 12 and all(math.isfinite(x) and (x > 0 or (low_ok and x == 0)) for x in v)
        ):
            raise UsageError(f"export.{name} must be 12 finite numbers {want} (JOINTS order)")
    if s.hybrid.grad_every < 1 or s.hybrid.grad_steps < 0 or s.refine.steps < 0:
        raise UsageError("hybrid.grad_every must be >= 1, hybrid.grad_steps and refine.steps >= 0")
    for sec in (s.refine, s.hybrid):
        if sec.n_refine is not None and not 1 <= sec.n_refine <= s.pop_size:
            raise UsageError(
                f"n_refine must be in [1, pop_size = {s.pop_size}], got {sec.n_refine}"
            )
    # The module, not the package's `nsga2` function of the same name.
    nsga2 = importlib.import_module("naogait_jax.nsga2")
    check = getattr(nsga2, "_check_config", None)  # the engine's own checks, before compiling
    try:
        if check is not None:
            check(s.nsga2)
    except ValueError as e:
        raise UsageError(f"nsga2: {e}") from None


# ----------------------------------------------------------------------------- arguments


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, exit 2 (argparse prints the usage too)
        self.exit(2, f"{self.prog}: error: {message} (see --help)\n")


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if v <= 0:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return v


def _nonneg_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {text!r}") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {text!r}")
    return v


def _int(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None


def build_parser(list_baselines: bool = True) -> argparse.ArgumentParser:
    """The argument parser; ``list_baselines`` names the evosax baselines in --help (it imports
    evosax, a second's work, so main() asks for it only when help is shown)."""
    baselines = ", ".join(es_algorithms()) if list_baselines else "see naogait_jax.es"
    p = _Parser(
        prog=PROG,
        description=(
            "Optimise NAO walking gaits (S stability, E energy, F_v = T/H speed) and write a "
            "results folder: config, Pareto set, history, the representative gait exported for "
            "NAOqi, plots, checkpoints. Defaults: NSGA-II, pop 100, 100 generations, SBX 0.9 "
            "(eta 2), every gene mutated (eta 20); --preset seed gives the thesis' settings."
        ),
    )
    p.add_argument("--pop", type=_positive_int, help="population size (default 100)")
    p.add_argument("--gens", type=_nonneg_int, help="generations (default 100)")
    p.add_argument("--seed", type=_int, help="PRNG seed (default 0)")
    p.add_argument(
        "--algo",
        help=f"nsga2 (default), nsga2+refine, hybrid, or an evosax baseline ({baselines})",
    )
    p.add_argument("--out", help="results folder (default runs/<timestamp>)")
    p.add_argument(
        "--preset",
        metavar="NAME",
        help="NSGA-II settings to start from: default, or seed (the thesis: crossover 0.7, "
        "mutation 0.01 a gene, generation gap 0.95); --config and options override them",
    )
    p.add_argument("--config", metavar="FILE", help="JSON settings (layout of config.json)")
    p.add_argument(
        "--checkpoint-every", type=_positive_int, metavar="G", help="generations (default 10)"
    )
    p.add_argument("--chunk", type=_positive_int, metavar="G", help="generations per call (5)")
    p.add_argument("--resume", action="store_true", help="continue the run in --out")
    p.add_argument("--force", action="store_true", help="overwrite a finished run in --out")
    p.add_argument("--verify", action="store_true", help="verify the Pareto set in simulation")
    p.add_argument(
        "--devices",
        type=_positive_int,
        metavar="N",
        help="spread the population over the first N devices (default: all that the "
        "population divides evenly over)",
    )
    p.add_argument(
        "--distributed",
        action="store_true",
        help="one process of a multi-host run: jax.distributed.initialize() with the three "
        "options below, else $JAX_COORDINATOR_ADDRESS, $JAX_NUM_PROCESSES, $JAX_PROCESS_ID, else "
        "the cluster's own variables (SLURM, Open MPI); process 0 writes the results",
    )
    p.add_argument("--coordinator", metavar="HOST:PORT", help="process 0's address")
    p.add_argument("--num-processes", type=_positive_int, metavar="N", help="processes in all")
    p.add_argument("--process-id", type=_nonneg_int, metavar="I", help="this process, 0..N-1")
    p.add_argument("--no-plots", action="store_true", help="skip the figures")
    p.add_argument("--quiet", action="store_true", help="no progress bar or tables")
    p.add_argument("--verbose", action="store_true", help="print every setting before the run")
    p.add_argument("--stop-after-gens", type=_positive_int, metavar="G", help=argparse.SUPPRESS)
    return p


def _cli_overrides(args: argparse.Namespace) -> dict[str, Any]:
    pairs = {
        "pop_size": args.pop,
        "generations": args.gens,
        "seed": args.seed,
        "algo": args.algo,
        "checkpoint_every": args.checkpoint_every,
        "chunk": args.chunk,
    }
    return {k: v for k, v in pairs.items() if v is not None}


def _read_json(path: str | Path, what: str) -> Any:
    try:
        with open(path) as f:
            return json.load(f)
    except FileNotFoundError:
        raise UsageError(f"{what} {str(path)!r} does not exist") from None
    except (OSError, json.JSONDecodeError) as e:
        raise UsageError(f"cannot read {what} {str(path)!r}: {e}") from None


def resolve_settings(args: argparse.Namespace) -> RunSettings:
    """Defaults < --config FILE < command-line options; validated."""
    s = RunSettings()
    if args.preset:
        from naogait_jax.nsga2 import PRESETS

        if args.preset not in PRESETS:
            raise UsageError(f"unknown preset {args.preset!r}; valid: {', '.join(PRESETS)}")
        p = PRESETS[args.preset]
        s = dataclasses.replace(s, nsga2=p.config, pop_size=p.pop_size, generations=p.generations)
    if args.config:
        s = settings_from_dict(_read_json(args.config, "config file"), s, args.config)
    s = dataclasses.replace(s, **_cli_overrides(args))
    validate_settings(s)
    return s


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


# ----------------------------------------------------------------------------- the problem


@functools.lru_cache(maxsize=8)
def gait_problem(config) -> tuple[Any, Any]:
    """(fn_batch, fn_one) of the gait problem for a GaitConfig; cached so jit caches are reused.

    fn_batch: X (N, 6) [GaitParams order, SI] -> (F (N, 3) [S m, E J, F_v s/m], violation (N,));
    fn_one: x (6,) -> (F (3,), violation ()), differentiable.

    fn_one is jitted and fn_batch is its vmap: tracing the gait pipeline takes seconds of
    Python, and vmap of a jitted function batches its cached trace, so the shape checks, the
    initial population, the generation loop (at any batch or device share) and the refinement
    all reuse one trace.
    """
    import jax

    from naogait_jax import xla_options
    from naogait_jax.objectives import evaluate_one
    from naogait_jax.params import GaitParams

    @xla_options.jit
    def fn_one(x):
        ev = evaluate_one(GaitParams.from_array(x), config)
        return ev.objectives, ev.violation

    @xla_options.jit
    def fn_batch(X):
        return jax.vmap(fn_one)(X)

    return fn_batch, fn_one


def _refine_front_impl(state, lower, upper, learning_rate, penalty, *, fn_one, config, steps,
                       n_refine, eps, temperature):  # fmt: skip
    """hybrid.refine_front with the CLI's settings (Adam; the learning rate is traced)."""
    from naogait_jax.hybrid import refine_front

    return refine_front(
        state,
        fn_one,
        lower,
        upper,
        learning_rate,
        penalty,
        config=config,
        grad_steps=steps,
        n_refine=n_refine,
        eps=eps,
        temperature=temperature,
    )


@functools.lru_cache(maxsize=1)
def _refine_front_jit():
    from naogait_jax import xla_options

    return xla_options.jit(
        _refine_front_impl,
        static_argnames=("fn_one", "config", "steps", "n_refine", "eps", "temperature"),
    )


def _refine_front(state, problem_one, lower, upper, rs, pop_size: int, nsga2_config):
    """One refinement of ``state``'s first front with RefineSettings or HybridSettings ``rs``
    (``steps`` or ``grad_steps`` gradient steps); returns (state, metrics)."""
    import jax.numpy as jnp

    steps = rs.grad_steps if isinstance(rs, HybridSettings) else rs.steps

    from naogait_jax import sharding as shd

    sharding = shd.sharding_of(state.X)
    dt = state.X.dtype
    new, metrics = _refine_front_jit()(
        state,
        lower,
        upper,
        jnp.asarray(rs.learning_rate, dt),
        jnp.asarray(rs.penalty, dt),
        fn_one=problem_one,
        config=nsga2_config,
        steps=int(steps),
        n_refine=int(rs.n_refine or pop_size),
        eps=float(rs.eps),
        temperature=float(rs.temperature),
    )
    if sharding is not None:  # XLA may hand a gathered population back: spread it again
        new = place_state(new, list(sharding.mesh.devices.flat))
    return new, metrics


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


def _append(hist: dict[str, list], **row: Any) -> None:
    for k, v in row.items():
        hist.setdefault(k, []).append(v)


def _history_arrays(hist: dict[str, list]) -> dict[str, np.ndarray]:
    out = {k: np.asarray(v) for k, v in hist.items()}
    if "best" in out:
        out["best"] = out["best"].reshape(-1, 3)
    return out


def save_checkpoint(out: Path, settings: RunSettings, rec: RunRecord) -> None:
    from naogait_jax import io
    from naogait_jax.sharding import to_host

    arrays: dict[str, np.ndarray] = {}
    for name, value in zip(rec.state._fields, to_host(tuple(rec.state)), strict=True):
        arrays[f"state_{name}"] = value
    arrays["ref_point"] = np.asarray(rec.ref_point, np.float64)
    for k, v in _history_arrays(rec.history).items():
        arrays[f"hist_{k}"] = v
    for k, v in _history_arrays(rec.refine_history).items():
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
    from naogait_jax import io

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

    from naogait_jax import io
    from naogait_jax.nsga2 import NSGA2State

    arrays, meta = io.load_checkpoint(path)
    keys = [f"state_{n}" for n in NSGA2State._fields] + ["ref_point"]
    missing = [k for k in keys if k not in arrays]
    missing += [k for k in ("settings", "extra_evals", "elapsed_s", "refined", "chunk")
                if k not in meta]  # fmt: skip
    if missing:
        raise io.CheckpointError(f"incomplete (no {', '.join(missing)})")
    saved = dict(meta.get("settings", {}))
    now = settings.to_dict()
    saved.pop("generations", None)
    now.pop("generations", None)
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


# ----------------------------------------------------------------------------- the run loop


def _choose_chunk(remaining: int, limit: int) -> int:
    """Largest chunk <= limit dividing ``remaining``: every call has one length (one compile)."""
    for c in range(max(1, min(limit, remaining)), 0, -1):
        if remaining % c == 0:
            return c
    return 1


def _fmt_best(best: np.ndarray) -> str:
    S, E, Fv = (float(v) for v in best)
    if not math.isfinite(S):
        return "no feasible gait"
    return f"S={S * 1e3:.4g}mm E={E:.4g}J Fv={Fv:.4g}s/m"


class _Progress:
    """tqdm bar over generations (stderr), or nothing when quiet."""

    def __init__(self, total: int, initial: int, desc: str, quiet: bool):
        self.bar = None
        if not quiet:
            from tqdm import tqdm

            self.bar = tqdm(
                total=total,
                initial=initial,
                desc=desc,
                unit="gen",
                file=sys.stderr,
                dynamic_ncols=True,
            )

    def update(self, n: int, evals_per_s: float, hv: float, feas: float, best) -> None:
        if self.bar is None:
            return
        self.bar.set_postfix_str(
            f"{evals_per_s:.0f} eval/s hv={hv:.4g} feasible={feas:.0%} {_fmt_best(best)}",
            refresh=False,
        )
        self.bar.update(n)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _init_record(
    settings: RunSettings, fn, lower, upper, k_init, t0: float, devices=None
) -> RunRecord:
    from naogait_jax.hypervolume import hypervolume_host
    from naogait_jax.nsga2 import nsga2_init
    from naogait_jax.objectives import reference_point
    from naogait_jax.sharding import to_host

    state = nsga2_init(
        k_init, fn, lower, upper, settings.pop_size, settings.nsga2, devices, separate_fn=True
    )
    F, v = to_host((state.F, state.violation))
    ref = (
        np.asarray(settings.ref_point, np.float64)
        if settings.ref_point is not None
        else reference_point(settings.gait)  # fixed by the problem: runs compare
    )
    rec = RunRecord(state=state, ref_point=ref)
    feas = v <= 0
    best = np.where(feas[:, None], F, np.inf).min(axis=0)
    _append(
        rec.history,
        generation=0,
        n_evals=int(state.n_evals),
        hypervolume=hypervolume_host(F, ref, violation=v),
        feasible_fraction=float(feas.mean()),
        best=best,
        elapsed_s=time.perf_counter() - t0,
        min_violation=float(np.min(v)),
    )
    return rec


def _record_refinement(rec: RunRecord, before, metrics) -> None:
    from naogait_jax.hypervolume import hypervolume_host
    from naogait_jax.sharding import to_host

    after = rec.state
    m = {k: int(v) if k != "mean_improvement" else float(v) for k, v in metrics.items()}
    rec.extra_evals += m["fn_evals"] + m["grad_evals"]
    hv = lambda s: hypervolume_host(to_host(s.F), rec.ref_point, violation=to_host(s.violation))
    _append(
        rec.refine_history,
        generation=int(after.generation),
        n_refined=m["n_refined"],
        hypervolume_before=hv(before),
        hypervolume_after=hv(after),
        mean_improvement=m["mean_improvement"],
        n_evals_fn=m["fn_evals"],
        n_evals_grad=m["grad_evals"],
    )


def _precompile_run(settings: RunSettings, lower, upper, k_init, key, devices=None):
    """Start compiling NSGA-II's small programs (the initial population's sampling and sort,
    each generation's variation and survival; the gait evaluation they call between them
    compiles in the main thread meanwhile), then the results' report program, in a thread,
    off the main thread's path. The programs land in the persistent cache, where their first
    call finds them; so this is only worth it with the cache on. Uses nsga2's private jitted
    parts: skipped if they are not there. Returns the thread (join it before the first chunk)
    or None."""
    import threading

    import jax
    import jax.numpy as jnp

    nsga2 = importlib.import_module("naogait_jax.nsga2")  # the module, not ng.nsga2
    names = ("_init_population_jit", "_init_sort_jit", "_variation_jit", "_survival_jit")
    parts = [getattr(nsga2, n, None) for n in (*names, "_eval_rows")]
    if any(p is None for p in parts) or not hasattr(nsga2, "NSGA2State"):
        return None
    init_population, init_sort, variation, survival, eval_rows = parts
    from naogait_jax import sharding as shd

    dt = jnp.result_type(float)
    N, d = settings.pop_size, int(lower.shape[0])
    rows = eval_rows(N, settings.nsga2)
    sharding = None if devices is None else shd.population_sharding(devices)

    def sds(shape, dtype):
        if sharding is None:
            return jax.ShapeDtypeStruct(shape, dtype)
        return jax.ShapeDtypeStruct(shape, dtype, sharding=shd.rows_sharding(sharding, len(shape)))

    i32 = jnp.int32
    state = nsga2.NSGA2State(
        sds((N, d), dt), sds((N, 3), dt), sds((N,), dt), sds((N,), i32), sds((N,), dt),
        sds((), i32), sds((), i32),
    )  # fmt: skip
    ref = jax.ShapeDtypeStruct((3,), dt)
    children = jax.ShapeDtypeStruct((rows, d), dt)
    scores = (jax.ShapeDtypeStruct((rows, 3), dt), jax.ShapeDtypeStruct((rows,), dt))

    cfg = settings.nsga2

    def work():
        try:
            init_population.lower(k_init, lower, upper, N, rows).compile()
            sort_args = (N, cfg.sort_unroll, cfg.sort_rows_per_pass, sharding)
            init_sort.lower(sds((rows, d), dt), *scores, *sort_args).compile()
            variation.lower(key, state, lower, upper, cfg, rows).compile()
            survival.lower(state, children, *scores, cfg, ref, sharding).compile()
        except Exception:  # an optimisation only: the first generation compiles them otherwise
            pass
        # Then the results' report (in a thread of its own: joining this one does not wait for
        # it). Its trace and compile, 1.4 + 3.2 s on 2 cores, fill the core that the
        # evaluation's single-threaded compiler passes leave idle; beside the generations they
        # took a core from them (cold, 100 generations 10-11 s instead of 7).
        from naogait_jax import io

        io.precompile_report(settings.gait)

    th = threading.Thread(target=work, name="precompile-nsga2", daemon=True)
    th.start()
    return th


def _import_in_background(name: str) -> None:
    """Import module ``name`` in a daemon thread (Python's import lock makes a later import of
    it in the main thread wait for this one, never import it twice); failures are silent."""
    import threading

    def work():
        try:
            importlib.import_module(name)
        except Exception:  # an optimisation only: the import is made again where it is needed
            pass

    threading.Thread(target=work, name=f"preload-{name}", daemon=True).start()


def run_ga(
    settings: RunSettings,
    out: Path,
    rec: RunRecord | None,
    quiet: bool,
    stop_after: int | None,
    precompile: bool = False,
    devices: list | None = None,
    preload: tuple[str, ...] = (),
    plot_worker: bool = False,
) -> RunRecord:
    """NSGA-II (and its refinement variants) in checkpointed chunks; returns the record.

    precompile: compile the generation programs in a background thread while the initial
    population compiles, and the results' report program while the generations run (needs the
    persistent cache).
    devices: spread the population over these devices (None or one: not sharded).
    preload: modules to import in a background thread while the generations run (the plots'
    matplotlib takes a second or two to import).
    plot_worker: start the process that draws some of the figures (``naogait_jax.plot_worker``)
    as the generations start, so that it is ready when they end.
    Raises KeyboardInterrupt with ``rec`` attached (``exc.record``) so the caller can write the
    last finished chunk's results.
    """
    import jax

    from naogait_jax.nsga2 import finalize_history, nsga2_run
    from naogait_jax.params import search_bounds
    from naogait_jax.sharding import to_host

    if devices is not None and len(devices) < 2:
        devices = None

    fn, fn_one = gait_problem(settings.gait)
    lower, upper = search_bounds(settings.gait, jax.numpy.result_type(float))
    k_init, k_run = jax.random.split(jax.random.key(settings.seed))
    G = settings.generations
    base = 0.0 if rec is None else rec.elapsed  # wall time of earlier sessions [s]
    t0 = time.perf_counter()
    elapsed = lambda: base + time.perf_counter() - t0
    bar = None
    pre = None
    try:
        if rec is None:
            if settings.algo == "hybrid":
                chunk = settings.hybrid.grad_every
            else:
                chunk = _choose_chunk(G, min(settings.chunk, settings.checkpoint_every))
            if precompile and G > 0:
                pre = _precompile_run(settings, lower, upper, k_init, k_run, devices)
            if not quiet:
                print(
                    f"[{PROG}] compiling the gait evaluation (cached for later runs) ...",
                    file=sys.stderr,
                    flush=True,
                )
            with _timed("init_s"):
                rec = _init_record(settings, fn, lower, upper, k_init, t0, devices)
            rec.chunk = chunk
            rec.elapsed = elapsed()
            save_checkpoint(out, settings, rec)
        else:
            rec.state = place_state(rec.state, devices)
        if precompile:
            # Started by _precompile_run's thread already (a no-op then); a resumed run starts it
            # here, beside the generations.
            from naogait_jax import io

            io.precompile_report(settings.gait)
        for name in preload:
            _import_in_background(name)
        if plot_worker:
            from naogait_jax import plot_worker as worker

            worker.start()
        rec.n_devices = 1 if devices is None else len(devices)
        if settings.algo != "hybrid" and (G - rec.generation) % rec.chunk:
            rec.chunk = _choose_chunk(G - rec.generation, rec.chunk)  # --gens was extended
        if rec.generation < G:
            rec.refined = False  # --gens extended a refined run: refine again at the end
        if pre is not None:
            with _timed("init_s"):
                pre.join()  # the generation programs are (being) compiled: not twice
        bar = _Progress(G, rec.generation, settings.algo, quiet)
        last_ckpt = rec.generation
        while rec.generation < G:
            # A signal during the chunk is held until the chunk is committed, then ends the run
            # at this safe point (a second one ends it at once). Raised from inside the chunk's
            # many compiled calls instead, an interrupt could be lost in JAX's dispatch.
            with _interrupts_deferred(second_interrupts=True):
                g0, evals0 = rec.generation, int(rec.state.n_evals)
                n = min(rec.chunk, G - g0)
                t_chunk = time.perf_counter()
                state, metrics = nsga2_run(
                    rec.state, k_run, fn, lower, upper, settings.nsga2, n, rec.ref_point,
                    separate_fn=True,
                )  # fmt: skip
                hist = finalize_history(metrics, rec.ref_point)  # waits for the chunk
                refine_metrics = None
                if (
                    settings.algo == "hybrid"
                    and n == settings.hybrid.grad_every
                    and (settings.hybrid.grad_steps > 0)
                ):
                    before = state
                    state, refine_metrics = _refine_front(
                        state, fn_one, lower, upper, settings.hybrid, settings.pop_size,
                        settings.nsga2,
                    )  # fmt: skip
                jax.block_until_ready(state)
                # The chunk is complete: commit it as a whole (even a second signal waits for
                # the commit).
                with _interrupts_deferred():
                    t_end = time.perf_counter()
                    TIMINGS["generations_s"] = TIMINGS.get("generations_s", 0.0) + t_end - t_chunk
                    rec.state = state
                    for i in range(n):
                        _append(
                            rec.history,
                            generation=g0 + i + 1,
                            n_evals=int(hist["n_evals"][i]) + rec.extra_evals,
                            hypervolume=float(hist["hypervolume"][i]),
                            feasible_fraction=float(hist["feasible_fraction"][i]),
                            best=np.asarray(hist["best"][i], np.float64),
                            elapsed_s=base + (t_chunk - t0) + (t_end - t_chunk) * (i + 1) / n,
                            min_violation=float(hist["min_violation"][i]),
                        )
                    if refine_metrics is not None:  # counted from the next generation, as hybrid()
                        _record_refinement(rec, before, refine_metrics)
                    rec.elapsed = elapsed()
                    due = rec.generation - last_ckpt >= settings.checkpoint_every
                    if due or rec.generation == G:
                        save_checkpoint(out, settings, rec)
                        last_ckpt = rec.generation
                evals = int(hist["n_evals"][-1]) - evals0
                bar.update(
                    n,
                    evals / max(t_end - t_chunk, 1e-9),
                    float(hist["hypervolume"][-1]),
                    float(hist["feasible_fraction"][-1]),
                    hist["best"][-1],
                )
                if stop_after is not None and stop_after <= rec.generation < G:
                    save_checkpoint(out, settings, rec)
                    rec.status = "stopped"
                    return rec
        bar.close()
        bar = None
        if settings.algo == "nsga2+refine" and not rec.refined and settings.refine.steps > 0:
            if not quiet:
                print(
                    f"[{PROG}] refining the Pareto set ({settings.refine.steps} gradient "
                    "steps) ...",
                    file=sys.stderr,
                    flush=True,
                )
            before = rec.state
            with _timed("refine_s"):
                state, metrics = _refine_front(
                    rec.state, fn_one, lower, upper, settings.refine, settings.pop_size,
                    settings.nsga2,
                )  # fmt: skip
                jax.block_until_ready(state)
            with _interrupts_deferred():
                rec.state = state
                _record_refinement(rec, before, metrics)
                rec.refined = True
                rec.elapsed = elapsed()
                save_checkpoint(out, settings, rec)
        rec.status = "complete"
        if jax.process_count() > 1:  # the report reads the population on the host
            rec.state = type(rec.state)(*to_host(tuple(rec.state)))
        return rec
    except KeyboardInterrupt as e:
        if rec is not None:
            rec.status = "interrupted"
            if rec.state is not None:
                save_checkpoint(out, settings, rec)
        e.record = rec  # type: ignore[attr-defined]
        raise
    finally:
        if bar is not None:
            bar.close()


def run_es_baseline(settings: RunSettings, quiet: bool) -> RunRecord:
    """One evosax baseline run (not chunked: evosax's loop is one compiled call)."""
    import jax

    from naogait_jax.es import run_es
    from naogait_jax.params import search_bounds

    fn, _ = gait_problem(settings.gait)
    lower, upper = search_bounds(settings.gait, jax.numpy.result_type(float))
    if not quiet:
        print(
            f"[{PROG}] running {settings.algo} ({settings.generations} generations in one "
            "compiled call; no progress bar) ...",
            file=sys.stderr,
            flush=True,
        )
    t0 = time.perf_counter()
    try:
        res = run_es(
            fn,
            lower,
            upper,
            algorithm=settings.algo,
            pop_size=settings.pop_size,
            generations=settings.generations,
            key=jax.random.key(settings.seed),
            penalty=settings.es.penalty,
            bound_penalty=settings.es.bound_penalty,
            std_init=settings.es.std_init,
        )
        jax.block_until_ready(res)
    except ValueError as e:
        raise UsageError(f"{settings.algo}: {e}") from None
    wall = time.perf_counter() - t0
    h = jax.tree.map(np.asarray, res.history)
    G = len(h.n_evals)
    best = np.full((G, 3), np.nan)
    if G:
        best[-1] = np.asarray(res.best_F, np.float64)
    rec = RunRecord(
        ref_point=None if settings.ref_point is None else np.asarray(settings.ref_point, np.float64)
    )
    rec.history = {
        "generation": list(range(1, G + 1)),
        "n_evals": list(h.n_evals),
        "hypervolume": [math.nan] * G,
        "feasible_fraction": list(h.feasible_fraction),
        "best": list(best),
        "elapsed_s": [wall * (i + 1) / G for i in range(G)],
        "best_fitness": list(h.best_fitness),
        "best_scalarisation": list(h.best_scalarisation),
        "best_violation": list(h.best_violation),
        "min_violation": list(h.best_violation),  # best so far (no population min in evosax)
        "mean_fitness": list(h.mean_fitness),
    }
    rec.es_result = res
    rec.elapsed = wall
    rec.status = "complete"
    return rec


# ----------------------------------------------------------------------------- results


def extract_results(settings: RunSettings, rec: RunRecord):
    """The final Pareto set and its representative (naogait_jax.pareto.Selection)."""
    from naogait_jax import pareto

    if rec.es_result is not None:  # one point: the baseline's best
        r = rec.es_result
        F, v = np.asarray(r.best_F)[None], np.asarray(r.best_violation)[None]
        sel = pareto.select(np.asarray(r.best_x)[None], F, v)
        how = f"{settings.algo}: the best point of an equal-weight sum of normalised objectives"
        return sel._replace(chosen_by=how), F, v
    s = rec.state
    F, v = np.asarray(s.F), np.asarray(s.violation)
    sel = pareto.select(np.asarray(s.X), F, v, np.asarray(s.rank))
    if sel.rep is not None:
        sel = sel._replace(chosen_by=sel.chosen_by + " (objectives normalised over the set)")
    return sel, F, v


def write_results(
    out: Path, settings: RunSettings, rec: RunRecord, sel, population, plots: bool
) -> dict[str, Any]:
    """Every results file of the folder; returns the gait reports for the summary."""
    from naogait_jax import io
    from naogait_jax.params import SEED_TABLE5, GaitParams

    hist = _history_arrays(rec.history)
    io.write_history_csv(out / io.HISTORY_FILE, hist)
    if rec.refine_history:
        ref_hist = _history_arrays(rec.refine_history)
        cols = list(ref_hist)
        io.write_csv(
            out / io.REFINE_HISTORY_FILE, cols, zip(*(ref_hist[c] for c in cols), strict=True)
        )
    io.write_pareto_csv(out / io.PARETO_FILE, sel.X, sel.F, sel.violation, sel.rep)
    with _timed("report_s"):  # one compiled program serves both gaits
        rep = io.gait_report(sel.rep_x, settings.gait)
        seed_x = np.asarray(GaitParams.to_array(SEED_TABLE5), sel.rep_x.dtype)
        seed = io.gait_report(seed_x, settings.gait)
    best = io.best_gait_record(sel, rep, seed, seed_x)
    best.update(algo=settings.algo, generation=rec.generation)
    io.atomic_write_json(out / io.BEST_GAIT_FILE, best)
    io.write_gait_exports(out, rep, settings.export.servo_kp, settings.export.servo_damping)
    if plots:
        with _timed("plots_s"):
            _write_plots(out, settings, hist, sel, population, rep, seed)
    return {"best": best, "rep": rep, "seed": seed}


def _write_plots(out: Path, settings, hist, sel, population, rep, seed) -> None:
    """The run's figures under out/plots; the representative's two (the slowest to draw) go to
    the plot worker if ``run_ga`` started one (``plot_worker``), the others are drawn here."""
    from naogait_jax import io, plot_worker
    from naogait_jax.robot import JOINT_LIMITS, JOINTS

    d = out / io.PLOTS_DIR
    d.mkdir(exist_ok=True)
    title = f"{settings.algo}, pop {settings.pop_size}, {settings.generations} generations"
    pareto = dict(
        population_F=population[0],
        population_violation=population[1],
        seed_F=seed["objectives"],
        rep_F=sel.rep_F,
        title=title,
    )
    traj = rep["traj"]
    ankles = traj["ankles"]
    here = [
        ("plot_pareto", (d / "pareto.png", sel.F, sel.rep), pareto),
        ("plot_history", (d / "hypervolume.png", hist), {"title": title}),
        ("plot_zmp", (d / "zmp.png", rep["plan"]), {"title": "representative gait: ZMP"}),
    ]
    there = [
        (
            "plot_joints",
            (d / "joints.png", traj["t"], traj["q"], JOINT_LIMITS, JOINTS),
            {"title": "representative gait: joint angles at 100 Hz"},
        ),
        (
            "plot_paths",
            (d / "paths.png", traj["t"], traj["hip"], ankles[:, 0], ankles[:, 1]),
            {"title": "representative gait: ankle and hip paths"},
        ),
    ]
    plot_worker.draw(there, here)


# ----------------------------------------------------------------------------- printing


def _table(rows: list[list[str]], header: list[str]) -> str:
    widths = [max(len(str(r[i])) for r in [header, *rows]) for i in range(len(header))]
    line = lambda r: "  ".join(str(c).rjust(w) for c, w in zip(r, widths, strict=True))
    return "\n".join([line(header), line(["-" * w for w in widths]), *map(line, rows)])


def print_summary(
    out: Path, settings: RunSettings, rec: RunRecord, res, reports: dict[str, Any],
    plots: bool = True,
) -> None:  # fmt: skip
    from naogait_jax import io
    from naogait_jax.params import SEED_TABLE5, SEED_TABLE5_OBJECTIVES

    n = len(res.X)
    print()
    print(
        f"Pareto set: {n} feasible non-dominated gait(s) after {rec.generation} generations "
        f"({settings.algo}, pop {settings.pop_size}, seed {settings.seed})"
    )
    if n:
        header = ["", "T s", "H mm", "Z1 mm", "Z2 mm", "Y mm", "Y1 mm", "S mm", "E J", "F_v s/m"]
        rows = []
        for i in range(min(n, 10)):
            x, f = res.X[i], res.F[i]
            rows.append(
                [
                    "*" if i == res.rep else str(i),
                    f"{x[0]:.3f}",
                    *(f"{v * 1e3:.2f}" for v in x[1:]),
                    f"{f[0] * 1e3:.2f}",
                    f"{f[1]:.4g}",
                    f"{f[2]:.4g}",
                ]
            )
        print(_table(rows, header))
        if n > 10:
            print(f"... {n - 10} more rows in pareto.csv")
    rep, seed = reports["rep"], reports["seed"]
    ours = io.seed_units(res.rep_F, rep["diagnostics"])
    theirs = io.seed_units(seed["objectives"], seed["diagnostics"])
    pub = SEED_TABLE5_OBJECTIVES
    sx = SEED_TABLE5
    print()
    print(f"Representative gait ({res.chosen_by}) beside the seed's Table 5:")
    f3 = lambda v: f"{v:.3f}"
    f2 = lambda v: f"{v:.2f}"
    rows = [["T [s]", f3(res.rep_x[0]), f3(sx.T), f3(sx.T)]]
    for j, name in enumerate(("H", "Z1", "Z2", "Y", "Y1"), start=1):
        rows.append([f"{name} [mm]", f2(res.rep_x[j] * 1e3), f2(sx[j] * 1e3), f2(sx[j] * 1e3)])
    rows += [
        ["S [mm]", f2(ours["S_mm"]), f2(pub["S_mm"]), f2(theirs["S_mm"])],
        ["E [J]", f"{ours['E_J']:.4g}", "-", f"{theirs['E_J']:.4g}"],
        [
            "E_torque [N mm] (seed's E)",
            f"{ours['E_torque_Nmm']:.5g}",
            f"{pub['E_Nmm']:.5g}",
            f"{theirs['E_torque_Nmm']:.5g}",
        ],
        [
            "F_v [s/m]",
            f"{ours['F_v_s_per_m']:.4g}",
            f"{pub['F_v'] * 1e3:.4g}",
            f"{theirs['F_v_s_per_m']:.4g}",
        ],
        [
            "F_v [s/mm]",
            f"{ours['F_v_s_per_mm']:.5f}",
            f"{pub['F_v']:.5f} (T/H {sx.T / (sx.H * 1e3):.5f})",
            f"{theirs['F_v_s_per_mm']:.5f}",
        ],
        ["violation (0 = feasible)", f"{res.rep_violation:.4g}", "-", f"{seed['violation']:.4g}"],
    ]
    print(_table(rows, ["", "ours", "Table 5 (published)", "Table 5 params, our model"]))
    print()
    print(
        f"Results in {out.resolve()}/:\n  config.json, run_info.json, pareto.csv, history.csv, "
        "best_gait.json, best_gait_joints.csv (100 Hz), best_gait_naoqi.json (ALMotion."
        "angleInterpolation), best_gait_commands.csv and best_gait_commands_naoqi.json (the "
        "servo commands with the load fed forward: play these on a robot)"
        + (", plots/*.png" if plots else "")
        + (", checkpoint.npz" if rec.state is not None else "")
        + (", refine_history.csv" if rec.refine_history else "")
    )


# ----------------------------------------------------------------------------- main


def _err(msg: str) -> None:
    print(f"{PROG}: error: {msg}", file=sys.stderr)


def _default_out() -> Path:
    return Path("runs") / _dt.datetime.now().strftime("%Y%m%d-%H%M%S")


_LOCK = None  # the open lock file of this process's run (released when the process ends)


def _lock_out(args: argparse.Namespace) -> Path:
    """The results folder, created if need be and locked for this process (an exclusive flock on
    its .naogait.lock, which the kernel drops when the process ends, killed or not: a stale lock
    file never blocks). UsageError naming the holder if another run has it."""
    global _LOCK
    from naogait_jax import io
    from naogait_jax.sharding import is_main_process

    if args.resume and not args.out:
        raise UsageError("--resume needs --out FOLDER (the run to continue)")
    out = Path(args.out) if args.out else _default_out()
    if args.resume and not out.is_dir():
        raise UsageError(f"nothing to resume: {str(out)!r} does not exist")
    if not is_main_process():
        return out  # process 0 alone writes the folder
    try:
        out.mkdir(parents=True, exist_ok=True)
        f = open(out / io.LOCK_NAME, "a+")  # noqa: SIM115 (held open for the run's life)
    except OSError as e:
        raise UsageError(f"cannot write the results folder {str(out)!r}: {e}") from None
    try:
        import fcntl
    except ImportError:  # no flock here (Windows): one run a folder is then the user's care
        _LOCK = f
        return out
    try:
        fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        f.seek(0)
        holder = f.read().strip() or "another process"
        f.close()
        raise UsageError(f"{str(out)!r} is in use by another run ({holder})") from None
    f.seek(0)
    f.truncate()
    f.write(f"pid {os.getpid()} on {socket.gethostname()}, since {_dt.datetime.now():%H:%M:%S}")
    f.flush()
    _LOCK = f
    return out


def _prepare_out(
    args: argparse.Namespace, out: Path, settings: RunSettings | None = None
) -> tuple[Path, RunSettings]:
    """Settings for the (locked) folder: `settings` (resolved from the arguments), or on
    --resume the saved config.json's."""
    from naogait_jax import io

    if args.resume:
        cfg = out / io.CONFIG_FILE
        if not cfg.exists():
            raise UsageError(f"nothing to resume: {str(cfg)!r} does not exist")
        saved = settings_from_dict(_read_json(cfg, "saved config"), RunSettings(), str(cfg))
        if args.config or args.preset:
            raise UsageError("--resume uses the saved config.json; drop --config and --preset")
        over = _cli_overrides(args)
        for key, value in over.items():
            if key != "generations" and getattr(saved, key) != value:
                raise UsageError(
                    f"--resume continues the saved settings: {key} is "
                    f"{getattr(saved, key)!r} there, not {value!r}"
                )
        settings = dataclasses.replace(
            saved, generations=over.get("generations", saved.generations)
        )
        validate_settings(settings)
        return out, settings
    settings = resolve_settings(args) if settings is None else settings
    if (out / io.CONFIG_FILE).exists() or (out / io.CHECKPOINT_FILE).exists():
        if not args.force:
            raise UsageError(
                f"{str(out)!r} already holds a run; use --resume to continue it, "
                "--force to overwrite it, or another --out"
            )
        from naogait_jax.sharding import is_main_process

        if is_main_process():
            _remove_results(out)
    return out, settings


def _remove_results(out: Path) -> None:
    """--force: remove the files a run writes (only those), so no stale file survives."""
    from naogait_jax import io

    names = [v for k, v in vars(io).items() if k.endswith("_FILE") and isinstance(v, str)]
    for name in names:
        (out / name).unlink(missing_ok=True)
    plots = out / io.PLOTS_DIR
    if plots.is_dir():
        for png in plots.glob("*.png"):
            png.unlink()


def _check_verify_available() -> None:
    if importlib.util.find_spec("naogait_jax.verify") is None:
        raise UsageError(
            "--verify needs naogait_jax.verify (dynamic verification), which is "
            "not available in this installation"
        )
    from naogait_jax.model import model_path

    path = model_path()
    if not path.exists():
        raise UsageError(
            f"--verify needs the MuJoCo model {str(path)!r}, which does not exist "
            "(python scripts/make_model.py writes it)"
        )


def _write_run_info(out: Path, settings: RunSettings, rec: RunRecord, argv, cache) -> None:
    import jax

    from naogait_jax import io

    info = {
        "status": rec.status,
        "generation": rec.generation,
        "generations": settings.generations,
        "elapsed_s": rec.elapsed,
        "ref_point": None if rec.ref_point is None else list(map(float, rec.ref_point)),
        "ref_point_units": "S m, E J, F_v s/m (hypervolume in m J s/m)",
        "command": [PROG, *argv],
        "jax_version": jax.__version__,
        "device": str(jax.devices()[0].device_kind),
        "devices": rec.n_devices,
        "compilation_cache": cache,
        "timings_s": {k: round(v, 3) for k, v in TIMINGS.items()},
        "written_at": _dt.datetime.now().isoformat(timespec="seconds"),
    }
    io.atomic_write_json(out / io.RUN_INFO_FILE, info)


def _install_sigterm() -> None:
    # SIGTERM (e.g. from a job scheduler) ends the run like Ctrl-C: results of the last chunk.
    def handler(signum, frame):
        raise KeyboardInterrupt

    try:
        signal.signal(signal.SIGTERM, handler)
    except ValueError:  # not in the main thread
        pass


def _run(args: argparse.Namespace, argv: Sequence[str]) -> int:
    from naogait_jax import io

    TIMINGS.clear()
    init_distributed(args)  # before anything touches a device
    settings = None if args.resume else resolve_settings(args)  # bad input: nothing created
    out = _lock_out(args)  # held for the run's whole life: one run a folder
    out, settings = _prepare_out(args, out, settings)
    if args.verify:
        _check_verify_available()
    try:
        io.check_writable(out)
    except OSError as e:
        raise UsageError(str(e)) from None
    cache = setup_jax(settings.x64)
    devices, note = choose_devices(args.devices, settings.pop_size)
    source = out  # where --resume reads the checkpoint
    if args.distributed:
        import jax

        if jax.process_index() != 0:
            # Every process runs the same program; process 0 alone writes the results folder.
            import tempfile

            out = Path(tempfile.mkdtemp(prefix=f"naogait_process{jax.process_index()}_"))
            args.quiet = True
            args.verify = False
    if note and not args.quiet:
        print(f"[{PROG}] {note}", file=sys.stderr)
    rec: RunRecord | None = None
    if args.resume and settings.algo in GA_ALGORITHMS:
        rec = load_checkpoint(source, settings)  # every check passes before anything is written
    io.atomic_write_json(out / io.CONFIG_FILE, settings.to_dict())
    if args.verbose and not args.quiet:
        print(json.dumps(io.to_jsonable(settings.to_dict()), indent=2))
    elif not args.quiet:
        print(
            f"[{PROG}] {settings.algo}, population {settings.pop_size}, "
            f"{settings.generations} generations, seed {settings.seed}; every setting in "
            f"{out / io.CONFIG_FILE} (--verbose prints them)"
        )
    _install_sigterm()

    try:
        if settings.algo in GA_ALGORITHMS:
            if rec is not None and not args.quiet:
                print(f"[{PROG}] resuming {out} at generation {rec.generation}", file=sys.stderr)
            rec = run_ga(
                settings,
                out,
                rec,
                args.quiet,
                args.stop_after_gens,
                precompile=cache is not None,
                devices=devices,
                preload=() if args.no_plots else ("naogait_jax.plots",),
                plot_worker=not args.no_plots,
            )
        else:
            rec = run_es_baseline(settings, args.quiet)
    except KeyboardInterrupt as e:
        rec = getattr(e, "record", None)
        if rec is None or (rec.state is None and rec.es_result is None):
            _err("interrupted before the first generation finished; nothing to write")
            return 130
        # A second Ctrl-C would land wherever Python is (a JAX gc callback prints its traceback)
        # and could tear the results: the few seconds of writing go on, SIGTERM still stops.
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        print(
            f"\n[{PROG}] interrupted: writing the results of generation {rec.generation} "
            f"(resume with --resume --out {out}; Ctrl-C again is ignored until written)",
            file=sys.stderr,
        )
    _write_run_info(out, settings, rec, argv, cache)
    if rec.status == "stopped":
        print(
            f"[{PROG}] stopped after generation {rec.generation} (--stop-after-gens); "
            f"checkpoint in {out}",
            file=sys.stderr,
        )
        return 3
    try:
        res, *population = extract_results(settings, rec)
        reports = write_results(out, settings, rec, res, population, not args.no_plots)
    except KeyboardInterrupt:
        _err(
            f"interrupted while writing the results; the checkpoint in {out} is complete: "
            "rerun with --resume"
        )
        return 130
    TIMINGS["total_s"] = time.perf_counter() - _T_IMPORT
    _write_run_info(out, settings, rec, argv, cache)
    if not args.quiet:
        print_summary(out, settings, rec, res, reports, plots=not args.no_plots)
        print("Wall times [s]: " + ", ".join(f"{k[:-2]} {v:.1f}" for k, v in TIMINGS.items()))
    if rec.status == "interrupted":
        return 130
    if args.verify:
        import inspect

        verify = importlib.import_module("naogait_jax.verify")
        kwargs = {}
        if "verbose" in inspect.signature(verify.verify_results).parameters:
            kwargs["verbose"] = not args.quiet
        try:
            with _timed("verify_s"):
                summary = verify.verify_results(out, **kwargs)
        except getattr(verify, "ResultsError", ()) as e:
            _err(f"verification failed: {e}")
            return 1
        rep = (summary or {}).get("representative") or {}
        if rep.get("changed") and rep.get("pareto_row") is not None and res.rep is not None:
            # The planner's representative does not walk: export the one that does.
            i = int(rep["pareto_row"])
            res = res._replace(
                rep=i, rep_x=res.X[i], rep_F=res.F[i], rep_violation=float(res.violation[i]),
                chosen_by=rep["chosen_by"],
            )  # fmt: skip
            write_results(out, settings, rec, res, population, not args.no_plots)
            if not args.quiet:
                print(
                    f"[{PROG}] the planner's representative does not walk in simulation: "
                    f"best_gait.* now export Pareto row {i}, which walks"
                )
        _write_run_info(out, settings, rec, argv, cache)
        if not args.quiet and summary is not None:
            print(f"[{PROG}] dynamic verification written to {out.resolve()}/ (verify.*)")
    return 0


def _compiles_pending() -> bool:
    import threading

    return any(t.name.startswith("precompile-") and t.is_alive() for t in threading.enumerate())


def _unlock(code: int) -> int:
    """Release the results folder's lock (main() called from Python returns; a process that
    ends drops it by itself)."""
    global _LOCK
    if _LOCK is not None:
        _LOCK.close()
        _LOCK = None
    return code


def _leave(code: int) -> int:
    """Exit now if a background compile is still running (leaving early: an error, Ctrl-C,
    --stop-after-gens): XLA aborts the interpreter's teardown under a compiling thread.

    From here on Ctrl-C is ignored: the results are written, and a second Ctrl-C pressed just
    after the first would otherwise land in an atexit handler and print its traceback."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if _compiles_pending():
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    return code


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``naogait-run-ga`` and scripts/run_ga.py; returns the exit code.

    Called without ``argv`` (as the program) it may end the process itself when leaving
    early, see :func:`_leave`; with ``argv`` (from Python) it always returns.
    """
    as_program = argv is None
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(list_baselines=any(a in ("-h", "--help") for a in argv))
    try:
        args = parser.parse_args(argv)
    except SystemExit as e:  # argparse: --help (0) or a bad argument (2, one line)
        return int(e.code or 0) if not isinstance(e.code, str) else 2
    leave = _leave if as_program else _unlock
    sigint = signal.getsignal(signal.SIGINT)  # restored for a caller from Python
    if args.devices is not None:
        split_host(args.devices)
    try:
        return leave(_run(args, argv))
    except UsageError as e:
        _err(str(e))
        return leave(2)
    except KeyboardInterrupt:
        _err("interrupted")
        return leave(130)
    except Exception:
        if as_program and _compiles_pending():
            import traceback

            traceback.print_exc()
            return leave(1)
        raise
    finally:
        if not as_program:
            _unlock(0)
            with contextlib.suppress(ValueError):  # outside the main thread: never changed
                signal.signal(signal.SIGINT, sigint)


if __name__ == "__main__":
    sys.exit(main())
