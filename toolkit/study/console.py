"""A study on the console: one progress line per unit, SIGTERM stopping it as Ctrl-C does, and
its exit status (0 done, 130 interrupted, every finished unit kept and one line on how to resume).

The study scripts (:mod:`toolkit.cli.studies`) call a study or one of its phases through
:func:`run_with_progress`; the runner (:mod:`toolkit.study.runner`) keeps what each unit
finished, so an interruption loses only the units still computing.
"""

from __future__ import annotations

import math
import signal
import sys
import time

__all__ = ["clock", "raise_interrupt", "unit_line", "phase_line", "worker_note", "run_with_progress"]


def clock(seconds) -> str:
    """``m:ss`` (or ``h:mm:ss`` from an hour on); ``"?"`` for None or non-finite."""
    if seconds is None or not math.isfinite(seconds):
        return "?"
    s = int(round(seconds))
    return f"{s // 3600:d}:{s % 3600 // 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60:d}:{s % 60:02d}"


def raise_interrupt(signum, frame):
    """Signal handler (for SIGTERM) that raises KeyboardInterrupt, so a study stops as on Ctrl-C."""
    raise KeyboardInterrupt(f"signal {signum}")


def unit_line(p) -> str:
    """The progress line of one unit of :func:`toolkit.run_study` (a :class:`toolkit.study.Progress`)."""
    width = len(str(p.total))
    what = "already done" if p.skipped else f"J = {p.J:.10g}"
    return (f"[{p.done:{width}d}/{p.total}] {p.plant} {p.algorithm} run {p.run}: {what}; "
            f"best {p.plant} J {p.best:.10g}; elapsed {clock(p.elapsed)}, remaining ~{clock(p.remaining)}"
            + worker_note(p))


def phase_line(what: str):
    """The progress line of a stored phase's units (``p.unit.key[1]`` names the plant,
    ``p.unit.spec["kind"]`` the computation): a ``line`` for :func:`run_with_progress` that
    prints nothing for a unit found stored."""
    def line(p):
        if p.skipped:
            return None
        return (f"[{what} {p.done}/{p.total}] {p.unit.key[1]} {p.unit.spec['kind']} ({p.record['seconds']:.1f} s); "
                f"elapsed {clock(p.elapsed)}" + worker_note(p))
    return line


def run_with_progress(total: int | None, run, line=unit_line, what: str = "units") -> tuple[int, float, dict]:
    """Call ``run(progress)`` (a study or one of its phases), printing ``line(p)`` per unit.

    SIGTERM stops the study as Ctrl-C does; either way the units already
    finished stay on disk and one line on stderr says how to resume.

    Parameters
    ----------
    total : int or None
        Number of units (for the message of an interrupted run), if known.
    run : callable
        ``run(progress)``; ``progress`` is the callback to pass to the study
        (:func:`toolkit.run_study`, or the runner of a phase).
    line : callable
        ``line(p) -> str or None`` for the progress object ``p`` of a unit (it has
        ``skipped``; None prints nothing); default :func:`unit_line`.
    what : str
        What the units are, in the closing line.

    Returns
    -------
    (int, float, dict)
        Exit status (0, or 130 when interrupted), wall time in seconds, and the
        counts ``{"computed", "skipped"}`` of units computed now and found finished.
    """
    state = {"computed": 0, "skipped": 0}

    def progress(p):
        state["skipped" if p.skipped else "computed"] += 1
        text = line(p)
        if text is not None:
            print(text, flush=True)

    old = signal.signal(signal.SIGTERM, raise_interrupt)
    t0 = time.perf_counter()
    try:
        run(progress)
    except KeyboardInterrupt:
        n = state["computed"] + state["skipped"]
        print(f"\ninterrupted after {clock(time.perf_counter() - t0)}: {n} "
              f"{f'of {total} ' if total is not None else ''}{what} finished and kept; run the same command "
              f"again to resume", file=sys.stderr)
        return 130, time.perf_counter() - t0, state
    finally:
        signal.signal(signal.SIGTERM, old)
    wall = time.perf_counter() - t0
    print(f"total wall time {wall:.1f} s ({clock(wall)}) for {state['computed']} computed and "
          f"{state['skipped']} already finished {what}", flush=True)
    return 0, wall, state


def worker_note(p) -> str:
    """``"; on WORKER; units per worker A 3, B 2"`` for a unit computed on a Dask worker (a progress
    object with ``worker`` and ``workers``, :class:`toolkit.study.UnitProgress`), else ``""``."""
    worker = getattr(p, "worker", None)
    if worker is None:
        return ""
    counts = ", ".join(f"{w} {n}" for w, n in getattr(p, "workers", ()))
    return f"; on {worker}; units per worker {counts}"
