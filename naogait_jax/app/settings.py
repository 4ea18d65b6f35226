"""Run settings: defaults, the JSON config layers, validation and the command-line parser."""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
from pathlib import Path
from typing import Any

PROG = "naogait-run-ga"
GA_ALGORITHMS: tuple[str, ...] = ("nsga2", "nsga2+refine", "hybrid")


class UsageError(Exception):
    """Bad arguments or settings: reported as one line on stderr, exit code 2."""


def es_algorithms() -> tuple[str, ...]:
    """Names of the evosax baselines (empty if evosax cannot be imported)."""
    try:
        from naogait_jax.optim.es import ES_ALGORITHMS
    except ImportError:
        return ()
    return tuple(ES_ALGORITHMS)


# ----------------------------------------------------------------------------- settings


@dataclasses.dataclass(frozen=True)
class RefineSettings:
    """Gradient refinement of the final Pareto set (``--algo nsga2+refine``), optax Adam.

    steps: gradient steps; learning_rate: Adam step as a fraction of each bound's width;
    penalty: weight of the violation penalty; eps, temperature: see naogait_jax.optim.refine;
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
    (`naogait_jax.sim.servo.servo_gains`). A real NAO's differ from the model's: measure them."""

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
class RobustSettings:
    """Randomised rollouts in the loop (``--robust K``, naogait_jax.sim.robustness): each
    generation every otherwise feasible gait walks n_rollouts times on robots drawn once for the
    run from its seed (the default perturbations), with the balance controller and
    steady_steps steady steps; a gait whose share of walks falls short of min_robustness is
    infeasible by the shortfall (added to its violation). n_rollouts 0: off.

    select (``--robust-select K``): after the search, every Pareto gait walks K times on the
    randomised robots of the run's seed (10 steady steps, the balance controller), pareto.csv
    gets the shares as its robustness column and the representative is the knee point of the
    gaits that reach min_robustness (of the whole set if none does). The affordable robust
    search: one batch of rollouts for the front instead of one a generation. 0: off."""

    n_rollouts: int = 0
    min_robustness: float = 0.9
    steady_steps: int = 4
    select: int = 0


@dataclasses.dataclass(frozen=True)
class ESSettings:
    """evosax baselines on an equal-weight sum of normalised objectives (naogait_jax.optim.es)."""

    penalty: float = 100.0
    bound_penalty: float = 1.0
    std_init: float = 0.2


def _default_nsga2():
    from naogait_jax.optim.nsga2 import DEFAULT_PRESET

    return DEFAULT_PRESET.config


def _default_gait():
    from naogait_jax.gait.params import GaitConfig

    return GaitConfig()


def _default_preset():
    from naogait_jax.optim.nsga2 import DEFAULT_PRESET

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
    robust: RobustSettings = dataclasses.field(default_factory=RobustSettings)

    def to_dict(self) -> dict[str, Any]:
        """The settings as config.json holds them, with a "resolved" section: what the family
        defaults (the gait's None fields) and the balance controller came to. It is derived,
        for a reader: `settings_from_dict` ignores it."""
        from naogait_jax.sim import servo

        d = dataclasses.asdict(self)
        d[RESOLVED] = {
            "gait": {"double_support_fraction": self.gait.beta, "swing_profile": self.gait.swing},
            "balance_gains": servo.family_gains(self.gait)._asdict(),
        }
        return d


def _section_classes() -> dict[str, type]:
    from naogait_jax.gait.params import GaitConfig
    from naogait_jax.optim.nsga2 import NSGA2Config

    return {
        "gait": GaitConfig,
        "nsga2": NSGA2Config,
        "refine": RefineSettings,
        "hybrid": HybridSettings,
        "es": ESSettings,
        "export": ExportSettings,
        "robust": RobustSettings,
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


RESOLVED = "resolved"  # config.json's derived section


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
        if key == RESOLVED:  # derived from the sections (`RunSettings.to_dict`), not a setting
            continue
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
    r = s.robust
    if r.n_rollouts < 0 or r.select < 0 or not 0 < r.min_robustness <= 1 or r.steady_steps < 1:
        raise UsageError(
            "robust: n_rollouts >= 0, select >= 0, 0 < min_robustness <= 1, steady_steps >= 1"
        )
    if r.n_rollouts and s.algo != "nsga2":
        raise UsageError(f"--robust works with --algo nsga2 only, not {s.algo}")
    from naogait_jax.optim.nsga2 import check_config

    try:
        check_config(s.nsga2)  # the engine's own checks, before compiling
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
    evosax, which is slow to import, so main() asks for it only when help is shown)."""
    baselines = ", ".join(es_algorithms()) if list_baselines else "see naogait_jax.optim.es"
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
    p.add_argument(
        "--robust",
        type=_nonneg_int,
        metavar="K",
        help="roll every feasible gait out K times on randomised robots each generation and "
        "keep those that walk in at least robust.min_robustness (0.9) of them",
    )
    p.add_argument(
        "--robust-select",
        type=_nonneg_int,
        metavar="K",
        help="after the search, roll every Pareto gait out K times on randomised robots, write "
        "the shares to pareto.csv and choose the representative among the gaits that walk in "
        "at least robust.min_robustness of them",
    )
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
    p.add_argument(
        "--hip-path",
        choices=("seed", "preview"),
        help="the hip's horizontal path: 'seed' (the thesis' quintic sway, its bounds) or "
        "'preview' (planned from a ZMP reference on the linear inverted pendulum, with the "
        "fast-walking bounds, steps from 0.25 s, and by default the cruise swing with a double "
        "support of 0.1 of a step); the config's gait.hip_path",
    )
    p.add_argument("--no-plots", action="store_true", help="skip the figures")
    p.add_argument("--quiet", action="store_true", help="no progress bar or tables")
    p.add_argument("--verbose", action="store_true", help="print every setting before the run")
    p.add_argument("--stop-after-gens", type=_positive_int, metavar="G", help=argparse.SUPPRESS)
    return p


def cli_overrides(args: argparse.Namespace) -> dict[str, Any]:
    pairs = {
        "pop_size": args.pop,
        "generations": args.gens,
        "seed": args.seed,
        "algo": args.algo,
        "checkpoint_every": args.checkpoint_every,
        "chunk": args.chunk,
    }
    return {k: v for k, v in pairs.items() if v is not None}


def read_json(path: str | Path, what: str) -> Any:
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
        from naogait_jax.optim.nsga2 import PRESETS

        if args.preset not in PRESETS:
            raise UsageError(f"unknown preset {args.preset!r}; valid: {', '.join(PRESETS)}")
        p = PRESETS[args.preset]
        s = dataclasses.replace(s, nsga2=p.config, pop_size=p.pop_size, generations=p.generations)
    if args.config:
        s = settings_from_dict(read_json(args.config, "config file"), s, args.config)
    s = dataclasses.replace(s, **cli_overrides(args))
    if getattr(args, "hip_path", None) is not None:
        try:
            s = dataclasses.replace(s, gait=s.gait.replace(hip_path=args.hip_path))
        except ValueError as e:  # the dataclass's own validation (GaitConfig)
            raise UsageError(f"gait: {e}") from None
    if getattr(args, "robust", None) is not None:
        s = dataclasses.replace(s, robust=dataclasses.replace(s.robust, n_rollouts=args.robust))
    if getattr(args, "robust_select", None) is not None:
        s = dataclasses.replace(s, robust=dataclasses.replace(s.robust, select=args.robust_select))
    validate_settings(s)
    return s
