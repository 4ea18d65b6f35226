"""The command line: optimise NAO gaits and write a results folder (``naogait-run-ga``).

``python scripts/run_ga.py --pop 100`` runs NSGA-II with the default preset
(:data:`naogait_jax.optim.nsga2.DEFAULT_PRESET`; ``--preset seed`` gives the thesis' crossover
0.7, mutation 0.01 per gene, generation gap 0.95) on the gait problem
(:mod:`naogait_jax.gait.problem`) and writes the folder described in :mod:`naogait_jax.app.io`.
This module is the entry point alone; the application is composed of:

- :mod:`~naogait_jax.app.settings`: defaults < ``--preset`` < ``--config FILE`` < options, the
  validation and the parser; the resolved settings are saved as ``config.json``, which
  ``--config`` accepts again;
- :mod:`~naogait_jax.app.devices`: float64, the compilation cache, host devices, distributed runs;
- :mod:`~naogait_jax.app.runner`: the generations in checkpointed chunks (and the refinement
  variants, the evosax baselines); :mod:`~naogait_jax.app.record`: the run's record and its
  checkpoints;
- :mod:`~naogait_jax.app.report`: the results files, figures and the printed summary;
  :mod:`~naogait_jax.app.verify`: ``--verify``'s simulation.

Here: one run a folder (an exclusive lock held for the run's life), nothing written before every
check has passed, ``--resume``/``--force``, Ctrl-C and SIGTERM, and the exit codes. Every
generation's randomness is ``fold_in(run_key, g)``, so a run resumed from a checkpoint ends
bitwise where an uninterrupted run ends. Ctrl-C (or SIGTERM) lets the running chunk finish,
writes the results and exits 130; a second Ctrl-C stops at once with the last finished chunk's
results.

Exit codes: 0 done; 2 bad arguments or settings (one line on stderr); 3 stopped by
``--stop-after-gens`` (a testing hook that leaves the folder as a killed run would);
130 interrupted.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import datetime as _dt
import json
import os
import signal
import socket
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from naogait_jax.app.devices import choose_devices, init_distributed, setup_jax, split_host
from naogait_jax.app.record import TIMINGS, RunRecord, load_checkpoint, timed
from naogait_jax.app.report import extract_results, print_summary, write_results
from naogait_jax.app.runner import run_es_baseline, run_ga
from naogait_jax.app.settings import (
    GA_ALGORITHMS,
    PROG,
    RunSettings,
    UsageError,
    build_parser,
    cli_overrides,
    read_json,
    resolve_settings,
    settings_from_dict,
    validate_settings,
)

_T_IMPORT = time.perf_counter()  # the CLI's import: total_s counts from here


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
    from naogait_jax.app import io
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
    from naogait_jax.app import io

    if args.resume:
        cfg = out / io.CONFIG_FILE
        if not cfg.exists():
            raise UsageError(f"nothing to resume: {str(cfg)!r} does not exist")
        saved = settings_from_dict(read_json(cfg, "saved config"), RunSettings(), str(cfg))
        if args.config or args.preset:
            raise UsageError("--resume uses the saved config.json; drop --config and --preset")
        over = cli_overrides(args)
        if args.robust is not None:
            over["robust"] = dataclasses.replace(saved.robust, n_rollouts=args.robust)
        if args.robust_select is not None:
            over["robust"] = dataclasses.replace(
                over.get("robust", saved.robust), select=args.robust_select
            )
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
    from naogait_jax.app import io

    names = [v for k, v in vars(io).items() if k.endswith("_FILE") and isinstance(v, str)]
    for name in names:
        (out / name).unlink(missing_ok=True)
    plots = out / io.PLOTS_DIR
    if plots.is_dir():
        for png in plots.glob("*.png"):
            png.unlink()


def _check_verify_available() -> None:
    from naogait_jax.sim.model import model_file

    try:
        model_file()
    except FileNotFoundError as e:
        raise UsageError(f"--verify needs the MuJoCo model: {e}") from None


def _write_run_info(out: Path, settings: RunSettings, rec: RunRecord, argv, cache) -> None:
    import jax

    from naogait_jax.app import io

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
    from naogait_jax.app import io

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
        g = settings.gait
        print(
            f"[{PROG}] {settings.algo}, population {settings.pop_size}, "
            f"{settings.generations} generations, seed {settings.seed}; hip path "
            f"{g.hip_path} ({g.swing} swing, double support {g.beta:g} of a step); every "
            f"setting in {out / io.CONFIG_FILE} (--verbose prints them)"
        )
    _install_sigterm()

    try:
        if settings.algo in GA_ALGORITHMS:
            if rec is not None and not args.quiet:
                print(f"[{PROG}] resuming {out} at generation {rec.generation}", file=sys.stderr)
            rec = run_ga(settings, out, rec, args.quiet, args.stop_after_gens, devices=devices)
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
        if settings.robust.select and not args.quiet:
            print(f"[{PROG}] robustness of the {len(res.X)} Pareto gaits on "
                  f"{settings.robust.select} randomised robots ...", flush=True)  # fmt: skip
        reports = write_results(out, settings, rec, res, population, not args.no_plots)
        res = reports["selection"]  # --robust-select may have chosen another representative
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
        from naogait_jax.app import verify

        try:
            with timed("verify_s"):
                summary = verify.verify_results(out, verbose=not args.quiet)
        except verify.ResultsError as e:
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
            write_results(out, settings, rec, res, population, not args.no_plots,
                          robustness=reports["robustness"])  # fmt: skip
            if not args.quiet:
                print(
                    f"[{PROG}] the planner's representative does not walk in simulation: "
                    f"best_gait.* now export Pareto row {i}, which walks"
                )
        _write_run_info(out, settings, rec, argv, cache)
        if not args.quiet and summary is not None:
            print(f"[{PROG}] dynamic verification written to {out.resolve()}/ (verify.*)")
    return 0


def _unlock(code: int) -> int:
    """Release the results folder's lock (main() called from Python returns; a process that
    ends drops it by itself)."""
    global _LOCK
    if _LOCK is not None:
        _LOCK.close()
        _LOCK = None
    return code


def _leave(code: int) -> int:
    """From here on Ctrl-C is ignored: the results are written, and a second Ctrl-C pressed just
    after the first would otherwise land in an atexit handler and print its traceback."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    return code


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``naogait-run-ga`` and scripts/run_ga.py; returns the exit code.

    Called without ``argv`` (as the program) Ctrl-C is ignored once it leaves (:func:`_leave`);
    with ``argv`` (from Python) the folder's lock and the SIGINT handler are given back.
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
    finally:
        if not as_program:
            _unlock(0)
            with contextlib.suppress(ValueError):  # outside the main thread: never changed
                signal.signal(signal.SIGINT, sigint)


if __name__ == "__main__":
    sys.exit(main())
