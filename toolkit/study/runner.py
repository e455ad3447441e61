"""The reproduction study: every (plant, algorithm, run) unit, resumable.

One *unit* is ``(plant, algorithm, run index)``. It runs the evolutionary
algorithm on ``problem.cost_batch`` with its own seed, then polishes the EA's
best point with Ipopt (:func:`toolkit.optimize.ipopt_polish.polish`), and writes
``<out_dir>/<plant>/<algorithm>-<run>.json`` **atomically** (temporary
file in the same folder, ``fsync``, :func:`os.replace`) the moment it
finishes. A unit's file therefore either does not exist or is complete:
interrupting a study (Ctrl-C, ``kill``) loses at most the units in flight, and
running it again recomputes only what is missing.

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
:func:`toolkit.loop.stability.nyquist_decay`), for plants where the finite-horizon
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
Units run on a :class:`concurrent.futures.Executor`: the one passed in, else a
:class:`~concurrent.futures.ProcessPoolExecutor` of ``jobs`` processes when
``jobs > 1``, else serially in this process. Each unit evaluates its EA
generations on ``max(1, cpu_count // processes)`` CasADi threads, so that
processes times threads never exceeds the CPU count. The Ipopt polish runs in
the unit's own process, never inside a CasADi thread map.
"""

from __future__ import annotations

import concurrent.futures as cf
import json
import math
import multiprocessing
import os
import platform
import signal
import threading
import time
import zlib
from pathlib import Path
from typing import Callable, NamedTuple, Sequence

import numpy as np

from ..optimize.stable_cost import STABILITY_MODES  # the values of run_study(stability=...)

__all__ = ["run_study", "unit_seed", "unit_path", "load_results", "read_unit", "atomic_write_json",
           "Progress", "ALGORITHMS", "SCHEMA", "STABILITY_MODES", "versions", "plant_digest",
           "write_study_meta"]

#: Algorithms by name, in the paper's order.
ALGORITHMS = ("ga", "es", "ca")

#: Version of the result-file layout (bump when fields change meaning).
#: 2: stability guard (``stability``, ``stable``, ``stable_ea``, ``spectral_radius``, ``guard``).
SCHEMA = 2




# ------------------------------------------------------------------ identity
def unit_seed(seed0: int, plant: str, algorithm: str, run: int) -> int:
    """Seed of one unit, from ``seed0`` and the unit's identity only."""
    ss = np.random.SeedSequence(int(seed0), spawn_key=_spawn_key(plant, algorithm, run))
    return int(ss.generate_state(1, np.uint64)[0] & np.uint64(2**63 - 1))


def _spawn_key(plant: str, algorithm: str, run: int) -> tuple[int, int, int]:
    return (zlib.crc32(plant.encode()), zlib.crc32(algorithm.encode()), int(run))


def unit_path(out_dir, plant: str, algorithm: str, run: int) -> Path:
    """``<out_dir>/<plant>/<algorithm>-<run>.json``."""
    return Path(out_dir) / plant / f"{algorithm}-{int(run)}.json"


def plant_digest(plant) -> str:
    """Hash (sha256, 16 hex digits) of a plant's canonical TOML text: equal plants, equal digests."""
    import hashlib

    from ..plants.registry import load_plant
    from ..plants.files import plant_to_toml
    return hashlib.sha256(plant_to_toml(load_plant(plant)).encode()).hexdigest()[:16]


def versions() -> dict:
    """Versions of the interpreter, the numerical libraries, toolkit and the platform."""
    import casadi
    import scipy

    import toolkit
    return {"python": platform.python_version(), "numpy": np.__version__, "scipy": scipy.__version__,
            "casadi": casadi.__version__, "toolkit": getattr(toolkit, "__version__", "unknown"),
            "platform": platform.platform()}


# ------------------------------------------------------------------ files
def _jsonable(v):
    """Plain JSON: arrays to lists, non-finite floats to None (strict JSON has no inf)."""
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, np.ndarray):
        return _jsonable(v.tolist())
    if isinstance(v, (np.bool_, bool)):
        return bool(v)
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        v = float(v)
        return v if math.isfinite(v) else None
    return v


