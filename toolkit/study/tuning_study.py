"""The tuning study (the paper's procedure; ``studies/reproduce.py`` and ``studies/nxn.py``):
every (plant, algorithm, run) unit is one :func:`toolkit.tune`, resumable.

One *unit* is ``(plant, algorithm, run index)``: :func:`toolkit.tune` (the evolutionary
algorithm on the guarded cost with the unit's own seed, then the Ipopt polish of its
best point, then the stability verdicts), recorded by :func:`tuning_record` in
``<out_dir>/<plant>/<algorithm>-<run>.json``. The units run on the one study runner
(:mod:`toolkit.study.runner`): the parent writes each file atomically the moment its
unit finishes, so interrupting a study (Ctrl-C, ``kill``) loses at most the units in
flight, and running it again recomputes only what is missing.

Seeds
-----
The seed of a unit depends only on ``seed0`` and the unit's identity, not on
which other units are in the study or in what order they run::

    SeedSequence(seed0, spawn_key=(crc32(plant), crc32(algorithm), run)).generate_state(1, uint64)[0]

(masked to 63 bits). Both the seed and this derivation are recorded.

Stability
---------
``stability="require"`` (the default) runs the EAs on
:class:`~toolkit.optimize.stable_cost.StableCost` and polishes with
``require_stable=True``, so that a unit's controllers are closed-loop stable
(the finite-horizon cost alone prefers slowly unstable gains on VL and OLMR);
``"settle"`` asks more: every closed-loop mode must decay at least as fast as
``exp(-t / T)`` (time constant at most the horizon; shifted Nyquist count,
:func:`toolkit.stability.nyquist_decay`), for plants where the finite-horizon
optimum over merely stable gains sits on the stability boundary (OLMR);
``"ignore"`` is the paper's plain cost. Either way every record carries the
verdicts of its EA and polished gains (``stable_ea``, ``stable``: Nyquist with
exact delays; ``settled``: every mode decays with a time constant of at most T),
the sampled spectral radius of the polished gains and the
slowest closed-loop time constant it implies (``-h / ln rho``, plant time
unit; None when ``rho >= 1``), and, with the guard, its counters (``guard``).

Resuming
--------
A unit is *finished* when its file parses, names the same plant, algorithm
and run, and has the same budget, seed and sample step as the unit asked for
(and, for a plant read from a file, the same plant: see ``sources``).
``fresh=True`` recomputes everything.

Plants from files
-----------------
``sources={"MYPLANT": "path/to/plant.toml"}`` runs the plant in that file under
the result key ``MYPLANT`` (the key names its folder and enters its seeds). Its
records carry ``plant_source`` and ``plant_digest`` (a hash of the plant's
canonical TOML, :func:`plant_digest`); a record whose digest differs from the
file's current plant is not finished, so editing the file recomputes its units.

Parallelism
-----------
See :mod:`toolkit.study.runner`. Each unit evaluates its EA generations on
``max(1, cpu_count // workers on that machine)`` CasADi threads (one on a Dask
worker; recorded as ``threads``), so that processes times threads never exceeds the
CPU count. ``runner=Runner(Client(address).get_executor(), n)`` (or an executor of
:func:`toolkit.study.cluster.cluster_executor`) runs the units on a Dask cluster. The
Ipopt polish runs in the unit's own process, never inside a CasADi thread map.
"""

from __future__ import annotations

import math
import os
import platform
import zlib
from pathlib import Path
from typing import Callable, NamedTuple, Sequence

import numpy as np

from ..optimize.stable_cost import STABILITY_MODES  # the values of run_study(stability=...)
from ..plants.paper import ALGORITHMS, PLANTS as PAPER_PLANTS
from ..plants.registry import plant_digest
from .runner import FileStore, Phase, cached_problem, run_phase
from .store import as_float, atomic_write_json, read_unit, remove_stale_tmp

