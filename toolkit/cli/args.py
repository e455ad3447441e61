"""Argument checks shared by every command of ``python -m toolkit`` and every study script.

Every command and script reports a bad argument as one line on stderr with exit
status 2 (:class:`Parser`). One check per kind of argument, used as an argparse
``type=``: seeds (:func:`seed_int`), budgets, runs, jobs and counts (:func:`budget_int`,
:func:`runs_int`, :func:`jobs_int`, :func:`count_int`), steps and horizons
(:func:`positive_float`), gains, weights and set-points (:func:`float_list`), plants
and plant files (:func:`plant_arg`), names (:func:`names`). Each has a documented
upper limit (``MAX_*``), so that a typo of a few zeros is an error, not a run of a
week. A loop's steps, horizon and plant are checked together by
:func:`check_loop` before anything is built, and a refusal of the library
(:class:`toolkit.loop.limits.LimitError`) is spelled with the command line's options
(:data:`CLI_SPELLING`). Progress lines, signals and exit statuses of a running study are
the study stage's (:mod:`toolkit.study.console`).
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import sys
import warnings

__all__ = ["Parser", "names", "positive_int", "nonneg_int", "seed_int", "budget_int", "runs_int", "jobs_int",
           "count_int", "positive_float", "float_list", "plant_arg", "check_loop", "spelled", "one_line_warnings",
           "CLI_SPELLING", "first_line", "add_stability_flags", "stability_mode", "add_polish_flags", "polish_options",
           "add_cluster_flags", "add_worker_flags", "study_executor", "fraction", "perturb_kinds", "models_spec",
           "add_robust_flags", "robust_requested", "model_set", "guard_models_spec", "guard_model_set", "add_refine_flags", "refine_options", "rounds_int", "refine_rounds"]

#: Largest accepted seed (numpy's seeds are unbounded; 2**64 - 1 keeps every record an unsigned 64-bit int).
MAX_SEED = 2**64 - 1
#: Most cost evaluations of one optimizer run (``DEFAULT_BUDGET`` is 8000).
MAX_BUDGET = 10**8
#: Most runs per plant and algorithm.
MAX_RUNS = 10_000
#: Most worker processes.
MAX_JOBS = 256
#: Most items of any other count (sampled corners, ...).
MAX_COUNT = 1_000_000

#: How the command line spells the options a library message names (see :func:`spelled`).
CLI_SPELLING = {"step": "--step", "horizon": "--horizon", "backend_vm": "--backend vm",
                "weights": "--weights", "setpoints": "--setpoints"}


class Parser(argparse.ArgumentParser):
    """Bad arguments: one line on stderr, exit status 2."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message}\n")


def names(text: str, what: str, allowed: dict[str, str]) -> list[str]:
    """Comma-separated names, looked up in ``allowed`` (lower-case spelling -> canonical name).

    Duplicates are dropped, order is kept. Raises ``argparse.ArgumentTypeError``
    naming the first unknown item, or when no name is given.
    """
    out = []
    for item in text.split(","):
        item = item.strip()
        if not item:
            continue
        key = allowed.get(item.lower())
        if key is None:
            raise argparse.ArgumentTypeError(
                f"unknown {what} {item!r} (choose from {', '.join(sorted(set(allowed.values())))})")
        if key not in out:
            out.append(key)
    if not out:
        raise argparse.ArgumentTypeError(f"no {what} given")
    return out


def _int(text: str, least: int, what: str, most: int | None = None) -> int:
    try:
        v = int(text)
    except (TypeError, ValueError):
        raise argparse.ArgumentTypeError(f"expected a {what} integer, got {text!r}") from None
    if v < least:
        raise argparse.ArgumentTypeError(f"expected a {what} integer, got {v}")
    if most is not None and v > most:
        digits = len(str(v))
        raise argparse.ArgumentTypeError(f"an integer of {digits} digits is above the limit {most}" if digits > 20
                                         else f"{v} is above the limit {most}")
    return v


def positive_int(text: str) -> int:
    """An integer ``>= 1`` (argparse ``type=``), at most :data:`MAX_COUNT`."""
    return _int(text, 1, "positive", MAX_COUNT)


def nonneg_int(text: str) -> int:
    """An integer ``>= 0`` (argparse ``type=``), at most :data:`MAX_COUNT`."""
    return _int(text, 0, "non-negative", MAX_COUNT)


