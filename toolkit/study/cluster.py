"""Studies on a Dask ``distributed`` cluster: the executor the study runner's units run on.

:func:`cluster_executor` connects to a running scheduler (``dask scheduler``, workers
started with ``dask worker ADDRESS --nthreads 1``) or starts a
:class:`distributed.LocalCluster` of single-threaded worker processes here, and yields
the client's :class:`concurrent.futures.Executor` (``Client.get_executor``), which
:class:`toolkit.study.runner.Runner` and :func:`toolkit.run_study` take like a local
pool. Leaving the ``with`` block closes the client (and the local cluster).

Nothing but the package is needed on a worker: units are pickled top-level functions
and specs, the parent writes every result file, and each worker compiles the cost
into its own machine's cache (:mod:`toolkit.codegen.compile`, content-hash keyed,
published atomically) the first time a unit there needs it. :class:`ToolkitLogging`,
registered on every worker, sends the ``toolkit`` log (the compile messages) to the
worker's log.

Faults
------
A worker that dies while it runs a unit (kill -9, OOM killer) has the unit rerun on
another worker by the scheduler (up to its ``distributed.scheduler.allowed-failures``
deaths of one task, default 3; :data:`ALLOWED_FAILURES` for a local cluster); the
unit's seed depends only on its identity, so the rerun gives the same record. A unit
that *raises* is not retried (a deterministic error would only raise again): the
error reaches the parent, as with the local pool. A scheduler that cannot be reached
within ``timeout`` seconds, or that goes away while units run, raises
:class:`ClusterError` with one line naming its address; every unit finished before
stays stored.

Threads
-------
A unit on a Dask worker uses one CasADi thread per worker thread slot it occupies
(:func:`toolkit.study.runner.worker_threads`): Dask gives a machine as many worker
threads as it has cores, so ``--nthreads 1`` workers, one per core, run one unit each
on one thread.

``distributed`` is an optional dependency (the ``[distributed]`` extra); ``import
toolkit`` does not import this module.
"""

from __future__ import annotations

import asyncio
import concurrent.futures as cf
import contextlib
import logging
import sys
from typing import Iterator

import dask.config
import distributed

__all__ = ["cluster_executor", "ClusterError", "ToolkitLogging", "CONNECT_TIMEOUT", "ALLOWED_FAILURES",
           "worker_count"]

#: Seconds to wait for the scheduler (and for a local cluster's workers) before giving up.
CONNECT_TIMEOUT = 10.0
#: Deaths of the worker running a unit before a local cluster gives the unit up (Dask's default).
ALLOWED_FAILURES = 3


class ClusterError(RuntimeError):
    """The scheduler cannot be reached, or went away while units ran (the message is one line)."""


class ToolkitLogging(distributed.WorkerPlugin):
    """Worker plugin: the ``toolkit`` logger's INFO messages go to the worker's log (stderr).

    Parameters
    ----------
    level : int
        Lowest level passed on (default ``logging.INFO``).
    """

    name = "toolkit-logging"

    def __init__(self, level: int = logging.INFO):
        self.level = level

    def setup(self, worker):
        """Attach one stderr handler to the ``toolkit`` logger of the worker's process."""
        log = logging.getLogger("toolkit")
        log.setLevel(self.level)
        if not any(getattr(h, "_toolkit_worker", False) for h in log.handlers):
            h = logging.StreamHandler(sys.stderr)
            h.setFormatter(logging.Formatter(f"%(asctime)s - toolkit - %(levelname)s - [{worker.address}] "
                                             "%(message)s"))
            h._toolkit_worker = True
            log.addHandler(h)
            log.propagate = False


class _DropCancelled(logging.Filter):
    """Drops the client's tracebacks of the tasks it cancels while it closes after losing the
    scheduler (the study's own one-line error says what happened)."""

    def filter(self, record):
        return not (record.exc_info and isinstance(record.exc_info[1], asyncio.CancelledError))


def worker_count(executor) -> int:
    """Workers connected to the scheduler of a :func:`cluster_executor` executor.

    Parameters
    ----------
    executor : distributed.cfexecutor.ClientExecutor

    Returns
    -------
    int
    """
    return len(executor._client.scheduler_info(n_workers=-1).get("workers", {}))


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__


@contextlib.contextmanager
def cluster_executor(scheduler: str | None = None, *, local_workers: int | None = None,
                     timeout: float = CONNECT_TIMEOUT) -> Iterator[cf.Executor]:
    """An executor on a Dask cluster, closed on leaving the ``with`` block.

    Parameters
    ----------
    scheduler : str, optional
        Address of a running scheduler, e.g. ``"tcp://10.0.0.5:8786"``.
    local_workers : int, optional
        Instead: start a :class:`distributed.LocalCluster` of this many single-threaded
        worker processes on this machine (its dashboard on a free port, not 8787).
    timeout : float
        Seconds to wait for the scheduler, or for the local cluster to start.

    Yields
    ------
    concurrent.futures.Executor
        ``Client.get_executor(pure=False)``: every submitted unit is its own task.

    Raises
    ------
    ValueError
        Neither or both of ``scheduler`` and ``local_workers`` given, or ``local_workers < 1``.
    ClusterError
        The scheduler cannot be reached within ``timeout`` s, or goes away (or the
        cluster loses the units' futures) inside the block, or a unit's workers died
        more often than the scheduler allows.
    """
    if (scheduler is None) == (local_workers is None):
        raise ValueError("give exactly one of scheduler and local_workers")
    if local_workers is not None and int(local_workers) < 1:
        raise ValueError(f"local_workers must be >= 1, got {local_workers!r}")
    with contextlib.ExitStack() as stack:
        if scheduler is None:
            with dask.config.set({"distributed.scheduler.allowed-failures": ALLOWED_FAILURES}):
                cluster = stack.enter_context(distributed.LocalCluster(
                    n_workers=int(local_workers), threads_per_worker=1, processes=True, dashboard_address=":0",
                    timeout=timeout))
            address = cluster.scheduler_address
            target = cluster
        else:
            address = target = str(scheduler)
        try:
            client = stack.enter_context(distributed.Client(target, timeout=timeout))
        except (OSError, TimeoutError, ValueError) as exc:
            why = _one_line(exc)
            raise ClusterError(f"cannot reach the Dask scheduler at {address} within {timeout:g} s"
                               + ("" if why.startswith("Timed out") else f" ({why})")) from None
        client.register_plugin(ToolkitLogging())
        client_log, quiet = logging.getLogger("distributed.client"), _DropCancelled()
        client_log.addFilter(quiet)
        executor = client.get_executor(pure=False)
        try:
            yield executor
        except distributed.KilledWorker as exc:
            raise ClusterError(f"the workers running one unit died more often than the Dask scheduler at {address} "
                               f"allows ({_one_line(exc)}); finished units are kept") from None
        except (cf.CancelledError, distributed.comm.CommClosedError, OSError) as exc:
            if client.status == "running" and not isinstance(exc, cf.CancelledError):
                raise
            why = "the client closed" if isinstance(exc, cf.CancelledError) else _one_line(exc)
            raise ClusterError(f"lost the Dask scheduler at {address} ({why}); finished units are kept, "
                               "run the same command again to resume") from None
        finally:
            executor._shutdown = True  # no new units; the client's close drops any left
            client_log.removeFilter(quiet)