def atomic_write_json(path, data) -> None:
    """Write ``data`` as JSON to ``path`` so that ``path`` is never seen half written.

    The text goes to a temporary file in the same folder (named after this
    process), is flushed and fsynced, then renamed over ``path`` with
    :func:`os.replace` (atomic on POSIX); the folder is fsynced too. On any
    error the temporary file is removed.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.parent / f".{path.name}.{os.getpid()}.tmp"
    text = json.dumps(_jsonable(data), indent=1, allow_nan=False) + "\n"
    try:
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            tmp.unlink()
        except FileNotFoundError:
            pass
        raise
    try:
        fd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
    except OSError:  # some filesystems cannot fsync a directory
        pass


def write_study_meta(path, meta: dict, identity, computed: int,
                     timing=("wall_time", "jobs", "computed_units", "finished_at")) -> dict:
    """Write a study's summary ``meta`` to ``path`` atomically and return what was written.

    When this run computed nothing (``computed == 0``) and the file already holds a
    study with the same ``identity`` keys, the ``timing`` fields are kept from it: the
    recorded wall time stays that of the run that computed the study, not of a resume
    that only read finished units.
    """
    meta = dict(meta)
    prev = read_unit(path)
    same = prev is not None and all(prev.get(k) == meta.get(k) for k in identity)
    if same and computed == 0 and prev.get("wall_time") is not None:
        for k in timing:
            meta[k] = prev.get(k, meta.get(k))
    atomic_write_json(path, meta)
    return meta


def read_unit(path) -> dict | None:
    """The record in ``path``, or None when it is missing or does not parse."""
    try:
        with open(path, encoding="utf-8") as fh:
            rec = json.load(fh)
    except (OSError, ValueError):
        return None
    return rec if isinstance(rec, dict) else None


def _finished(rec: dict | None, spec: dict) -> bool:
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
    """Every parseable unit record ``<out_dir>/*/*.json``, sorted by plant, algorithm, run."""
    root = Path(out_dir)
    recs = [r for r in (read_unit(p) for p in sorted(root.glob("*/*.json")))
            if r is not None and r.get("schema") == SCHEMA and "plant" in r]
    return sorted(recs, key=lambda r: (str(r.get("plant")), str(r.get("algorithm")), int(r.get("run", 0))))


def _remove_stale_tmp(root: Path) -> None:
    """Remove temporary files left by processes that no longer exist."""
    for tmp in root.glob("*/.*.tmp"):
        try:
            pid = int(tmp.name.rsplit(".", 2)[-2])
        except (ValueError, IndexError):
            continue
        if pid == os.getpid() or not _alive(pid):
            try:
                tmp.unlink()
            except FileNotFoundError:
                pass


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


# ------------------------------------------------------------------ one unit
_PROBLEMS: dict = {}


def _problem(plant: str, step, source=None):
    """The unit's Problem, built once per process (compiled code comes from the disk cache).

    ``source`` (a plant file) is loaded instead of the catalogue plant named ``plant``."""
    from ..loop.problem import Problem
    key = (plant, step, source)
    if key not in _PROBLEMS:
        _PROBLEMS[key] = Problem(plant if source is None else source, step=step)
    return _PROBLEMS[key]


def _optimizer(name: str):
    from ..optimize import OPTIMIZERS
    if name not in OPTIMIZERS:
        raise ValueError(f"unknown algorithm {name!r}; expected one of {', '.join(OPTIMIZERS)}")
    return OPTIMIZERS[name]


_IN_POOL = False


#: Seconds between a pool worker's checks that the process that started it is alive.
ORPHAN_POLL = 1.0


def _worker_init() -> None:
    """Initializer of our pool's workers: Ctrl-C is the parent's business (it stops the
    workers with SIGTERM), so a worker never sees a half-handled SIGINT. A worker whose
    parent dies without stopping it (SIGKILL, OOM killer) is re-parented, and leaves
    within :data:`ORPHAN_POLL` s instead of computing on for nobody (what it finished is on
    disk already: files are written whole or not at all)."""
    global _IN_POOL
    _IN_POOL = True
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    parent = os.getppid()

    def watch():
        while True:
            time.sleep(ORPHAN_POLL)
            if os.getppid() != parent:
                os._exit(128 + signal.SIGTERM)

    threading.Thread(target=watch, name="orphan-watch", daemon=True).start()


