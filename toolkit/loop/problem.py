"""`Problem`: the multiloop PID tuning cost of one plant, compiled and ready to call."""

from __future__ import annotations

import functools
import math
import numbers
import os
import threading
import warnings
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..codegen import CostKernel, GradientKernel, UnsupportedGraph, compile_functions
from ..plants.registry import load_plant
from .graph import SampledLoop
from .limits import LimitError, LimitWarning, check_work, option, significant_times
from ..plants.model import Plant

__all__ = ["Problem", "Simulation", "default_step"]

#: The paper's search box for every gain.
GAIN_BOUNDS = (-6.0, 6.0)


#: Cap on the default number of steps ``N = T/h`` (see :func:`default_step`).
MAX_DEFAULT_STEPS = 20_000


def _divides_all(c: float, delays) -> bool:
    """Whether the step ``c`` divides every delay (to a relative 1e-9)."""
    return all(abs(dl / c - round(dl / c)) < 1e-9 * max(1.0, dl / c) for dl in delays)


def _capped_step(step: float, horizon: float, delays, max_steps: int) -> float:
    """The cap of :func:`default_step`: the smallest 1-2-5 step with ``horizon/h <= max_steps``.

    Among the 1-2-5 numbers in ``[horizon/max_steps, 10*horizon/max_steps)`` (one decade,
    three candidates) the smallest that divides every delay; if none does, the smallest.
    Returns ``step`` itself when it already keeps the count within the cap.
    """
    lo = horizon / max_steps
    if step >= lo * (1 - 1e-12):
        return step
    e = math.floor(math.log10(lo))
    cands = sorted(m * 10.0 ** k for k in (e, e + 1) for m in (1, 2, 5))
    cands = [float(f"{c:.12g}") for c in cands if lo * (1 - 1e-12) <= c < 10 * lo * (1 - 1e-12)]
    for c in cands:
        if _divides_all(c, delays):
            return c
    return cands[0]


def default_step(plant: Plant, horizon: float | None = None,
                 max_steps: int | None = MAX_DEFAULT_STEPS) -> float:
    """Default sample step for ``plant``, in its time unit.

    Rule: the largest 1-2-5 number no larger than a twentieth of the shortest
    significant delay or lag time constant that divides every significant
    delay (so that the loop is second-order accurate, see
    :mod:`toolkit.loop.sampling`); if none does down to a hundredth of that, the
    1-2-5 number itself. A delay is *negligible* (it sets neither the step nor
    the divisibility) when it is below 1 % of its own element's shortest lag.
    On the paper's plants this puts J within 0.01 % of its step -> 0 limit;
    ``python -m toolkit convergence`` prints J at h, h/2, h/4 and the
    extrapolated limit for any plant.

    Cap: if that step needs more than ``max_steps`` (default
    :data:`MAX_DEFAULT_STEPS` = 20 000) steps over ``horizon``, the step is
    instead the smallest 1-2-5 number ``h`` with ``horizon / h <= max_steps``
    that divides every significant delay, searching one decade
    (``[T/max_steps, 10 T/max_steps)``, three candidates); if none there
    does, the smallest such number (the loop is then first order in ``h``).
    The cap exists because the generated C grows with the number of steps
    (the delay lines grow as ``1/h``) and its compile time faster still: the
    larger benchmarks would otherwise get steps whose code takes minutes to
    compile. With it TY (T = 660 min) gets 0.05 min, 13 200 steps, instead of
    0.01 min, 66 000 steps (no 1-2-5 step from 0.05 to 0.2 divides its
    0.71 min delay, so the loop is first order there), and A1 0.05 min
    (9 600 steps). The paper's plants (at most 10 000 steps) are not
    affected: WB 0.05, VL 0.01, WW 0.2, OR 0.01. The compile times and the
    accuracy of the capped step are in the design notes (docs/design.md,
    "Sample step, compilation and stability verdicts").

    Parameters
    ----------
    plant : Plant
        The plant (inputs in loop order or not: the rule only uses the set of
        elements).
    horizon : float, optional
        The horizon ``T`` the step is for; default the plant's study horizon
        ``plant.horizon``. With neither, the step is not capped.
    max_steps : int or None
        The cap on ``T/h``; ``None`` disables it.

    Returns
    -------
    float
        The step.
    """
    delays, scales = significant_times(plant)
    target = min(delays + scales or [20.0]) / 20
    top = math.floor(math.log10(target))
    cands = [m * 10.0 ** e for e in range(top, top - 3, -1) for m in (5, 2, 1)]
    cands = [c for c in cands if c <= target * (1 + 1e-12)]
    step = next((c for c in cands if _divides_all(c, delays)), cands[0])
    step = float(f"{step:.12g}")
    horizon = plant.horizon if horizon is None else horizon
    if max_steps is not None and horizon is not None and horizon > 0:
        step = _capped_step(step, float(horizon), delays, int(max_steps))
    return step


