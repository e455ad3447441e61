"""The one study runner: units on a :class:`concurrent.futures.Executor`, an atomic store,
resume, progress and clean interruption.

Units
-----
A :class:`Unit` is one computation of a study: its identity (``key``), a picklable
top-level function ``compute(spec, threads=...) -> record`` with its picklable
argument ``spec``, and where its record is kept (``store`` and ``location``: a
:class:`FileStore` with a path, or a :class:`KeyedStore` with an entry key). Workers
only compute and return records; the process that runs the study (the *parent*)
writes every file, whole (:func:`toolkit.study.store.atomic_write_json`), because a
worker on another machine does not share the results folder.

Phases
------
A study declares each phase as data (:class:`Phase`: its name, store, unit function,
where each record is kept, which stored record counts as finished, the submission
order) and builds one :class:`Runner`, which it hands to every phase
(:meth:`Runner.run_phase`, :func:`run_phase`): the pool starts once, and no phase
takes an executor of its own.

Resume
------
A unit whose stored record matches its identity (``matches(record)``; default: any
stored record) is not recomputed; ``fresh=True`` recomputes every unit.

Executors
---------
Units run on the executor passed in (only ``submit``, ``as_completed``, ``cancel`` and
``shutdown`` of the :class:`~concurrent.futures.Executor` interface are used, so a
Dask ``Client.get_executor()`` serves as well as a local pool), else on a local
spawn-context :class:`~concurrent.futures.ProcessPoolExecutor` of ``jobs`` workers
that the runner owns and shuts down, else (``jobs == 1``, or a single unit to
compute) serially in this process.

Threads
-------
The CasADi threads of a unit are decided where it runs (:func:`worker_threads`): that
machine's CPU count divided by the number of workers sharing it. The default pool's
initializer tells its workers that number (``jobs``); a Dask worker gives a unit one
thread per worker thread slot (Dask sizes a machine's workers and their threads to its
cores: see :mod:`toolkit.study.cluster`); elsewhere it is the ``jobs`` given to the
runner (for another passed executor: its number of workers on one machine).

Workers
-------
Each unit's progress names the worker that computed it (``UnitProgress.worker``: the
Dask worker's address; None in the default pool and in this process) and how many
units each worker has computed so far in this run (``UnitProgress.workers``).

Interruption
------------
Ctrl-C or SIGTERM while units run: outstanding futures are cancelled, the runner's own
pool is stopped, every finished unit stays stored, and KeyboardInterrupt propagates
(:func:`toolkit.study.console.run_with_progress` turns it into exit status 130 and one
line on how to resume). A
signal that arrives while a unit computes in this process marks the unit as
interrupted, and it is not stored even when the signal was swallowed on the way (CasADi
turns a KeyboardInterrupt inside Ipopt into a failed solve).

Imports only upstream stages (``toolkit.loop`` for :func:`cached_problem`).
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import math
import multiprocessing
import os
import signal
import sys
import threading
import time
from dataclasses import dataclass
from typing import Any, Callable, Hashable, NamedTuple, Sequence

from .store import KeyedFile, atomic_write_json, decode, read_unit, roundtrip

__all__ = ["Unit", "UnitProgress", "Phase", "FileStore", "KeyedStore", "MemoryStore", "Runner", "run_units",
           "worker_threads", "cached_problem", "run_phase", "counting", "dask_worker", "ORPHAN_POLL", "ONE_BLAS_THREAD"]

#: Seconds between a default-pool worker's checks that the process that started it is alive.
ORPHAN_POLL = 1.0
#: ``env`` of a default pool whose units use dense linear algebra: one BLAS thread per worker,
#: so that processes x threads <= CPUs.
ONE_BLAS_THREAD = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


# ------------------------------------------------------------------ stores
class FileStore:
    """One JSON file per unit; a unit's ``location`` is its path.

    Parameters
    ----------
    nonfinite : {"null", "string"}
        How non-finite floats are written (:func:`toolkit.study.store.encode`); with
        ``"string"`` records are read back decoded.
    """

    def __init__(self, nonfinite: str = "null"):
        self.nonfinite = nonfinite

    def read(self, location) -> dict | None:
        """The stored record at ``location``, or None."""
        rec = read_unit(location)
        return decode(rec) if rec is not None and self.nonfinite == "string" else rec

    def write(self, location, record) -> None:
        """Store ``record`` at ``location`` (atomic)."""
        atomic_write_json(location, record, nonfinite=self.nonfinite)


class KeyedStore:
    """Records by key in one JSON file (:class:`toolkit.study.store.KeyedFile`); a unit's
    ``location`` is its entry key.

    Parameters
    ----------
    path : path
    schema : str
    schema_field : str
    nonfinite : {"null", "string"}
    """

    def __init__(self, path, schema: str, schema_field: str = "schema", nonfinite: str = "null"):
        self.file = KeyedFile(path, schema, schema_field, nonfinite)
        self.nonfinite = nonfinite

    def read(self, location) -> dict | None:
        """The record stored under the key ``location``, or None."""
        return self.file.get(location)

    def write(self, location, record) -> None:
        """Store ``record`` under the key ``location`` (the file is rewritten atomically)."""
        self.file.put(location, record)


class MemoryStore:
    """Records kept in memory only: nothing is stored, every unit is computed (a study that writes
    one summary file at its end)."""

    nonfinite = "string"

    def read(self, location) -> dict | None:
        """None: nothing is stored."""
        return None

    def write(self, location, record) -> None:
        """Keep nothing."""


class Unit(NamedTuple):
    """One unit of a study (see the module notes)."""
    key: Hashable
    compute: Callable[..., dict]
    spec: Any
    store: Any
    location: Any
    matches: Callable[[dict], bool] | None = None


class UnitProgress(NamedTuple):
    """What the runner's progress callback receives after each unit (computed or found stored)."""
    done: int
    total: int
    elapsed: float       # seconds since the run started
    remaining: float     # estimated seconds left (nan until a unit has been computed here)
    unit: Unit
    record: dict
    skipped: bool        # the unit was already stored
    worker: str | None = None     # the Dask worker that computed the unit (None: local)
    workers: tuple = ()           # ((worker, units computed there in this run), ...) of the Dask workers
    phase: str | None = None      # the name of the unit's phase (:class:`Phase`), if it was run as one