__all__ = ["run_study", "unit_seed", "unit_path", "load_results", "finished", "tuning_unit", "tuning_record",
           "Progress", "ALGORITHMS", "SCHEMA", "STABILITY_MODES", "versions", "plant_digest",
           "write_study_meta", "may_be_best", "best_index", "polish_settings",
           "COMPARISON_BUDGETS", "convergence_comparison", "unit_breakdown"]

#: The distribution that installs the ``toolkit`` package (its version is recorded).
DISTRIBUTION = "multiloop-pid"

#: Version of the result-file layout (bump when fields change meaning).
#: 2: stability guard (``stability``, ``stable``, ``stable_ea``, ``spectral_radius``, ``guard``).
SCHEMA = 2


# ------------------------------------------------------------------ identity
def unit_seed(seed0: int, plant: str, algorithm: str, run: int) -> int:
    """Seed of one unit, from ``seed0`` and the unit's identity only.

    Parameters
    ----------
    seed0 : int
        The study's root seed.
    plant, algorithm : str
        The unit's result key and optimizer name.
    run : int
        The run index.

    Returns
    -------
    int
        In ``[0, 2**63)`` (see the module notes).
    """
    ss = np.random.SeedSequence(int(seed0), spawn_key=_spawn_key(plant, algorithm, run))
    return int(ss.generate_state(1, np.uint64)[0] & np.uint64(2**63 - 1))


def _spawn_key(plant: str, algorithm: str, run: int) -> tuple[int, int, int]:
    return (zlib.crc32(plant.encode()), zlib.crc32(algorithm.encode()), int(run))


def unit_path(out_dir, plant: str, algorithm: str, run: int) -> Path:
    """``<out_dir>/<plant>/<algorithm>-<run>.json``.

    Parameters
    ----------
    out_dir : path
    plant, algorithm : str
    run : int

    Returns
    -------
    Path
    """
    return Path(out_dir) / plant / f"{algorithm}-{int(run)}.json"


def versions() -> dict:
    """Versions of the interpreter, the numerical libraries, Ipopt, toolkit and the platform.

    Returns
    -------
    dict
        ``python``, ``numpy``, ``scipy``, ``casadi``, ``ipopt`` and
        ``ipopt_linear_solver`` (Ipopt's default linear solver; asked of the
        running Ipopt, :func:`toolkit.optimize.ipopt_options.ipopt_info`),
        ``toolkit``, ``platform``. A tuning record replaces
        ``ipopt_linear_solver`` by the one its polish used.
    """
    from importlib import metadata

    import casadi
    import scipy

    from ..optimize.ipopt_options import ipopt_info
    try:
        own = metadata.version(DISTRIBUTION)
    except metadata.PackageNotFoundError:  # run from a checkout that was never installed
        own = "unknown"
    ipopt = ipopt_info()
    return {"python": platform.python_version(), "numpy": np.__version__, "scipy": scipy.__version__,
            "casadi": casadi.__version__, "ipopt": ipopt["version"], "ipopt_linear_solver": ipopt["linear_solver"],
            "toolkit": own, "platform": platform.platform()}


# ------------------------------------------------------------------ files
def write_study_meta(path, meta: dict, identity, computed: int,
                     timing=("wall_time", "jobs", "computed_units", "finished_at")) -> dict:
    """Write a study's summary ``meta`` to ``path`` atomically and return what was written.

    When this run computed nothing (``computed == 0``) and the file already holds a
    study with the same ``identity`` keys, the ``timing`` fields are kept from it: the
    recorded wall time stays that of the run that computed the study, not of a resume
    that only read finished units.

    Parameters
    ----------
    path : path
    meta : dict
    identity : sequence of str
        The keys that name the study.
    computed : int
        Units this run computed.
    timing : sequence of str
        The keys kept from the file by a run that computed nothing.

    Returns
    -------
    dict
    """
    meta = dict(meta)
    prev = read_unit(path)
    same = prev is not None and all(prev.get(k) == meta.get(k) for k in identity)
    if same and computed == 0 and prev.get("wall_time") is not None:
        for k in timing:
            meta[k] = prev.get(k, meta.get(k))
    atomic_write_json(path, meta)
    return meta