class _Signals:
    """While a unit runs (in a main thread): SIGINT/SIGTERM set a flag, then raise
    KeyboardInterrupt.

    CasADi checks for signals inside its evaluations and turns the
    KeyboardInterrupt into a C++ exception that Ipopt catches (it then returns
    ``NonIpopt_Exception_Thrown`` and Python never sees the interrupt). The flag
    survives that, and :func:`run_unit` refuses to write a unit during which a
    signal arrived, so an interrupted polish is never recorded as finished.
    """

    def __init__(self):
        self.signum = None
        self.old = {}

    def _handler(self, signum, frame):
        self.signum = signum
        raise KeyboardInterrupt(f"signal {signum}")

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                if signal.getsignal(sig) is not signal.SIG_IGN:  # pool workers ignore SIGINT
                    self.old[sig] = signal.signal(sig, self._handler)
        return self

    def __exit__(self, *exc):
        for sig, h in self.old.items():
            signal.signal(sig, h)
        if self.signum == signal.SIGTERM and _IN_POOL:
            # a pool worker told to stop: leave now (the pool would run the next unit)
            os._exit(128 + signal.SIGTERM)
        return False

    def check(self):
        if self.signum is not None:
            raise KeyboardInterrupt(f"signal {self.signum} during the unit; nothing written")


def run_unit(spec: dict) -> dict:
    """Run one unit (EA, then polish), write its file atomically and return the record.

    ``spec`` has ``out_dir, plant, algorithm, run, seed, seed0, budget, step,
    threads, polish_options``. Top level so that process pools can pickle it.
    A SIGINT or SIGTERM during the unit raises KeyboardInterrupt and writes
    nothing (see :class:`_Signals`).
    """
    with _Signals() as sig:
        try:
            rec = _compute_unit(spec)
        except Exception as e:  # CasADi may turn an interrupt into a RuntimeError
            if sig.signum is not None:
                raise KeyboardInterrupt(f"signal {sig.signum} during the unit; nothing written") from e
            raise
        sig.check()
        atomic_write_json(unit_path(spec["out_dir"], spec["plant"], spec["algorithm"], spec["run"]), rec)
    return _jsonable(rec)


def _compute_unit(spec: dict) -> dict:
    from ..optimize.ipopt_polish import polish

    t_start = time.perf_counter()
    problem = _problem(spec["plant"], spec["step"], spec.get("source"))
    threads = max(1, int(spec["threads"]))

    from ..loop.stability import is_stable, sampled_spectral_radius
    from ..optimize.stable_cost import guarded_cost
    guard = guarded_cost(problem, spec.get("stability", "require"), workers=threads)
    decay = 0.0 if guard is None else guard.decay

    def fun(X):
        return problem.cost_batch(X, workers=threads) if guard is None else guard(X)

    optimizer = _optimizer(spec["algorithm"])
    t0 = time.perf_counter()
    res = optimizer(fun, problem.bounds, budget=spec["budget"], seed=spec["seed"])
    t_ea = time.perf_counter() - t0

    x_ea = np.asarray(res.x, dtype=float)
    J_ea = float(problem.cost(x_ea))  # the plain cost (res.fun is the guard's penalty if nothing was stable)
    t0 = time.perf_counter()
    pol = polish(problem, x_ea, require_stable=guard is not None, decay=decay,
                 **(spec.get("polish_options") or {}))
    t_polish = time.perf_counter() - t0
    x_pol = np.asarray(pol.x, dtype=float)
    J_pol = float(pol.fun)
    improved = bool(math.isfinite(J_pol) and J_pol <= J_ea)
    x_fin = x_pol if improved else x_ea
    stable_ea = bool(is_stable(problem, x_ea))
    stable = bool(is_stable(problem, x_fin)) if improved else stable_ea
    settled = bool(is_stable(problem, x_fin, 1.0 / problem.horizon)) if stable else False
    rho = float(sampled_spectral_radius(problem, x_fin))
    tau = -problem.step / math.log(rho) if 0.0 < rho < 1.0 else None
    plant = problem.plant
    rec = {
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
        "gains": x_ea.tolist(), "J": J_ea, "nfev": int(res.nfev), "nit": int(res.nit),
        "ea_message": str(res.message), "ea_options": res.get("options", {}),
        "history": np.asarray(res.history, dtype=float).tolist(),
        # the polish starts at the EA's best and keeps it when it cannot improve on it
        "polished_gains": x_fin.tolist(),
        "J_polished": J_pol if improved else J_ea,
        "stability": spec.get("stability", "require"), "stable_ea": stable_ea, "stable": stable, "settled": settled, "spectral_radius": rho,
        "slowest_time_constant": tau, "guard": None if guard is None else guard.stats(),
        "polish_options": dict(spec.get("polish_options") or {}),
        "polish": {"J_start": _float(pol.get("fun0", J_ea)), "J_end": J_pol,
                   "status": _plain(pol.get("status")), "success": bool(pol.get("success", False)),
                   "iterations": _plain(pol.get("nit")), "message": str(pol.get("message", "")),
                   "improved": improved},
        "threads": threads,
        **({"plant_source": spec["source"], "plant_digest": spec.get("plant_digest")}
           if spec.get("source") is not None else {}),
        "wall_time": {"ea": t_ea, "polish": t_polish, "total": time.perf_counter() - t_start},
        "versions": versions(),
    }
    return rec