def seed_int(text: str) -> int:
    """A seed: an integer from 0 to :data:`MAX_SEED` (argparse ``type=``)."""
    return _int(text, 0, "non-negative", MAX_SEED)


def budget_int(text: str) -> int:
    """Cost evaluations of one run: 1 to :data:`MAX_BUDGET` (argparse ``type=``)."""
    return _int(text, 1, "positive", MAX_BUDGET)


def runs_int(text: str) -> int:
    """Runs per plant and algorithm: 1 to :data:`MAX_RUNS` (argparse ``type=``)."""
    return _int(text, 1, "positive", MAX_RUNS)


def jobs_int(text: str) -> int:
    """Worker processes: 1 to :data:`MAX_JOBS` (argparse ``type=``)."""
    return _int(text, 1, "positive", MAX_JOBS)


def count_int(text: str) -> int:
    """Any other count (sampled corners, ...): 1 to :data:`MAX_COUNT` (argparse ``type=``)."""
    return _int(text, 1, "positive", MAX_COUNT)


def positive_float(text: str) -> float:
    """A positive finite number (steps, horizons; argparse ``type=``)."""
    try:
        v = float(text)
    except (TypeError, ValueError):
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return v


def float_list(text: str) -> list[float]:
    """Comma-separated finite numbers (gains, weights, set-points; argparse ``type=``).

    How many there must be is the library's check (it knows the plant).
    """
    out = []
    for item in text.split(","):
        try:
            v = float(item)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{item.strip()!r} is not a number") from None
        if not math.isfinite(v):
            raise argparse.ArgumentTypeError(f"{item.strip()!r} is not finite")
        out.append(v)
    return out


def plant_arg(text: str):
    """A :class:`toolkit.Plant` from a catalogue name, alias or TOML plant file (argparse ``type=``)."""
    from .. import PlantError, load_plant
    try:
        return load_plant(text)
    except PlantError as e:
        raise argparse.ArgumentTypeError(first_line(e)) from None


def first_line(exc: BaseException) -> str:
    """The first line of an exception's message (its type name when it has none)."""
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def spelled(exc: BaseException, spelling: dict | None = None) -> str:
    """One line for a user error, the options spelled the command line's way (default :data:`CLI_SPELLING`)."""
    return exc.spelled(spelling or CLI_SPELLING) if hasattr(exc, "spelled") else first_line(exc)


def check_loop(plant, step: float, horizon: float | None, *, backend: str = "auto",
               spelling: dict | None = None) -> tuple[str | None, list]:
    """Check a plant's loop at ``step`` over ``horizon`` before a study builds it (in its workers).

    The checks are :class:`toolkit.Problem`'s own (it builds nothing until it is called).

    Parameters
    ----------
    plant : Plant
    step : float or None
        None: the plant's default step.
    horizon : float or None
        None: the plant's study horizon.
    backend : {"auto", "compiled", "vm"}
    spelling : dict, optional
        How the script spells the options (default :data:`CLI_SPELLING`).

    Returns
    -------
    (str or None, list of str)
        The one-line error in the script's spelling (None if none) and the notices.
    """
    from .. import Problem
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            Problem(plant, step=step, horizon=horizon, backend=backend)
        except ValueError as e:
            return spelled(e, spelling), []
    return None, [first_line(w.message) for w in caught]


@contextlib.contextmanager
def one_line_warnings():
    """Within: every warning is one line on stderr, ``note: <message>`` (no file, line or source)."""
    old = warnings.showwarning

    def show(message, category, filename, lineno, file=None, line=None):
        print(f"note: {first_line(message)}", file=sys.stderr, flush=True)

    warnings.showwarning = show
    try:
        yield
    finally:
        warnings.showwarning = old


def add_stability_flags(parser: argparse.ArgumentParser) -> None:
    """``--allow-unstable`` and ``--settle``, mutually exclusive (see :func:`stability_mode`)."""
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--allow-unstable", action="store_true",
                       help="minimize the paper's plain cost, which can prefer slowly unstable gains "
                            "(default: only closed-loop stable gains are accepted)")
    group.add_argument("--settle", action="store_true",
                       help="accept only gains whose every closed-loop mode decays with a time constant of "
                            "at most the horizon")


def stability_mode(args) -> str:
    """The ``stability`` of :func:`toolkit.run_study` chosen by :func:`add_stability_flags`."""
    return "ignore" if args.allow_unstable else "settle" if args.settle else "require"