def finished(rec: dict | None, spec: dict) -> bool:
    """Whether ``rec`` (a stored record, or None) is the finished unit ``spec`` asks for.

    Parameters
    ----------
    rec : dict or None
    spec : dict
        The unit's spec (:func:`tuning_unit`).

    Returns
    -------
    bool
    """
    if rec is None or rec.get("schema") != SCHEMA:
        return False
    keys = ("plant", "algorithm", "run", "budget", "seed")
    if any(rec.get(k) != spec[k] for k in keys):
        return False
    if spec.get("step") is not None and rec.get("step") != spec["step"]:
        return False
    if spec.get("plant_digest") is not None and rec.get("plant_digest") != spec["plant_digest"]:
        return False
    if (rec.get("polish_options") or {}) != (spec.get("polish_options") or {}):
        return False
    if rec.get("stability") != spec.get("stability", "require"):
        return False
    return rec.get("J") is not None or rec.get("J_polished") is not None or "gains" in rec


def load_results(out_dir) -> list[dict]:
    """Every parseable unit record ``<out_dir>/*/*.json``, sorted by plant, algorithm, run.

    Parameters
    ----------
    out_dir : path
        A tuning study's results folder (:func:`run_study`).

    Returns
    -------
    list of dict
        The records of the current layout (:data:`SCHEMA`), as stored.
    """
    root = Path(out_dir)
    recs = [r for r in (read_unit(p) for p in sorted(root.glob("*/*.json")))
            if r is not None and r.get("schema") == SCHEMA and "plant" in r]
    return sorted(recs, key=lambda r: (str(r.get("plant")), str(r.get("algorithm")), int(r.get("run", 0))))


# ------------------------------------------------------------------ "best" runs
def plant_order(recs) -> list[str]:
    """The plants of a study's records in the order its tables list them.

    Parameters
    ----------
    recs : iterable of dict
        Unit records (their ``plant``).

    Returns
    -------
    list of str
        The paper's plants in the paper's order, then the others as they come.
    """
    present = list(dict.fromkeys(r["plant"] for r in recs))
    return [p for p in PAPER_PLANTS if p in present] + [p for p in present if p not in PAPER_PLANTS]


def may_be_best(rec: dict, key: str = "stable") -> bool:
    """Whether a run may be a "best" value: its controller is not known to be unstable.

    Parameters
    ----------
    rec : dict
        A unit record.
    key : {"stable", "stable_ea"}
        The verdict of the polished gains, or of the EA's.

    Returns
    -------
    bool
    """
    return rec.get(key) is not False


def best_index(recs, J, key: str, stable_best: bool) -> int:
    """Index of the lowest ``J`` among the runs ``recs`` that may be best (all runs when none may).

    Parameters
    ----------
    recs : sequence of dict
    J : sequence of float
        The value of each run that is compared (None-free; ties: the first).
    key : {"stable", "stable_ea"}
        See :func:`may_be_best`.
    stable_best : bool
        False: every run may be best.

    Returns
    -------
    int
    """
    ok = [i for i, r in enumerate(recs) if not stable_best or may_be_best(r, key)] or list(range(len(recs)))
    return min(ok, key=lambda i: J[i])


def polish_settings(rec: dict) -> dict:
    """The settings the Ipopt polish of a unit ran with: :func:`toolkit.polish`'s keyword defaults,
    the record's ``polish_options`` over them, and what :func:`toolkit.tune` derives from the
    record's ``stability`` (``require_stable``, and ``decay = 1/T`` for ``"settle"``).

    Parameters
    ----------
    rec : dict
        A unit record (:func:`tuning_record`).

    Returns
    -------
    dict
        ``{setting: value}`` in :func:`toolkit.polish`'s keyword order (``print_level`` left out).
    """
    import inspect

    from ..optimize.ipopt_polish import polish
    out = {k: v.default for k, v in inspect.signature(polish).parameters.items()
           if v.kind is inspect.Parameter.KEYWORD_ONLY and k != "print_level" and v.default is not None}
    out.update(rec.get("polish_options") or {})
    mode = rec.get("stability", "require")
    out["require_stable"] = mode != "ignore"
    out["decay"] = 1.0 / float(rec["horizon"]) if mode == "settle" else 0.0
    return out