def _float(v) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def _plain(v):
    if isinstance(v, (np.integer, int)) and not isinstance(v, bool):
        return int(v)
    if isinstance(v, (np.floating, float)):
        return float(v)
    return None if v is None else str(v)


def _stop_pool(pool: cf.ProcessPoolExecutor) -> None:
    """Stop our own pool at once: queued units are dropped, running ones are terminated
    (SIGTERM: they write nothing, and a unit is either written whole or not at all)."""
    procs = list(getattr(pool, "_processes", {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        if p.is_alive():
            p.terminate()
    for p in procs:
        p.join(timeout=5)
        if p.is_alive():
            p.kill()
            p.join(timeout=5)


# ------------------------------------------------------------------ the study
class Progress(NamedTuple):
    """What the progress callback receives after each unit (done or found finished)."""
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
              budget: int | None = None, seed0: int = 0, executor: cf.Executor | None = None,
              jobs: int = 1, fresh: bool = False, progress: Callable[[Progress], None] | None = None,
              step: float | dict | None = None, polish_options: dict | None = None,
              sources: dict | None = None, stability: str = "require") -> list[dict]:
    """Run (or resume) the study and return its records, in plant/algorithm/run order.

    Parameters
    ----------
    out_dir : path
        Results go to ``out_dir/<plant>/<algorithm>-<run>.json``.
    plants : sequence of str
        Catalogue keys, e.g. ``("WB", "VL", "WW", "OR")``, or keys of ``sources``.
    algorithms : sequence of {"ga", "es", "ca"}
    runs : int
        Independent runs per (plant, algorithm); run indices ``0 .. runs-1``.
    budget : int, optional
        Cost evaluations per EA run; default ``DEFAULT_BUDGET``.
    seed0 : int
        Root of every unit's seed (see the module notes).
    executor : concurrent.futures.Executor, optional
        Where units run; not shut down here. Default: a process pool of
        ``jobs`` workers when ``jobs > 1``, else serial.
    jobs : int
        Processes of the default pool; also the divisor of the CPU count that
        gives the CasADi threads per unit (for a passed executor, give its
        number of workers here).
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
        Keyword arguments of :func:`toolkit.optimize.ipopt_polish.polish` (e.g. ``max_iter``);
        recorded, and part of what a finished unit must match.
    sources : dict, optional
        ``plant -> plant file`` (anything :func:`toolkit.load_plant` reads) for
        plants that are not catalogue keys; see "Plants from files" in the
        module notes.
    stability : {"require", "settle", "ignore"}
        ``"require"``: the EAs and the polish keep to closed-loop stable gains
        (see "Stability" in the module notes); ``"settle"``: to gains whose slowest
        mode has a time constant of at most T; ``"ignore"``: the paper's plain
        cost. Recorded, and part of what a finished unit must match.
    """
    from ..plants.registry import load_plant
    from ..optimize.common import DEFAULT_BUDGET, check_budget

    plants = list(dict.fromkeys(plants))
    if not plants:
        raise ValueError("no plants given")
    sources = {str(k): os.fspath(v) for k, v in (sources or {}).items()}
    digests = {}
    for p in plants:
        plant = load_plant(sources.get(p, p))  # raises on unknown names and bad files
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
    if isinstance(seed0, bool) or not isinstance(seed0, (int, np.integer)) or seed0 < 0:
        raise ValueError(f"seed0 must be a non-negative int, got {seed0!r}")
    jobs = max(1, int(jobs))
    out_dir = Path(out_dir)
    root = out_dir
    root.mkdir(parents=True, exist_ok=True)
    _remove_stale_tmp(root)

    procs = jobs if (executor is not None or jobs > 1) else 1
    threads = max(1, (os.cpu_count() or 1) // procs)
    specs = [dict(out_dir=str(out_dir), plant=p, algorithm=a, run=r, seed=unit_seed(seed0, p, a, r),
                  seed0=int(seed0), budget=budget, step=steps[p],
                  threads=threads, polish_options=dict(polish_options or {}), stability=stability,
                  **({"source": sources[p], "plant_digest": digests[p]} if p in sources else {}))
             for p in plants for a in algorithms for r in range(int(runs))]
    total = len(specs)
    records: dict[tuple, dict] = {}
    best = {p: math.inf for p in plants}
    t_start = time.perf_counter()
    state = {"done": 0, "computed": 0, "t_first": None}

    def report(spec, rec, skipped):
        key = (spec["plant"], spec["algorithm"], spec["run"])
        records[key] = rec
        J = rec.get("J_polished")
        J = math.inf if J is None else float(J)
        best[spec["plant"]] = min(best[spec["plant"]], J)
        state["done"] += 1
        now = time.perf_counter()
        if not skipped:
            state["computed"] += 1
        left = total - state["done"]
        if left == 0:
            remaining = 0.0
        elif state["computed"]:
            remaining = (now - state["t_first"]) / state["computed"] * left
        else:
            remaining = math.nan
        if progress is not None:
            progress(Progress(state["done"], total, best[spec["plant"]], now - t_start, remaining,
                              spec["plant"], spec["algorithm"], spec["run"], J, skipped))

    todo = []
    for spec in specs:
        rec = None if fresh else read_unit(unit_path(out_dir, spec["plant"], spec["algorithm"], spec["run"]))
        if _finished(rec, spec):
            report(spec, rec, True)
        else:
            todo.append(spec)
    state["t_first"] = time.perf_counter()

    own = None
    if executor is None and jobs > 1 and len(todo) > 1:
        own = executor = cf.ProcessPoolExecutor(min(jobs, len(todo)), initializer=_worker_init,
                                                mp_context=multiprocessing.get_context("spawn"))
    try:
        if executor is None:
            for spec in todo:
                report(spec, run_unit(spec), False)
        else:
            # round robin over the plants, so that the workers start on different plants and
            # each plant's cost is compiled (cold disk cache) by one worker, not by all at once
            order = sorted(todo, key=lambda s: (s["run"], algorithms.index(s["algorithm"]),
                                                plants.index(s["plant"])))
            futures = {executor.submit(run_unit, spec): spec for spec in order}
            try:
                for fut in cf.as_completed(futures):
                    report(futures[fut], fut.result(), False)
            except BaseException:
                for fut in futures:
                    fut.cancel()
                if own is not None:
                    _stop_pool(own)
                    own = None
                raise
    finally:
        if own is not None:
            own.shutdown(wait=True, cancel_futures=True)
    return [records[(s["plant"], s["algorithm"], s["run"])] for s in specs]