def add_polish_flags(parser: argparse.ArgumentParser) -> None:
    """``--linear-solver NAME`` and ``--ipopt NAME=VALUE`` (repeatable): see :func:`polish_options`."""
    parser.add_argument("--linear-solver", metavar="NAME",
                        help="Ipopt's linear solver for the polish (default: Ipopt's, MUMPS in the casadi "
                             "wheel; spral; HSL's ma27, ma57, ... where libhsl is installed)")
    parser.add_argument("--ipopt", action="append", default=[], metavar="NAME=VALUE",
                        help="an Ipopt option for the polish, by Ipopt's name (e.g. acceptable_tol=1e-8, "
                             "hsllib=/opt/hsl/lib/libcoinhsl.so); repeatable")


def polish_options(args) -> dict:
    """The ``polish_options`` of :func:`toolkit.tune` from :func:`add_polish_flags`'s flags.

    Values read as int, else float, else str. Raises ``argparse.ArgumentTypeError``
    for an item without ``=``; the options themselves are checked by the polish.
    """
    out = {}
    for item in args.ipopt:
        name, eq, value = item.partition("=")
        if not eq or not name.strip():
            raise argparse.ArgumentTypeError(f"--ipopt expects NAME=VALUE, got {item!r}")
        out[name.strip()] = _number_or_text(value.strip())
    if args.linear_solver is not None:
        out["linear_solver"] = args.linear_solver
    return out


def _number_or_text(text: str):
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def add_cluster_flags(parser: argparse.ArgumentParser) -> None:
    """``--scheduler ADDRESS`` and ``--local-cluster N``, mutually exclusive (see :func:`study_executor`).

    The script's own ``--jobs`` must default to None (:func:`study_executor` resolves it)."""
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--scheduler", metavar="ADDRESS", default=None,
                       help="run the units on the Dask cluster of this scheduler (e.g. tcp://10.0.0.5:8786; "
                            "workers: dask worker ADDRESS --nthreads 1); the results are written here")
    group.add_argument("--local-cluster", metavar="N", type=jobs_int, default=None,
                       help="run the units on a Dask LocalCluster of N single-threaded worker processes "
                            "started here")


def add_worker_flags(parser: argparse.ArgumentParser,
                     seed_help: str = "root seed (seed0) of every unit's seed (default 0)") -> None:
    """``--jobs N``, the cluster flags (:func:`add_cluster_flags`) and ``--seed S`` (the root seed of
    every unit's seed, described by ``seed_help``) of a study script."""
    parser.add_argument("--jobs", type=jobs_int, default=None,
                        help=f"worker processes of the local pool (default: the CPU count, {os.cpu_count() or 1})")
    add_cluster_flags(parser)
    parser.add_argument("--seed", type=seed_int, default=0, help=seed_help)


@contextlib.contextmanager
def study_executor(args, parser: argparse.ArgumentParser):
    """``(executor, jobs)`` for a study script's units, chosen by :func:`add_cluster_flags` and ``--jobs``.

    Without a cluster flag: ``(None, jobs)``, the runner's local process pool of ``--jobs``
    workers (default: the CPU count). With one: the Dask executor
    (:func:`toolkit.study.cluster.cluster_executor`) and its number of workers when it
    connected, for the study's records; ``--jobs`` with a cluster flag is an error (the
    workers decide). An unreachable scheduler ends the script with one line and exit
    status 2; one lost while units run, with one line and exit status 1 (finished units
    stay on disk).
    """
    scheduler, local = getattr(args, "scheduler", None), getattr(args, "local_cluster", None)
    if scheduler is None and local is None:
        yield None, args.jobs or os.cpu_count() or 1
        return
    if args.jobs is not None:
        parser.error(f"--jobs is for the local process pool; with {'--scheduler' if scheduler else '--local-cluster'} "
                     "the cluster's workers run the units")
    from ..study.cluster import ClusterError, cluster_executor, worker_count
    where = f"the Dask scheduler at {scheduler}" if scheduler else f"a local Dask cluster of {local} workers"
    print(f"cluster: connecting to {where}", flush=True)
    entered = False
    try:
        with cluster_executor(scheduler, local_workers=local) as executor:
            entered = True
            n = worker_count(executor)
            print(f"cluster: {n} workers" + ("" if n else " (none yet: units wait for workers to join)"), flush=True)
            yield executor, max(1, n)
    except ClusterError as exc:
        parser.exit(1 if entered else 2, f"{parser.prog}: error: {exc}\n")