#: The budgets at which :func:`convergence_comparison` compares the algorithms.
COMPARISON_BUDGETS = (1000, 2000, 8000)


def convergence_comparison(records: list[dict], budgets=COMPARISON_BUDGETS, tols=(1e-2, 1e-3)) -> dict:
    """The algorithms compared on the runs' stored convergence histories rather than on final costs
    (which tie): per plant and algorithm :func:`toolkit.analysis.statistics.convergence_speed`
    against the plant's optimum ``J*`` (the lowest polished J of a run not known to be unstable).

    Parameters
    ----------
    records : list of dict
        :func:`load_results` of the study.
    budgets : sequence of int
        Evaluation counts (only those within every run's budget are kept).
    tols : sequence of float
        Relative distances from ``J*``.

    Returns
    -------
    dict
        ``{plant: {"J_opt": float, "budgets": [...], "algorithms": {algorithm: convergence_speed}}}``.
    """
    from ..analysis.statistics import convergence_speed
    from ..optimize.stable_cost import PRESUMED_UNSTABLE
    out = {}
    for p in plant_order(records):
        rs = [r for r in records if r["plant"] == p]
        Jopt = as_float(rs[best_index(rs, [as_float(r["J_polished"], math.inf) for r in rs], "stable", True)]
                        ["J_polished"], math.inf)
        bud = [b for b in budgets if b <= min(int(r["budget"]) for r in rs)]
        algs = [a for a in ALGORITHMS if any(r["algorithm"] == a for r in rs)]
        hist = {a: [r.get("history") or [] for r in sorted(rs, key=lambda r: r["run"]) if r["algorithm"] == a]
                for a in algs}
        out[p] = {"J_opt": Jopt, "budgets": bud, "tols": list(tols), "algorithms": {
            a: convergence_speed(hist[a], Jopt, tols, bud, penalty=PRESUMED_UNSTABLE) for a in algs}}
    return out


# ------------------------------------------------------------------ one unit
def tuning_unit(spec: dict, threads: int = 1) -> dict:
    """One unit: :func:`toolkit.tune` on the unit's problem, recorded (top level: executors pickle it).

    Parameters
    ----------
    spec : dict
        ``plant, algorithm, run, seed, seed0, budget, step, polish_options, stability`` and,
        for a plant file, ``source`` and ``plant_digest``.
    threads : int
        CasADi threads of the population evaluations (decided where the unit runs).

    Returns
    -------
    dict
        The unit's record (:func:`tuning_record`).
    """
    import time

    from ..optimize.tuning import tune
    t0, c0 = time.perf_counter(), time.process_time()
    problem = cached_problem(spec.get("source") or spec["plant"], step=spec["step"])
    res = tune(problem, spec["algorithm"], budget=spec["budget"], seed=spec["seed"],
               stability=spec.get("stability", "require"), polish_options=spec.get("polish_options"),
               workers=threads)
    rec = tuning_record(spec, problem, res, threads)
    if rec["breakdown"]:
        # the whole unit (problem set-up and the record's checks included), wall and CPU: on a
        # machine shared with other jobs the CPU seconds are what the unit costs on an idle core
        rec["breakdown"]["unit"] = {"seconds": time.perf_counter() - t0, "cpu_seconds": time.process_time() - c0}
    return rec


