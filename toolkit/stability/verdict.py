"""The guard's verdict: :func:`is_stable`, the Nyquist verdict reached in the cheapest order, and
:func:`closed_loop_stable`, both tests (sampled and continuous) with whether they agree.

:func:`is_stable` tries, in order: a real right-half-plane pole from opposite signs of ``F`` at the
two ends of the real-axis screen; the neutral operator without the roots of its polynomial, cached
on the derivative gains; then the count on the contour, skipping samples where ``|F - 1|`` is
provably small; a sign change anywhere on the real axis where the count is unresolved. Which step
decided each verdict, and its time, is counted by :func:`verdict_log`.
"""

from __future__ import annotations

import contextlib
import contextvars
import math
import time

import numpy as np

from ..loop.robust_problem import RobustProblem
from . import nyquist
from .contour import _contour_args, _stacked_contour
from .neutral import neutral_stable
from .nyquist import _nyquist_decay_plant_check, winding_count, nyquist_stable
from .real_axis import _real_axis_ends, real_axis_ends_differ, real_axis_root
from .sampled import STABILITY_TOL, sampled_spectral_radius

__all__ = ["closed_loop_stable", "is_stable", "stable_on_all", "prepare", "VerdictLog", "verdict_log"]

def closed_loop_stable(problem, gains) -> dict:
    """Both stability tests on a :class:`~toolkit.Problem` (its paired plant, step and filter).

    Returns ``{"stable", "spectral_radius", "sampled_stable", "nyquist", "agree"}``:
    ``stable`` is the continuous-time (Nyquist) verdict, ``sampled_stable``
    is ``spectral_radius < 1 - STABILITY_TOL``, ``agree`` whether the two match.
    """
    g = problem.check_gains(gains) if hasattr(problem, "check_gains") else np.asarray(gains, float)
    loop = problem.loop if hasattr(problem, "loop") else problem
    rho = sampled_spectral_radius(loop, g)
    nyq = nyquist_stable(loop.plant, g, loop.derivative_filter)
    sampled = bool(rho < 1.0 - STABILITY_TOL)
    return {"stable": nyq["stable"], "spectral_radius": rho, "sampled_stable": sampled,
            "nyquist": nyq, "agree": sampled == nyq["stable"]}


def is_stable(problem_or_loop, gains, decay: float = 0.0) -> bool:
    """Fast verdict: is the closed loop stable at ``gains``?

    Parameters
    ----------
    problem_or_loop : Problem, RobustProblem or SampledLoop
        The plant, step and derivative filter; for a :class:`~toolkit.loop.robust_problem.RobustProblem`,
        every model of its set (:func:`stable_on_all`).
    gains : array_like, shape (3n,)
        Decentralized PID gains ``(Kp1, Ki1, Kd1, ...)``.
    decay : float
        0: plain asymptotic stability. ``> 0`` (1 / plant time unit): every mode
        must decay at least as fast as ``exp(-decay t)``.

    Returns
    -------
    bool

    Notes
    -----
    With ``decay > 0`` (1 / plant time unit): do all its modes decay at least as fast
    as ``exp(-decay t)`` (:func:`nyquist_decay`; the fallback is the sampled spectral
    radius against ``exp(-decay h)``)?

    The verdict of :func:`nyquist_stable` (:func:`nyquist_decay`), exact delays, reached
    in the cheapest order, each step exact: a sign change of the real function
    ``F(sigma) = det(I + G C)(sigma)`` on the positive real axis is a real closed-loop pole in
    the right half plane, looked for first between the two ends of the screen's samples
    (:func:`real_axis_ends_differ`, a few dozen float operations); the neutral operator
    (:func:`neutral_stable`, cached on the high-frequency controller gains) must be stable;
    then the Nyquist count; where its phase is unresolved, the sign change on all the screen's
    samples (:func:`real_axis_root`: a real zero, which a resolved count counts too). It falls
    back to the sampled spectral radius (:func:`sampled_spectral_radius`, much slower) when the
    Nyquist phase could not be resolved on some frequency interval.
    The two agree on the paper's gain sets and on the Kp-scaling stability boundary to
    about 1e-4 (``tests/stability/``). Non-finite gains are unstable. Which
    step decided, and its time, go to every active :func:`verdict_log`.
    """
    if isinstance(problem_or_loop, RobustProblem):  # stable on every model of its set
        return stable_on_all(problem_or_loop, gains, decay)  # each model's verdict is logged by its own call
    t0 = time.perf_counter()
    stable, how = _verdict(problem_or_loop, gains, float(decay))
    dt = time.perf_counter() - t0
    logs = _VERDICT_LOGS.get()
    call = None
    if any(log.calls is not None for log in logs):
        loop = problem_or_loop.loop if hasattr(problem_or_loop, "loop") else problem_or_loop
        call = (loop, np.array(gains, dtype=float).ravel(), float(decay))
    for log in logs:
        log.add(how, stable, dt, call)
    return stable