def fraction(text: str) -> float:
    """A relative size strictly between 0 and 1 (``--robust 0.2``: +-20 %; argparse ``type=``)."""
    bad = f"expected a relative size in (0, 1) (strictly between 0 and 1; 0.2 is +-20 %), got {text!r}"
    try:
        v = float(text)
    except (TypeError, ValueError):
        raise argparse.ArgumentTypeError(bad) from None
    if not (math.isfinite(v) and 0 < v < 1):
        raise argparse.ArgumentTypeError(bad)
    return v


def perturb_kinds(text: str) -> list[str]:
    """``gain,delay,lag`` (any of them, comma-separated): what a model set perturbs (argparse ``type=``)."""
    from ..plants.model_set import PERTURB_KINDS
    return names(text, "perturbation", {k: k for k in PERTURB_KINDS})


def models_spec(text: str) -> tuple:
    """``--models``: ``corners``, ``corners:N``, ``lhs:N`` or ``FILE,...`` (argparse ``type=``).

    Returns ``("corners", None)`` (every corner), ``("corners", N)`` (N distinct corners at
    random), ``("lhs", N)`` (a Latin-hypercube sample) or ``("list", [Plant, ...])`` (plant
    files or catalogue names, loaded here). N is 1 to
    :data:`toolkit.plants.model_set.MAX_MODELS`.
    """
    from ..plants.model_set import MAX_MODELS
    head, colon, count = text.strip().partition(":")
    if head in ("corners", "lhs"):
        if not colon:
            if head == "lhs":
                raise argparse.ArgumentTypeError("a Latin-hypercube sample needs its size: lhs:N")
            return ("corners", None)
        return (head, _int(count, 1, "positive", MAX_MODELS))
    items = [t.strip() for t in text.split(",")]
    if not any(items):
        raise argparse.ArgumentTypeError("expected corners, corners:N, lhs:N or plant files, got nothing")
    if any(not t for t in items):
        raise argparse.ArgumentTypeError(f"an empty plant file name in {text!r}")
    if len(items) > MAX_MODELS:
        raise argparse.ArgumentTypeError(f"{len(items)} plant files is above the limit {MAX_MODELS}")
    return ("list", [plant_arg(t) for t in items])


def guard_models_spec(text: str) -> tuple:
    """``--guard-models``: ``corners``, ``corners:N`` or ``lhs:N`` (as :func:`models_spec`, no files)."""
    spec = models_spec(text)
    if spec[0] == "list":
        raise argparse.ArgumentTypeError("--guard-models draws from the box: corners, corners:N or lhs:N")
    return spec


#: The robust options' defaults (the tuning set of :func:`model_set`).
ROBUST_DEFAULTS = {"perturb": ["gain", "delay"], "models": ("corners", 16), "model_seed": 0}


def add_robust_flags(parser: argparse.ArgumentParser, seed_flag: str = "--model-seed") -> None:
    """``--robust R``, ``--perturb``, ``--models``, ``--aggregate`` and the set's seed (see :func:`model_set`)."""
    parser.add_argument("--robust", type=fraction, metavar="R",
                        help="tune for a set of models: every perturbed parameter within +-R times its nominal "
                             "value (0.2: +-20 %%)")
    parser.add_argument("--perturb", type=perturb_kinds, metavar="KINDS",
                        help="with --robust: what is perturbed, of gain,delay,lag (default gain,delay)")
    parser.add_argument("--models", type=models_spec, metavar="SPEC",
                        help="the models: corners (all of the box), corners:N (N at random), lhs:N "
                             "(a Latin-hypercube sample), or FILE,... (plant files, without --robust); "
                             "default corners:16")
    parser.add_argument(seed_flag, type=seed_int, dest="model_seed", metavar="S",
                        help="seed of the models drawn from the box (default 0)")
    parser.add_argument("--guard-models", type=guard_models_spec, metavar="SPEC",
                        help="with --robust: models of the box whose stability the tuning also requires, "
                             "outside the cost: corners, corners:N or lhs:N, drawn with the set's seed "
                             "(e.g. --models lhs:16 --guard-models corners:16)")