def tuning_record(spec: dict, problem, res, threads: int) -> dict:
    """The stored record of one unit from its :class:`toolkit.TuneResult`.

    Parameters
    ----------
    spec : dict
        The unit (:func:`tuning_unit`).
    problem : Problem
    res : TuneResult
    threads : int

    Returns
    -------
    dict
        The fields of layout :data:`SCHEMA`.
    """
    import time

    from ..stability import sampled_spectral_radius
    x_ea, x_fin, pol = np.asarray(res.x_ea, dtype=float), np.asarray(res.x, dtype=float), res.polish
    t0 = time.perf_counter()
    rho = float(sampled_spectral_radius(problem, x_fin))
    t_rho = time.perf_counter() - t0
    tau = -problem.step / math.log(rho) if 0.0 < rho < 1.0 else None
    plant = problem.plant
    return {
        "schema": SCHEMA,
        "plant": spec["plant"], "plant_name": plant.name, "algorithm": spec["algorithm"],
        "run": int(spec["run"]), "seed": int(spec["seed"]), "seed0": int(spec["seed0"]),
        "seed_derivation": ("SeedSequence(seed0, spawn_key=(crc32(plant), crc32(algorithm), run))"
                            ".generate_state(1, uint64)[0] & (2**63 - 1)"),
        "spawn_key": list(_spawn_key(spec["plant"], spec["algorithm"], spec["run"])),
        "budget": int(spec["budget"]),
        "step": float(problem.step), "horizon": float(problem.horizon), "time_unit": plant.time_unit,
        "weights": [float(w) for w in problem.weights],
        "setpoints": [float(r) for r in problem.setpoints],
        "bounds": [float(problem.bounds[0][0]), float(problem.bounds[1][0])],
        "gains": x_ea.tolist(), "J": float(res.fun_ea), "nfev": int(res.nfev), "nit": int(res.nit),
        "ea_message": str(res.message), "ea_options": res.ea.get("options", {}),
        "history": np.asarray(res.history, dtype=float).tolist(),
        # the polish starts at the EA's best and keeps it when it cannot improve on it
        "polished_gains": x_fin.tolist(),
        "J_polished": float(res.fun),
        "stability": spec.get("stability", "require"), "stable_ea": bool(res.stable_ea), "stable": bool(res.stable),
        "settled": bool(res.settled), "spectral_radius": rho,
        "slowest_time_constant": tau, "guard": res.guard,
        "polish_options": dict(spec.get("polish_options") or {}),
        "polish": {"J_start": as_float(pol.get("fun0", res.fun_ea)), "J_end": float(pol.fun),
                   "status": _plain(pol.get("status")), "success": bool(pol.get("success", False)),
                   "iterations": _plain(pol.get("nit")), "message": str(pol.get("message", "")),
                   "improved": bool(res.improved), "linear_solver": _plain(pol.get("linear_solver"))},
        "threads": int(threads),
        **({"plant_source": spec["source"], "plant_digest": spec.get("plant_digest")}
           if spec.get("source") is not None else {}),
        "wall_time": dict(res.wall_time),
        "breakdown": unit_breakdown(res, t_rho),
        "versions": {**versions(), **({"ipopt_linear_solver": pol["linear_solver"]}
                                      if pol.get("linear_solver") else {})},
    }


def unit_breakdown(res, spectral_radius_seconds: float = 0.0) -> dict:
    """The ``breakdown`` of a unit's record: :attr:`TuneResult.breakdown <toolkit.TuneResult>`
    with the record's own check (the sampled spectral radius) and the EA's shares.

    Parameters
    ----------
    res : TuneResult
    spectral_radius_seconds : float
        Wall time of the record's :func:`~toolkit.stability.sampled_spectral_radius`.

    Returns
    -------
    dict
        ``ea``, ``polish``, ``checks`` as in :class:`toolkit.TuneResult` (``checks`` with
        ``spectral_radius_seconds`` added to its ``seconds``), and ``shares``: the fractions of
        the EA's wall time spent in the cost evaluations (``cost``), the guard's verdicts
        (``guard``) and the optimizer itself (``other``). :func:`tuning_unit` adds ``unit``:
        ``seconds`` and ``cpu_seconds`` (process time) of the whole unit.
    """
    b = {k: dict(v) for k, v in (getattr(res, "breakdown", None) or {}).items()}
    if not b:
        return {}
    b["checks"]["spectral_radius_seconds"] = float(spectral_radius_seconds)
    b["checks"]["seconds"] = float(b["checks"]["seconds"] + spectral_radius_seconds)
    ea = b["ea"]
    t = ea["seconds"] if ea["seconds"] > 0 else math.inf
    guard = ea["guard"]["seconds"] if ea.get("guard") else 0.0
    b["shares"] = {"cost": ea["cost"]["seconds"] / t, "guard": guard / t, "other": ea["other_seconds"] / t}
    return b