def stable_on_all(robust_problem, gains, decay: float = 0.0) -> bool:
    """Whether ``gains`` stabilize every model and every guard model of a robust problem.

    Parameters
    ----------
    robust_problem : RobustProblem
        Its :attr:`~toolkit.RobustProblem.stability_loops` are asked.
    gains : array_like, shape (3n,)
        Decentralized PID gains.
    decay : float
        As :func:`is_stable`.

    Returns
    -------
    bool
        Each model's verdict is :func:`is_stable` (and logged by it).

    Notes
    -----
    Models are visited last-failure first (:meth:`~toolkit.RobustProblem.holds_on_all`: a model
    that rejected an earlier point is asked first next time), so a rejection usually costs one
    verdict; the order depends only on the sequence of calls, so a seeded run stays reproducible.
    """
    return robust_problem.holds_on_all(lambda loop: is_stable(loop, gains, decay))


def _verdict(problem_or_loop, gains, decay: float) -> tuple[bool, str]:
    loop = problem_or_loop.loop if hasattr(problem_or_loop, "loop") else problem_or_loop
    g = np.asarray(gains, dtype=float).ravel()
    if not np.all(np.isfinite(g)):
        return False, "nonfinite"
    plant, Tf = loop.plant, float(loop.derivative_filter)
    # the two ends of the real-axis screen first: a few dozen float operations that decide most
    # grossly unstable gains, before the neutral test and the full screen
    if real_axis_ends_differ(plant, g, Tf):
        return False, "screen"
    if not neutral_stable(plant, g, Tf, decay):
        return False, "neutral"
    if decay:
        try:
            _nyquist_decay_plant_check(plant, decay, Tf)
        except ValueError:
            if real_axis_root(plant, g, Tf):            # as when the screen came first
                return False, "screen"
            raise
    # The sign change on all the screen's samples decides about 1 in 100 of the gains that get this
    # far and costs a sixth of a count: it comes after a resolved count (which counts the real
    # zero it would find, so says unstable too) and before the fallback.
    winding, finite, unresolved = winding_count(plant, g, Tf, decay)
    if unresolved == 0 and math.isfinite(winding):
        return bool(int(round(winding)) == 0 and finite), "nyquist"
    if real_axis_root(plant, g, Tf):
        return False, "screen"
    if decay:
        return bool(sampled_spectral_radius(loop, g) < math.exp(-decay * loop.h)), "fallback"
    return bool(sampled_spectral_radius(loop, g) < 1.0 - STABILITY_TOL), "fallback"


def prepare(problem_or_loop, decay: float = 0.0) -> float:
    """Build what the guard's verdicts on ``problem_or_loop`` share, before the first one asks: the
    contour's tables (:func:`_stacked_contour`, from the disk where stored), the compiled contour
    pass (:mod:`toolkit.stability.contour_kernel`, compiled once per machine) and the real-axis screen's
    samples; for a :class:`~toolkit.loop.robust_problem.RobustProblem`, of every model it asks.

    Parameters
    ----------
    problem_or_loop : Problem, RobustProblem or SampledLoop
    decay : float
        The verdicts' decay rate (:func:`is_stable`); a rate the plant's poles refuse
        (:func:`nyquist_decay`) prepares nothing.

    Returns
    -------
    float
        Seconds spent (a :class:`~toolkit.StableCost` records them as its ``setup_seconds``).
    """
    t0 = time.perf_counter()
    loops = getattr(problem_or_loop, "stability_loops", None)
    if loops is None:
        loops = [problem_or_loop.loop if hasattr(problem_or_loop, "loop") else problem_or_loop]
    for loop in loops:
        plant, Tf = loop.plant, float(loop.derivative_filter)
        _real_axis_ends(plant, Tf)
        if decay:
            try:
                _nyquist_decay_plant_check(plant, float(decay), Tf)
            except ValueError:
                continue
        _stacked_contour(plant, Tf, float(decay))
        if nyquist.CONTOUR_PASS == "auto":
            _contour_args(plant, Tf, float(decay))
    return time.perf_counter() - t0