def robust_requested(args, flag: str = "--model-seed") -> bool:
    """Whether the robust flags ask for a set of models; a one-line ``argparse.ArgumentTypeError`` for
    flags that need ``--robust`` (or a file list) and are given without, or that contradict it."""
    listed = args.models is not None and args.models[0] == "list"
    guard = getattr(args, "guard_models", None) is not None
    if listed:
        for name, given in (("--robust", args.robust is not None), ("--perturb", args.perturb is not None),
                            (flag, args.model_seed is not None), ("--guard-models", guard)):
            if given:
                raise argparse.ArgumentTypeError(f"{name} sizes or draws a box of models; --models FILE,... "
                                                 "gives the models themselves")
        return True
    if args.robust is None:
        for name, given in (("--perturb", args.perturb is not None), ("--models", args.models is not None),
                            (flag, args.model_seed is not None), ("--guard-models", guard)):
            if given:
                raise argparse.ArgumentTypeError(f"{name} needs --robust R (or --models FILE,...)")
        return False
    return True


def model_set(args, plant):
    """The :class:`toolkit.ModelSet` of :func:`add_robust_flags`'s flags around ``plant``.

    A box of relative size ``args.robust`` over ``args.perturb`` (default gain and delay),
    sampled as ``args.models`` says (default 16 corners at random) with ``args.model_seed``
    (default 0), or the plants of a ``FILE,...`` list. Raises ValueError (one line) for what
    the set refuses (too many corners, nothing to perturb, a model of another shape).
    """
    from .. import ModelSet
    kind, what = args.models if args.models is not None else ROBUST_DEFAULTS["models"]
    if kind == "list":
        return ModelSet.from_plants(plant, what)
    return _box(args, plant, kind, what)


def _box(args, plant, sample, n):
    """``ModelSet.box`` of the flags' size, perturbed kinds and seed (their defaults where not given)."""
    from .. import ModelSet
    perturb = args.perturb or ROBUST_DEFAULTS["perturb"]
    seed = ROBUST_DEFAULTS["model_seed"] if args.model_seed is None else args.model_seed
    return ModelSet.box(plant, args.robust, perturb, sample=sample, n=n, seed=seed)


def guard_model_set(args, plant):
    """The guard models of ``--guard-models`` (:class:`toolkit.RobustProblem`'s ``guard_models``), or None.

    Drawn from the same box as :func:`model_set` (``args.robust``, ``args.perturb``) with the same seed.
    """
    if getattr(args, "guard_models", None) is None:
        return None
    return _box(args, plant, *args.guard_models)


#: Most retunes ``--refine`` takes.
MAX_REFINE_ROUNDS = 20


def refine_rounds(text: str) -> int:
    """``--refine N``: most retunes of the set's refinement, 1 to :data:`MAX_REFINE_ROUNDS` (argparse ``type=``)."""
    return _int(text, 1, "positive", MAX_REFINE_ROUNDS)


def rounds_int(text: str) -> int:
    """A number of refinement retunes, 0 (none) to :data:`MAX_REFINE_ROUNDS` (argparse ``type=``)."""
    return _int(text, 0, "non-negative", MAX_REFINE_ROUNDS)


def add_refine_flags(parser: argparse.ArgumentParser) -> None:
    """``--refine N``, ``--search-models M`` and ``--refine-add K`` (:func:`toolkit.refine_robust`)."""
    from ..optimize.refine import REFINE_ADD, SEARCH_MODELS
    parser.add_argument("--refine", type=refine_rounds, metavar="N",
                        help="with --robust: refine the tuning set from the controller's worst models: up to N "
                             "rounds of a search sample of the box, its worst models added, a retune from the "
                             "current controller")
    parser.add_argument("--search-models", type=count_int, metavar="M",
                        help=f"with --refine: models of each search sample (Latin hypercube; default {SEARCH_MODELS})")
    parser.add_argument("--refine-add", type=count_int, metavar="K",
                        help=f"with --refine: most models added per round (default {REFINE_ADD})")


def refine_options(args) -> dict | None:
    """``tune(refine=...)`` of :func:`add_refine_flags`'s flags (None without ``--refine``), or a one-line
    ``argparse.ArgumentTypeError`` for flags that need ``--refine`` or a box of models."""
    if args.refine is None:
        for name, given in (("--search-models", args.search_models is not None),
                            ("--refine-add", args.refine_add is not None)):
            if given:
                raise argparse.ArgumentTypeError(f"{name} needs --refine N")
        return None
    if args.robust is None:
        raise argparse.ArgumentTypeError("--refine needs --robust R (it searches the box of models)")
    out = {"rounds": args.refine}
    if args.search_models is not None:
        out["n_search"] = args.search_models
    if args.refine_add is not None:
        out["add"] = args.refine_add
    return out