def unit_weight(plant, step: float | None = None) -> float:
    """A unit's relative cost, for the order units are started in: ``N n**3`` (``N`` samples of
    the horizon, ``n`` loops). The polish, the largest part of an n x n unit, evaluates exact
    Hessians of ``3n`` gains over ``N`` steps of an ``n x n`` plant.

    Parameters
    ----------
    plant : Plant
    step : float, optional
        Sample step (default :func:`toolkit.default_step`).

    Returns
    -------
    float
    """
    from ..loop.problem import default_step
    h = default_step(plant) if step is None else float(step)
    n = plant.shape[0]
    return float(plant.horizon or 1.0) / h * n ** 3


def _plain(v):
    if isinstance(v, (np.integer, int)) and not isinstance(v, bool):
        return int(v)
    if isinstance(v, (np.floating, float)):
        return float(v)
    return None if v is None else str(v)


# ------------------------------------------------------------------ the study
class Progress(NamedTuple):
    """What the progress callback of :func:`run_study` receives after each unit (done or found finished)."""
    done: int
    total: int
    best: float          # best J (polished) so far for this unit's plant
    elapsed: float       # seconds since the study started
    remaining: float     # estimated seconds left (nan until a unit has been computed)
    plant: str
    algorithm: str
    run: int
    J: float             # this unit's polished J
    skipped: bool        # True when the unit was already finished on disk
    worker: str | None = None    # the Dask worker that computed the unit (None: local)
    workers: tuple = ()          # ((worker, units computed there in this run), ...) of the Dask workers


def _check_names(values, allowed, what) -> list[str]:
    out = []
    for v in values:
        if v not in allowed:
            raise ValueError(f"unknown {what} {v!r}; expected one of {', '.join(allowed)}")
        if v not in out:
            out.append(v)
    if not out:
        raise ValueError(f"no {what} given")
    return out