class VerdictLog:
    """What :func:`is_stable` decided inside a :func:`verdict_log` block: counts and seconds by step.

    Attributes
    ----------
    counts, seconds : dict
        ``{step: number of verdicts}`` and ``{step: seconds}``; steps ``"nonfinite"``,
        ``"neutral"`` (the neutral operator is unstable), ``"screen"`` (a real closed-loop
        pole, :func:`real_axis_root`), ``"nyquist"`` (the Nyquist count) and ``"fallback"``
        (the sampled spectral radius).
    unstable : int
        Verdicts that said unstable.
    calls : list or None
        With ``record=True``: ``(loop, gains, decay, stable, step)`` of every verdict, in order.
    """

    STEPS = ("nonfinite", "neutral", "screen", "nyquist", "fallback")

    def __init__(self, record: bool = False):
        self.counts = dict.fromkeys(self.STEPS, 0)
        self.seconds = dict.fromkeys(self.STEPS, 0.0)
        self.unstable = 0
        self.calls = [] if record else None

    def add(self, step: str, stable: bool, seconds: float, call: tuple | None = None) -> None:
        """Count one verdict.

        Parameters
        ----------
        step : str
            One of :attr:`STEPS`.
        stable : bool
            The verdict.
        seconds : float
            Its wall time.
        call : tuple, optional
            ``(loop, gains, decay)`` of the verdict, kept when the log records.
        """
        self.counts[step] = self.counts.get(step, 0) + 1
        self.seconds[step] = self.seconds.get(step, 0.0) + float(seconds)
        self.unstable += not stable
        if self.calls is not None and call is not None:
            self.calls.append((*call, bool(stable), step))

    def merge(self, other: "VerdictLog") -> None:
        """Add the counts and seconds of ``other``.

        Parameters
        ----------
        other : VerdictLog
        """
        for k, c in other.counts.items():
            self.counts[k] = self.counts.get(k, 0) + c
            self.seconds[k] = self.seconds.get(k, 0.0) + other.seconds[k]
        self.unstable += other.unstable

    @property
    def total(self) -> int:
        """Number of verdicts."""
        return int(sum(self.counts.values()))

    def stats(self) -> dict:
        """``{"verdicts", "unstable", "seconds", "by_step": {step: {"count", "seconds"}}}``."""
        return {"verdicts": self.total, "unstable": int(self.unstable),
                "seconds": float(sum(self.seconds.values())),
                "by_step": {k: {"count": int(self.counts[k]), "seconds": float(self.seconds[k])}
                            for k in self.counts}}


_VERDICT_LOGS: contextvars.ContextVar = contextvars.ContextVar("verdict_logs", default=())


@contextlib.contextmanager
def verdict_log(record: bool = False):
    """Context manager: every :func:`is_stable` verdict inside the block is counted in the
    :class:`VerdictLog` it yields (nested blocks each count what happens inside them).

    Parameters
    ----------
    record : bool
        Also keep every verdict's loop, gains and decay (:attr:`VerdictLog.calls`), e.g. to
        replay the guard's workload (:func:`toolkit.bench.breakdown.guard_replay_rows`).

    Yields
    ------
    VerdictLog
    """
    log = VerdictLog(record)
    token = _VERDICT_LOGS.set(_VERDICT_LOGS.get() + (log,))
    try:
        yield log
    finally:
        _VERDICT_LOGS.reset(token)