# ------------------------------------------------------------------ where units run
_POOL_SHARE: int | None = None   # set in the default pool's workers: workers sharing this machine


def dask_worker():
    """The Dask worker this code runs on, or None (``distributed`` is not imported here).

    Returns
    -------
    distributed.Worker or None
    """
    if "distributed" not in sys.modules:  # never import it: a local study does not need it
        return None
    try:
        return sys.modules["distributed"].get_worker()
    except (ValueError, AttributeError):
        return None


def worker_threads(share: int | None = None) -> int:
    """CasADi threads for a unit that runs in this process.

    Parameters
    ----------
    share : int, optional
        Workers sharing this machine, when this process is neither a worker of the
        runner's default pool (whose initializer sets it) nor a Dask worker.

    Returns
    -------
    int
        ``max(1, cpu_count // workers sharing the machine)``; on a Dask worker 1 (the
        unit occupies one of the worker's thread slots, each of which Dask counts as
        a core).
    """
    if _POOL_SHARE is None and dask_worker() is not None:
        return 1
    n = _POOL_SHARE or share or 1
    return max(1, (os.cpu_count() or 1) // max(1, int(n)))


_BLAS_PINNED = False


def _blas_one_thread(here: bool):
    """One BLAS thread for the unit: LAPACK's results (``eigvals`` of the spectral radius) depend
    on its thread count, which would make a record depend on the machine and the executor. A
    worker process keeps the limit; in this process it holds for the unit only."""
    global _BLAS_PINNED
    import numpy.linalg  # noqa: F401  (load the BLAS libraries before limiting them)
    import scipy.linalg  # noqa: F401
    from threadpoolctl import threadpool_limits
    if here:
        return threadpool_limits(limits=1, user_api="blas")
    if not _BLAS_PINNED:
        threadpool_limits(limits=1, user_api="blas")
        _BLAS_PINNED = True
    return contextlib.nullcontext()


def _execute(compute, spec, share, here: bool = False):
    """Run one unit where it lands (top level: executors pickle it): ``(record, worker)``,
    ``worker`` the Dask worker's address or None; ``here``: in the runner's own process."""
    w = dask_worker()
    with _blas_one_thread(here):
        return compute(spec, threads=worker_threads(share)), None if w is None else str(w.address)


def _pool_worker_init(share: int, parent: int, stop) -> None:
    """Initializer of the default pool's workers.

    Ctrl-C is the parent's business (it stops the pool), so workers ignore SIGINT; SIGTERM
    keeps its default action (a worker writes nothing, so it may die at any point). A
    worker leaves when the parent sets ``stop`` or dies without stopping it (SIGKILL, OOM
    killer: the worker is re-parented), within :data:`ORPHAN_POLL` s.
    """
    global _POOL_SHARE
    _POOL_SHARE = int(share)
    signal.signal(signal.SIGINT, signal.SIG_IGN)

    def watch():
        while not stop.wait(ORPHAN_POLL):
            if os.getppid() != parent:
                break
        os._exit(128 + signal.SIGTERM)

    threading.Thread(target=watch, name="orphan-watch", daemon=True).start()


class _Signals:
    """While a run is in progress (main thread only): SIGINT and SIGTERM set a flag, then raise
    KeyboardInterrupt. The flag survives a KeyboardInterrupt swallowed inside a unit, so that
    such a unit is never stored."""

    def __init__(self):
        self.signum = None
        self.old = {}

    def _handler(self, signum, frame):
        self.signum = signum
        raise KeyboardInterrupt(f"signal {signum}")

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                if signal.getsignal(sig) is not signal.SIG_IGN:
                    self.old[sig] = signal.signal(sig, self._handler)
        return self

    def __exit__(self, *exc):
        for sig, h in self.old.items():
            signal.signal(sig, h)
        return False

    def check(self):
        if self.signum is not None:
            raise KeyboardInterrupt(f"signal {self.signum} during the unit; nothing stored")


# ------------------------------------------------------------------ the per-process Problem cache
_PROBLEMS: dict = {}


def cached_problem(plant, *, step=None, workers: int | None = None):
    """The :class:`toolkit.Problem` of ``plant``, built once per process and arguments.

    Parameters
    ----------
    plant : str, path or Plant
        A catalogue key, a plant file or a :class:`toolkit.Plant` (cached by its digest).
    step : float, optional
        Sample step (default: the plant's default step).
    workers : int, optional
        The Problem's CasADi threads (default: all CPUs).

    Returns
    -------
    Problem
        The same object for the same arguments within one process (its compiled code
        comes from the disk cache).
    """
    from ..loop.problem import Problem
    if isinstance(plant, (str, os.PathLike)):
        name = os.fspath(plant)
    else:
        from ..plants.registry import plant_digest
        name = ("digest", plant_digest(plant))
    key = (name, None if step is None else float(step), None if workers is None else int(workers))
    if key not in _PROBLEMS:
        kw = {} if workers is None else {"workers": int(workers)}
        _PROBLEMS[key] = Problem(plant, step=step, **kw)
    return _PROBLEMS[key]


# ------------------------------------------------------------------ the runner
class Runner:
    """Runs lists of units (:meth:`run`), one phase after the other, on one executor.

    Parameters
    ----------
    executor : concurrent.futures.Executor, optional
        Where units run; never shut down here. Default: a local spawn-context process
        pool of ``jobs`` workers, created when a phase has more than one unit to
        compute and shut down by :meth:`close` (or leaving the ``with`` block).
    jobs : int
        Workers of the default pool (``1``: serial, in this process), and the number of
        workers sharing a machine for the thread decision (:func:`worker_threads`).
    env : dict, optional
        Environment variables of the default pool's workers (set while they start),
        e.g. ``{"OMP_NUM_THREADS": "1"}``.
    """

    def __init__(self, executor: cf.Executor | None = None, jobs: int = 1, env: dict | None = None):
        self.executor, self.jobs, self.env = executor, max(1, int(jobs)), dict(env or {})
        self._own = None
        self._stop = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    def close(self) -> None:
        """Shut down the runner's own pool (a passed executor is left alone)."""
        if self._own is not None:
            self._own.shutdown(wait=True, cancel_futures=True)
            self._own = None

    def workers(self) -> cf.Executor | None:
        """Where this runner's units run, for other work of the same study (the report's figures).

        Returns
        -------
        concurrent.futures.Executor or None
            The passed executor, else the runner's own pool (started now if it has not
            been), or None for a serial runner (``jobs == 1``).
        """
        if self.executor is not None:
            return self.executor
        return self._pool(self.jobs) if self.jobs > 1 else None

    def _abort(self) -> None:
        """Stop the runner's own pool at once: queued units are dropped, running ones end
        (their workers exit; nothing of theirs is stored)."""
        if self._own is not None:
            self._stop.set()
            self._own.shutdown(wait=True, cancel_futures=True)
            self._own = None

    def _pool(self, n: int) -> cf.Executor:
        if self._own is None:
            ctx = multiprocessing.get_context("spawn")
            self._stop = ctx.Event()
            self._own = cf.ProcessPoolExecutor(min(self.jobs, n), mp_context=ctx, initializer=_pool_worker_init,
                                               initargs=(self.jobs, os.getpid(), self._stop))
        return self._own

    def run(self, units: Sequence[Unit], *, fresh: bool = False,
            progress: Callable[[UnitProgress], None] | None = None,
            order: Callable[[Unit], Any] | None = None, phase: str | None = None) -> list[dict]:
        """Compute (or take from the store) every unit; return the records in ``units`` order.

        Parameters
        ----------
        units : sequence of Unit
            Keys must be unique.
        fresh : bool
            Recompute units that are already stored.
        progress : callable, optional
            ``progress(p)`` with a :class:`UnitProgress` after every unit, stored ones included.
        order : callable, optional
            Sort key of the units to compute: the order they are submitted in.
        phase : str, optional
            The units' phase, named in their progress (``UnitProgress.phase``).

        Returns
        -------
        list of dict
            Each unit's record as its store gives it back.
        """
        units = list(units)
        total = len(units)
        records: dict = {}
        t_start = time.perf_counter()
        state = {"done": 0, "computed": 0, "t_first": t_start}
        by_worker: dict = {}

        def report(unit, rec, skipped, worker=None):
            records[unit.key] = rec
            state["done"] += 1
            state["computed"] += not skipped
            now = time.perf_counter()
            left = total - state["done"]
            if left == 0:
                remaining = 0.0
            elif state["computed"]:
                remaining = (now - state["t_first"]) / state["computed"] * left
            else:
                remaining = math.nan
            if worker is not None:
                by_worker[worker] = by_worker.get(worker, 0) + 1
            if progress is not None:
                progress(UnitProgress(state["done"], total, now - t_start, remaining, unit, rec, skipped,
                                      worker, tuple(sorted(by_worker.items())), phase))

        todo = []
        for u in units:
            rec = None if fresh else u.store.read(u.location)
            if rec is not None and (u.matches is None or u.matches(rec)):
                report(u, rec, True)
            else:
                todo.append(u)
        if order is not None:
            todo.sort(key=order)
        state["t_first"] = time.perf_counter()

        def store(unit, done):
            rec, worker = done
            unit.store.write(unit.location, rec)
            report(unit, roundtrip(rec, unit.store.nonfinite), False, worker)

        with _Signals() as sig:
            executor = self.executor
            if executor is None and self.jobs > 1 and len(todo) > 1:
                executor = self._pool(len(todo))
            if executor is None:
                for u in todo:
                    try:
                        done = _execute(u.compute, u.spec, self.jobs, here=True)
                    except Exception as e:  # CasADi may turn an interrupt into a RuntimeError
                        if sig.signum is not None:
                            raise KeyboardInterrupt(f"signal {sig.signum} during the unit; nothing stored") from e
                        raise
                    sig.check()
                    store(u, done)
            else:
                futures = self._submit(executor, todo)
                try:
                    for fut in cf.as_completed(futures):
                        done = fut.result()
                        sig.check()
                        # drop the future once stored: a Dask cluster then forgets the result, and
                        # does not recompute finished units when a worker that held them dies
                        store(futures.pop(fut), done)
                except BaseException:
                    for fut in futures:
                        fut.cancel()
                    if executor is self._own:
                        self._abort()
                    raise
        return [records[u.key] for u in units]

    def run_phase(self, phase: Phase, specs: dict, *, fresh: bool = False,
                  progress: Callable[[UnitProgress], None] | None = None) -> list[dict]:
        """Run (or take from the store) every unit of ``phase``; return the records in ``specs`` order.

        Parameters
        ----------
        phase : Phase
        specs : dict
            ``{key: spec}``: the units' identities (unique) and their arguments.
        fresh, progress
            As :meth:`run`.

        Returns
        -------
        list of dict
        """
        units = phase.units(specs)
        if phase.local and (self.executor is not None or self.jobs > 1):
            with Runner() as here:
                return here.run(units, fresh=fresh, progress=progress, order=phase.order, phase=phase.name)
        return self.run(units, fresh=fresh, progress=progress, order=phase.order, phase=phase.name)

    def _submit(self, executor, todo) -> dict:
        env = self.env if executor is self._own else {}
        old = {k: os.environ.get(k) for k in env}
        os.environ.update({k: str(v) for k, v in env.items()})
        try:  # the default pool starts its workers as units are submitted
            return {executor.submit(_execute, u.compute, u.spec, self.jobs): u for u in todo}
        finally:
            for k, v in old.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v


@dataclass(frozen=True)
class Phase:
    """One phase of a study, declared as data: what its units compute and where their records are kept.

    A phase's units are its ``specs`` (``{key: spec}``, the key the unit's identity): each is
    ``unit(spec, threads=...)``, stored in ``store`` at ``location(key, spec)``. The runner a study
    hands over runs it (:meth:`Runner.run_phase`, or :func:`run_phase` with a runner of its own).

    Parameters
    ----------
    name : str
        What the units are (e.g. ``"robustness analyses"``); each unit's progress names it
        (``UnitProgress.phase``).
    store : FileStore, KeyedStore or MemoryStore
        Where the records are kept.
    unit : callable
        ``unit(spec, threads=...) -> record``, top level (executors pickle it).
    location : callable, optional
        ``location(key, spec)``: where a unit's record is kept; default ``key[0]`` (a keyed
        store's entry key).
    matches : callable, optional
        ``matches(record, spec)``: whether a stored record is this unit's (default: any stored record).
    order : callable, optional
        Sort key of the units to compute (a :class:`Unit`): the order they are submitted in.
    local : bool
        Run every unit in this process, whatever the runner's executor (light units, that a
        pool would only slow down).
    """
    name: str
    store: Any
    unit: Callable[..., dict]
    location: Callable[[Hashable, Any], Any] | None = None
    matches: Callable[[dict, Any], bool] | None = None
    order: Callable[[Unit], Any] | None = None
    local: bool = False

    def units(self, specs: dict) -> list[Unit]:
        """The :class:`Unit` of every ``(key, spec)`` of ``specs``, in its order."""
        where = self.location or (lambda key, spec: key[0])
        match = self.matches
        return [Unit(key, self.unit, spec, self.store, where(key, spec),
                     None if match is None else (lambda rec, spec=spec: match(rec, spec)))
                for key, spec in specs.items()]


def run_units(units: Sequence[Unit], *, fresh: bool = False, progress: Callable[[UnitProgress], None] | None = None,
              order: Callable[[Unit], Any] | None = None, runner: Runner | None = None) -> list[dict]:
    """``runner.run(units, ...)``, on a serial :class:`Runner` of its own unless one is given.

    Parameters
    ----------
    units, fresh, progress, order
        As :meth:`Runner.run`.
    runner : Runner, optional
        Run on this runner and leave it open: a study of several phases hands one to every
        phase, so that its pool starts once and its workers keep what they loaded between phases.

    Returns
    -------
    list of dict
        The records in ``units`` order.
    """
    if runner is not None:
        return runner.run(units, fresh=fresh, progress=progress, order=order)
    with Runner() as own:
        return own.run(units, fresh=fresh, progress=progress, order=order)


def run_phase(phase: Phase, specs: dict, *, fresh: bool = False,
              progress: Callable[[UnitProgress], None] | None = None, runner: Runner | None = None) -> list[dict]:
    """:meth:`Runner.run_phase` on ``runner``, or on a serial :class:`Runner` of its own.

    Parameters
    ----------
    phase, specs, fresh, progress
        As :meth:`Runner.run_phase`.
    runner : Runner, optional
        The study's runner (default: serial, in this process).

    Returns
    -------
    list of dict
        The records in ``specs`` order.
    """
    if runner is not None:
        return runner.run_phase(phase, specs, fresh=fresh, progress=progress)
    with Runner() as own:
        return own.run_phase(phase, specs, fresh=fresh, progress=progress)


def counting(progress: Callable[[UnitProgress], None] | None = None):
    """``(count, report)``: a progress callback ``report`` that counts the units computed now
    (``count[0]``; units found stored are not counted) and passes each unit on to ``progress``."""
    count = [0]

    def report(u):
        count[0] += not u.skipped
        if progress is not None:
            progress(u)

    return count, report