def run_study(out_dir, plants: Sequence[str], algorithms: Sequence[str] = ALGORITHMS, runs: int = 5,
              budget: int | None = None, seed0: int = 0, fresh: bool = False, progress: Callable[[Progress], None] | None = None,
              step: float | dict | None = None, polish_options: dict | None = None,
              sources: dict | None = None, stability: str = "require", runner=None) -> list[dict]:
    """Run (or resume) the tuning study and return its records, in plant/algorithm/run order.

    Parameters
    ----------
    out_dir : path
        Results go to ``out_dir/<plant>/<algorithm>-<run>.json``.
    plants : sequence of str
        Catalogue keys, e.g. ``("WB", "VL", "WW", "OR")``, or keys of ``sources``.
    algorithms : sequence of {"ga", "es", "ca"}
        The optimizers, in the paper's order by default.
    runs : int
        Independent runs per (plant, algorithm); run indices ``0 .. runs-1``.
    budget : int, optional
        Cost evaluations per EA run; default ``DEFAULT_BUDGET``.
    seed0 : int
        Root of every unit's seed (see the module notes).
    fresh : bool
        Recompute units that are already finished.
    progress : callable, optional
        ``progress(p)`` with a :class:`Progress` (first five fields: done,
        total, best J so far for the unit's plant, elapsed s, estimated
        remaining s) after every unit, finished ones found on disk included.
    step : float or dict, optional
        Sample step for every plant, or a dict ``plant -> step`` (plants not in
        it, or mapped to None, get their default step); default each plant's
        default step.
    polish_options : dict, optional
        Keyword arguments of :func:`toolkit.polish` (e.g. ``max_iter``,
        ``linear_solver``, Ipopt options by Ipopt's names); checked before any
        unit runs, recorded, and part of what a finished unit must match.
    sources : dict, optional
        ``plant -> plant file`` (anything :func:`toolkit.load_plant` reads) for
        plants that are not catalogue keys; see "Plants from files" in the
        module notes.
    stability : {"require", "settle", "ignore"}
        ``"require"``: the EAs and the polish keep to closed-loop stable gains
        (see "Stability" in the module notes); ``"settle"``: to gains whose slowest
        mode has a time constant of at most T; ``"ignore"``: the paper's plain
        cost. Recorded, and part of what a finished unit must match.
    runner : toolkit.study.runner.Runner, optional
        Where the units run (its executor, or its local pool of ``jobs`` workers); default
        serial, in this process. A study of several phases hands the same runner to each.

    Returns
    -------
    list of dict
        One record per unit, as stored (non-finite floats as None).

    Raises
    ------
    ValueError
        For unknown plants or algorithms, a bad ``runs``, ``budget``, ``seed0`` or
        ``stability``.
    """
    from ..optimize.common import DEFAULT_BUDGET, check_budget
    from ..optimize.ipopt_polish import check_polish_options
    from ..plants.registry import load_plant

    plants = list(dict.fromkeys(plants))
    if not plants:
        raise ValueError("no plants given")
    sources = {str(k): os.fspath(v) for k, v in (sources or {}).items()}
    digests, loaded = {}, {}
    for p in plants:
        loaded[p] = plant = load_plant(sources.get(p, p))  # raises on unknown names and bad files
        if p in sources:
            digests[p] = plant_digest(plant)
    steps = dict(step) if isinstance(step, dict) else {p: step for p in plants}
    steps = {p: None if steps.get(p) is None else float(steps[p]) for p in plants}
    algorithms = _check_names(algorithms, ALGORITHMS, "algorithm")
    if stability not in STABILITY_MODES:
        raise ValueError(f"stability must be one of {', '.join(STABILITY_MODES)}, got {stability!r}")
    if isinstance(runs, bool) or not isinstance(runs, (int, np.integer)) or runs < 1:
        raise ValueError(f"runs must be a positive int, got {runs!r}")
    budget = check_budget(DEFAULT_BUDGET if budget is None else budget)
    polish_options = check_polish_options(polish_options)
    if isinstance(seed0, bool) or not isinstance(seed0, (int, np.integer)) or seed0 < 0:
        raise ValueError(f"seed0 must be a non-negative int, got {seed0!r}")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    remove_stale_tmp(out_dir)

    specs = {}
    for p in plants:
        for a in algorithms:
            for r in range(int(runs)):
                specs[(p, a, r)] = dict(plant=p, algorithm=a, run=r, seed=unit_seed(seed0, p, a, r), seed0=int(seed0),
                            budget=budget, step=steps[p], polish_options=dict(polish_options or {}),
                            stability=stability,
                            **({"source": sources[p], "plant_digest": digests[p]} if p in sources else {}))
    best = {p: math.inf for p in plants}

    def report(u):
        p, a, r = u.unit.key
        J = u.record.get("J_polished")
        J = math.inf if J is None else float(J)
        best[p] = min(best[p], J)
        if progress is not None:
            progress(Progress(u.done, u.total, best[p], u.elapsed, u.remaining, p, a, r, J, u.skipped,
                              u.worker, u.workers))

    # round robin over the plants, so that the workers start on different plants and
    # each plant's cost is compiled (cold disk cache) by one worker, not by all at once;
    # within a round the costliest plant first, so that the study ends on short units
    # rather than with one worker busy on a long one while the others wait
    weight = {p: unit_weight(loaded[p], steps[p]) for p in plants}
    by_weight = sorted(plants, key=lambda p: (-weight[p], plants.index(p)))
    phase = Phase("units", FileStore(), tuning_unit, location=lambda key, spec: unit_path(out_dir, *key),
                  matches=finished,
                  order=lambda u: (u.key[2], algorithms.index(u.key[1]), by_weight.index(u.key[0])))
    return run_phase(phase, specs, fresh=fresh, progress=report, runner=runner)