@dataclass(frozen=True)
class Simulation:
    """Closed-loop response to the set-point step.

    Attributes
    ----------
    t : ndarray, shape (N+1,)
        Sample times, plant time unit.
    y, u, e : ndarray, shape (n, N+1)
        Process variables, manipulated variables (held from ``t[k]`` to
        ``t[k+1]``) and errors ``r - y``, one row per loop.
    r : ndarray, shape (n,)
        Set-points.
    itse, isco : ndarray, shape (n,)
        Per-loop ``int t e^2 dt`` and ``int u^2 dt`` over the horizon.
    J : float
        ``w1 * sum(itse) + w2 * sum(isco)``.
    """

    t: np.ndarray
    y: np.ndarray
    u: np.ndarray
    e: np.ndarray
    r: np.ndarray
    itse: np.ndarray
    isco: np.ndarray
    J: float


class Problem:
    """Cost ``J = sum_i int_0^T (w1 t e_i^2 + w2 u_i^2) dt`` of decentralized PID gains.

    Parameters
    ----------
    plant : Plant or str
        A plant, or a catalogue name/alias or TOML path for :func:`load_plant`.
    step : float, optional
        Sample step ``h`` (plant time unit); default :func:`default_step` for the horizon.
    horizon : float, optional
        ``T`` (plant time unit); default the plant's study horizon.
    weights : (float, float)
        ``(w1, w2)``.
    setpoints : sequence of float, optional
        Step sizes per loop at ``t = 0``; default all ones.
    pairing : sequence of int, optional
        ``pairing[i]`` is the input that loop ``i`` (output ``i``) drives;
        default the diagonal.
    derivative_filter : float
        Derivative filter time constant ``Tf`` (plant time unit); 0 is none.
    backend : {"auto", "compiled", "vm"}
        ``"auto"`` compiles with the C compiler (cached on disk) and falls back
        to CasADi's VM with a warning; ``"vm"`` never compiles.
    workers : int, optional
        Threads for :meth:`cost_batch`; default the number of CPUs.

    Raises
    ------
    LimitError
        (a ValueError) No horizon, a step longer than the horizon or too coarse for
        the plant, or a loop whose estimated work (:attr:`work`) is beyond a limit of
        :mod:`toolkit.loop.limits`; checked before anything is built.
    ValueError, PlantError
        Any other malformed argument.

    Warns
    -----
    LimitWarning
        A step near the coarse limit, or a build and compile estimated to take long.

    Notes
    -----
    Gains are ``(Kp1, Ki1, Kd1, Kp2, Ki2, Kd2, ...)`` for the parallel PID
    ``u = Kp e + Ki int e dt + Kd de/dt`` of each loop.
    """

    def __init__(self, plant, step: float | None = None, horizon: float | None = None,
                 weights=(1.0, 1.0), setpoints=None, pairing=None, derivative_filter: float = 0.0,
                 backend: str = "auto", workers: int | None = None):
        self.plant = load_plant(plant)
        try:
            self.pairing = None if pairing is None else tuple(int(p) for p in pairing)
        except (TypeError, ValueError, OverflowError):
            raise ValueError(f"pairing must be a sequence of input indices, got {_short(pairing)}") from None
        paired = self.plant.paired(self.pairing)
        horizon = self.plant.horizon if horizon is None else horizon
        if horizon is None:
            raise LimitError(f"plant {self.plant.name!r} has no study horizon; pass {option('horizon')}")
        horizon = _positive(horizon, "horizon")
        given = step is not None
        step = _positive(step, "step") if given else default_step(self.plant, horizon)
        if step > horizon:
            raise LimitError(f"step {step:g} is longer than the horizon {horizon:g} ({option('step')}, "
                             f"{option('horizon')})")
        if backend not in ("auto", "compiled", "vm"):
            raise ValueError(f"backend must be 'auto', 'compiled' or 'vm', got {backend!r}")
        # Estimated before anything is built: a loop beyond the limits is refused in one line.
        self.work, notices = check_work(paired, step, horizon, compiled=backend != "vm", default_step=not given)
        for text in notices:
            warnings.warn(text, LimitWarning, stacklevel=2)
        Tf = _number(derivative_filter, "derivative_filter")
        self.loop = SampledLoop(paired, step, horizon, Tf)
        self.n = self.loop.n
        w = _floats(weights)
        if w.shape != (2,) or not np.all(np.isfinite(w)) or np.any(w < 0):
            raise ValueError(f"weights must be two non-negative numbers (w1, w2), got {_short(weights)}")
        self.weights = w
        r = np.ones(self.n) if setpoints is None else _floats(setpoints)
        if r.shape != (self.n,) or not np.all(np.isfinite(r)):
            raise ValueError(f"setpoints must be {self.n} finite numbers, got {_short(setpoints)}")
        self.setpoints = r
        self.backend = backend
        if workers is not None and (isinstance(workers, bool) or not isinstance(workers, numbers.Integral)
                                    or workers < 0):
            raise ValueError(f"workers must be a positive int (or None: every CPU), got {workers!r}")
        self.workers = int(workers) if workers else (os.cpu_count() or 1)
        self._lock = threading.Lock()
        self._reset()

    def _reset(self):
        self._fns = {}
        self._maps = {}
        self._traj = None
        self._kern = None
        self._vm_only = False
        self.how = None

    # pickling (process pools): drop the compiled handles, reload from the disk cache
    def __getstate__(self):
        d = self.__dict__.copy()
        for k in ("_fns", "_maps", "_traj", "_kern", "_vm_only", "_lock"):
            d.pop(k, None)
        return d

    def __setstate__(self, d):
        self.__dict__.update(d)
        self._lock = threading.Lock()
        self._reset()

    # ------------------------------------------------------------------ basics
    @property
    def step(self) -> float:
        return self.loop.h

    @property
    def horizon(self) -> float:
        return self.loop.horizon

    @property
    def n_gains(self) -> int:
        return 3 * self.n

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """``(lower, upper)`` per gain: the paper's ``[-6, 6]``."""
        return np.full(self.n_gains, GAIN_BOUNDS[0]), np.full(self.n_gains, GAIN_BOUNDS[1])

    def __repr__(self):
        return (f"Problem({self.plant.key or self.plant.name!r}, step={self.step:g}, "
                f"horizon={self.horizon:g}, weights={tuple(self.weights)}, n={self.n})")

    def check_gains(self, gains) -> np.ndarray:
        """Gains as a float vector of length ``3n``, or a ValueError naming the problem."""
        try:
            g = np.asarray(gains, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"gains must be numbers, got {gains!r}") from None
        if g.ndim != 1 or g.size != self.n_gains:
            raise ValueError(f"expected {self.n_gains} gains (Kp, Ki, Kd for each of {self.n} loops), "
                             f"got {g.size}")
        if not np.all(np.isfinite(g)):
            raise ValueError(f"gains must be finite, got {g.tolist()}")
        return g

    # ------------------------------------------------------------------ functions
    def _function(self, which: str):
        # Cost and gradient compile to separate libraries, each on first use:
        # the EAs need only the cost, and gcc's time grows faster than the code.
        # The gradient is the toolkit's own C of the same SX (CasADi's values, compiled
        # in seconds); CasADi's generated C where that emitter does not apply.
        with self._lock:
            if which == "grad" and which not in self._fns and self.backend != "vm" and not self._vm_only:
                try:
                    k = GradientKernel(self.loop)
                    self._fns[which] = lambda g, r, wJ: k(g, np.array(r).ravel(), np.array(wJ).ravel())
                    self.how = k.how if self.how in (None, k.how) else f"{self.how}+{k.how}"
                except UnsupportedGraph:
                    pass
                except RuntimeError:  # no compiler or a failed compile: warned by build_library
                    self._vm_only = True
                    if self.backend == "compiled":
                        raise RuntimeError("backend='compiled' but no C compiler could be used") from None
            if which not in self._fns:
                loop = self.loop
                f = loop.cost_function("cost") if which == "cost" else loop.gradient_function("cost_grad")
                how = "vm"
                if self.backend != "vm" and not self._vm_only:
                    (f,), how = compile_functions([f])
                    if self.backend == "compiled" and how == "vm":
                        raise RuntimeError("backend='compiled' but no C compiler could be used")
                self._fns[which] = f
                self.how = how if self.how in (None, how) else f"{self.how}+{how}"
            return self._fns[which]

    def _kernel(self) -> CostKernel | None:
        # The cost of every call (one gain vector or a population) runs in the SIMD kernel, the same
        # bits as the CasADi cost; without a compiler, or on backend="vm", CasADi's function instead.
        with self._lock:
            if self._kern is None:
                self._kern = False
                if self.backend != "vm":
                    how = "vm"
                    try:
                        self._kern = CostKernel(self.loop)
                        how = self._kern.how
                    except UnsupportedGraph:
                        how = None
                    except RuntimeError:  # no compiler or a failed compile: warned by build_library
                        self._vm_only = True  # the gradient would fail (and warn) the same way
                        if self.backend == "compiled":
                            raise RuntimeError("backend='compiled' but no C compiler could be used") from None
                    if how is not None:
                        self.how = how if self.how in (None, how) else f"{self.how}+{how}"
            return self._kern or None

    def _args(self):
        return [ca.DM(self.setpoints), ca.DM(self.weights)]

    def cost(self, gains) -> float:
        """J for one gain vector; ``inf`` when the response blows up."""
        g = self.check_gains(gains)
        k = self._kernel()
        J = float(k(g[None], self.setpoints, self.weights)[0] if k else self._function('cost')(g, *self._args())[0])
        return J if math.isfinite(J) else math.inf

    def terms(self, gains) -> tuple[np.ndarray, np.ndarray]:
        """Per-loop ``(itse, isco)``, each of shape ``(n,)``."""
        g = self.check_gains(gains)
        k = self._kernel()
        if k:
            _, itse, isco = k(g[None], self.setpoints, self.weights, terms=True)
        else:
            _, itse, isco = self._function('cost')(g, *self._args())
        return _finite(np.array(itse).ravel()), _finite(np.array(isco).ravel())

    def cost_batch(self, G, workers: int | None = None) -> np.ndarray:
        """J for each row of ``G`` (shape ``(m, 3n)``), evaluated on ``workers`` threads.

        Non-finite values (unstable gains) come back as ``inf``.
        """
        G = np.asarray(G, dtype=float)
        if G.ndim != 2 or G.shape[1] != self.n_gains:
            raise ValueError(f"expected an (m, {self.n_gains}) array of gains, got shape {G.shape}")
        m = G.shape[0]
        if m == 0:
            return np.zeros(0)
        bad = ~np.all(np.isfinite(G), axis=1)
        Gs = np.where(bad[:, None], 0.0, G)
        nt = max(1, min(workers or self.workers, m))
        k = self._kernel()
        if k:
            J = k(Gs, self.setpoints, self.weights, workers=nt)
            return np.where(np.isfinite(J) & ~bad, J, np.inf)
        key = (m, nt)
        f = self._function('cost')
        with self._lock:
            fm = self._maps.get(key)
            if fm is None:
                fm = f.map(m, "thread", nt) if nt > 1 else f.map(m)
                self._maps[key] = fm
        J = np.array(fm(Gs.T, *self._args())[0]).ravel()
        J = np.where(np.isfinite(J) & ~bad, J, np.inf)
        return J

    def __call__(self, G) -> np.ndarray:
        """Vectorized cost for optimizers: ``(m, 3n) -> (m,)``."""
        return self.cost_batch(np.atleast_2d(G))

    def gradient(self, gains) -> tuple[float, np.ndarray]:
        """``(J, dJ/dgains)`` by reverse-mode AD on the same graph.

        Where J is not finite, returns ``(inf, zeros)``.
        """
        g = self.check_gains(gains)
        J, dJ = self._function('grad')(g, *self._args())
        J = float(J)
        dJ = np.array(dJ).ravel()
        if not (math.isfinite(J) and np.all(np.isfinite(dJ))):
            return math.inf, np.zeros_like(dJ)
        return J, dJ

    def simulate(self, gains) -> Simulation:
        """Closed-loop trajectories on the sample grid (CasADi VM; not compiled)."""
        g = self.check_gains(gains)
        with self._lock:
            if self._traj is None:
                self._traj = _trajectory_function(self.loop)
        y, u, itse, isco = self._traj(g, ca.DM(self.setpoints))
        y, u = np.array(y), np.array(u)
        itse, isco = np.array(itse).ravel(), np.array(isco).ravel()
        J = float(self.weights[0] * itse.sum() + self.weights[1] * isco.sum())
        t = np.arange(self.loop.N + 1) * self.step
        return Simulation(t=t, y=y, u=u, e=self.setpoints[:, None] - y, r=self.setpoints.copy(),
                          itse=itse, isco=isco, J=J if math.isfinite(J) else math.inf)


@functools.lru_cache(maxsize=16)
def _trajectory_function(loop: SampledLoop) -> ca.Function:
    """``loop.trajectory_function()``, once per loop and process: problems of one loop that differ
    in their set-points (a study's responses to one set-point at a time) share it."""
    return loop.trajectory_function()


def _number(v, what: str) -> float:
    try:
        return float(v)
    except (TypeError, ValueError, OverflowError):
        raise ValueError(f"{what} must be a finite number, got {_short(v)}") from None


def _positive(v, what: str) -> float:
    v = _number(v, what)
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"{what} must be positive, got {v}")
    return v


def _floats(v) -> np.ndarray:
    """``v`` as a float array, or an array of NaN that the caller's check refuses (with its own message)."""
    try:
        return np.asarray(v, dtype=float)
    except (TypeError, ValueError, OverflowError):
        return np.full(1, np.nan)


def _short(v) -> str:
    try:
        s = repr(v)
    except ValueError:  # an int too long to print
        return f"an {type(v).__name__}"
    return s if len(s) <= 60 else s[:57] + "..."


def _finite(a: np.ndarray) -> np.ndarray:
    return np.where(np.isfinite(a), a, np.inf)
