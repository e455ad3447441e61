"""`RobustProblem`: the tuning cost over a set of plant models, ``max_k J_k`` or ``mean_k J_k``.

Every model of the :class:`~toolkit.plants.model_set.ModelSet` is simulated
with the same step, horizon, weights, set-points, pairing and derivative
filter as the nominal plant; the cost of a gain vector is the worst
(``aggregate="max"``) or the mean (``"mean"``) of the models' costs, and the
gains count as stabilizing only if they stabilize every model
(:func:`toolkit.stability.stable_on_all` over :attr:`RobustProblem.stability_loops`, which :func:`toolkit.is_stable` and the
optimizers' stability guard call).

The models are evaluated by one compiled library for the whole set
(:class:`~toolkit.loop.parametric.ParametricCost`: every model's numbers are
an input, so the set costs one compile, shared by every set of the same
structure). A set that is not one structure (an explicit list with elements
of other orders, a delay that falls under two steps in one model) is
evaluated model by model, each model its own :class:`~toolkit.Problem`;
:attr:`RobustProblem.evaluator` says which, and why.

A :class:`RobustProblem` has the face of a :class:`~toolkit.Problem` (``cost``,
``cost_batch``, ``gradient``, ``bounds``, ``n_gains``, ``check_gains``, ``plant``
and ``loop`` of the nominal model), so every optimizer, :func:`toolkit.tune` and
the studies take it as they take a Problem; the per-model numbers are
:meth:`~RobustProblem.costs` and :meth:`~RobustProblem.model_gradients`.
"""

from __future__ import annotations

import math
import threading

import casadi as ca
import numpy as np

from ..plants.model_set import ModelSet
from .graph import SampledLoop
from .parametric import ParametricCost, ParametricLoop
from .problem import Problem

__all__ = ["RobustProblem", "AGGREGATES"]

#: How the models' costs combine: the worst case or the mean.
AGGREGATES = ("max", "mean")


class RobustProblem:
    """Cost of decentralized PID gains over a set of plant models.

    Parameters
    ----------
    models : ModelSet
        The models (its ``nominal`` is model 0; its ``pairing`` is the loops').
    step : float, optional
        Sample step ``h`` for every model; default :func:`toolkit.default_step` of the nominal plant.
    horizon : float, optional
        ``T``; default the nominal plant's study horizon.
    weights : (float, float)
        ``(w1, w2)``, the same for every model.
    setpoints : sequence of float, optional
        Step sizes per loop; default all ones.
    aggregate : {"max", "mean"}
        ``J_set = max_k J_k`` (worst case) or ``mean_k J_k``.
    derivative_filter : float
        Derivative filter time constant ``Tf`` (plant time unit); 0 is none.
    backend : {"auto", "compiled", "vm"}
        As :class:`toolkit.Problem`'s.
    workers : int, optional
        Threads for :meth:`cost_batch`; default the number of CPUs.
    guard_models : ModelSet, optional
        Models whose stability :func:`toolkit.stability.stable_on_all` also requires, outside the cost (around the same
        nominal plant and pairing; its nominal is not checked twice). Stability is usually lost first at
        the box's corners, while the cost is better taken over its interior, which a validation
        sample draws: ``ModelSet.box(..., sample="corners", n=16)`` here beside a Latin-hypercube
        ``models``.

    Attributes
    ----------
    models : ModelSet
    nominal : Problem
        The nominal model's problem (``plant``, ``loop``, ``simulate`` delegate to it).
    K : int
        Number of models.
    loops : tuple of SampledLoop
        Each model's sampled loop (the stability verdicts use them).
    guard_models : ModelSet or None
    guard_loops : tuple of SampledLoop
        The sampled loops of ``guard_models`` but its nominal (empty without one).
    stability_loops : tuple of SampledLoop
        ``loops + guard_loops``: every loop the stability guard asks (:meth:`holds_on_all`).
    evaluator : str
        ``"parametric"`` (one library for the set) or ``"per-model: <why>"``.

    Raises
    ------
    ValueError
        A bad aggregate, guard models around another nominal plant or pairing, or any argument
        :class:`toolkit.Problem` refuses.
    """

    def __init__(self, models: ModelSet, step: float | None = None, horizon: float | None = None,
                 weights=(1.0, 1.0), setpoints=None, aggregate: str = "max", derivative_filter: float = 0.0,
                 backend: str = "auto", workers: int | None = None, guard_models: ModelSet | None = None):
        if not isinstance(models, ModelSet):
            raise ValueError(f"models must be a ModelSet, got {type(models).__name__}")
        if guard_models is not None:
            if not isinstance(guard_models, ModelSet):
                raise ValueError(f"guard_models must be a ModelSet or None, got {type(guard_models).__name__}")
            if guard_models.nominal != models.nominal or guard_models.pairing != models.pairing:
                raise ValueError("guard_models must be around the same nominal plant and pairing as models")
        if aggregate not in AGGREGATES:
            raise ValueError(f"aggregate must be one of {', '.join(AGGREGATES)}, got {aggregate!r}")
        self.models = models
        self.aggregate = aggregate
        self.nominal = Problem(models.nominal, step=step, horizon=horizon, weights=weights, setpoints=setpoints,
                               pairing=models.pairing, derivative_filter=derivative_filter, backend=backend,
                               workers=workers)
        nom = self.nominal

        def loops_of(plants):
            return tuple(SampledLoop(p.paired(models.pairing), nom.step, nom.horizon, nom.loop.derivative_filter)
                         for p in plants)

        self.loops = (nom.loop,) + loops_of(models.plants[1:])
        self.guard_models = guard_models
        self.guard_loops = () if guard_models is None else loops_of(guard_models.plants[1:])
        # what holds_on_all visits (the guard's hot path): the set's models, then the guard's
        self.stability_loops = self.loops + self.guard_loops
        try:
            self._set_loop = ParametricLoop(self.loops)
            self.evaluator = "parametric"
        except ValueError as exc:  # not one structure: every model its own Problem
            self._set_loop = None
            self.evaluator = f"per-model: {exc}"
        self._lock = threading.Lock()
        self._reset()

    def _reset(self):
        self._problems = None
        self._set_cost = None
        self._order = list(range(len(self.stability_loops)))

    def __getstate__(self):
        d = self.__dict__.copy()
        for k in ("_problems", "_set_cost", "_lock"):
            d.pop(k, None)
        return d

    def __setstate__(self, d):
        self.__dict__.update(d)
        self._lock = threading.Lock()
        self._problems = None
        self._set_cost = None

    # ------------------------------------------------------------------ the Problem face
    @property
    def K(self) -> int:
        return len(self.models)

    @property
    def plant(self):
        return self.nominal.plant

    @property
    def loop(self) -> SampledLoop:
        return self.nominal.loop

    @property
    def pairing(self):
        return self.nominal.pairing

    @property
    def n(self) -> int:
        return self.nominal.n

    @property
    def n_gains(self) -> int:
        return self.nominal.n_gains

    @property
    def bounds(self):
        return self.nominal.bounds

    @property
    def step(self) -> float:
        return self.nominal.step

    @property
    def horizon(self) -> float:
        return self.nominal.horizon

    @property
    def weights(self) -> np.ndarray:
        return self.nominal.weights

    @property
    def setpoints(self) -> np.ndarray:
        return self.nominal.setpoints

    @property
    def workers(self) -> int:
        return self.nominal.workers

    @property
    def how(self):
        """How the models' costs run (``"compiled"``, ``"cached"``, ``"vm"``), None before first use."""
        if self._set_loop is not None:
            return None if self._set_cost is None else self._set_cost.how
        return self.nominal.how

    def __repr__(self):
        guard = "" if self.guard_models is None else f", guard_models={self.guard_models!r}"
        return (f"RobustProblem({self.models!r}, aggregate={self.aggregate!r}, step={self.step:g}, "
                f"horizon={self.horizon:g}{guard})")

    def check_gains(self, gains) -> np.ndarray:
        """Gains as a float vector of length ``3n``, or a ValueError naming the problem."""
        return self.nominal.check_gains(gains)

    # ------------------------------------------------------------------ per-model evaluation
    def _parametric(self) -> ParametricCost | None:
        """The set's one-library evaluator, or None for a set evaluated model by model."""
        if self._set_loop is None:
            return None
        with self._lock:
            if self._set_cost is None:
                nom = self.nominal
                self._set_cost = ParametricCost(self._set_loop, weights=nom.weights, setpoints=nom.setpoints,
                                                backend=nom.backend, workers=nom.workers)
            return self._set_cost

    def _model_problems(self) -> list[Problem]:
        # One Problem per model (each its own compiled library, cached on disk by graph).
        with self._lock:
            if self._problems is None:
                nom = self.nominal
                self._problems = [nom] + [
                    Problem(loop.plant, step=nom.step, horizon=nom.horizon, weights=nom.weights,
                            setpoints=nom.setpoints, derivative_filter=nom.loop.derivative_filter,
                            backend=nom.backend, workers=nom.workers)
                    for loop in self.loops[1:]]
            return self._problems

    def costs(self, G, workers: int | None = None) -> np.ndarray:
        """Every model's J for each row of ``G``.

        Parameters
        ----------
        G : array_like, shape (m, 3n)
            Gain vectors.
        workers : int, optional
            Threads (default the problem's).

        Returns
        -------
        ndarray, shape (m, K)
            ``J_k`` of row ``i`` in column ``k`` (model 0 the nominal); ``inf`` where a response blows up.
        """
        G = np.asarray(G, dtype=float)
        if G.ndim != 2 or G.shape[1] != self.n_gains:
            raise ValueError(f"expected an (m, {self.n_gains}) array of gains, got shape {G.shape}")
        pc = self._parametric()
        if pc is not None:
            return pc.costs(G, workers=workers)
        return np.column_stack([p.cost_batch(G, workers=workers) for p in self._model_problems()]) \
            if G.shape[0] else np.zeros((0, self.K))

    def _combine(self, J: np.ndarray) -> np.ndarray:
        if self.aggregate == "max":
            return J.max(axis=1)
        with np.errstate(invalid="ignore", over="ignore"):
            out = J.mean(axis=1)
        return np.where(np.isfinite(out), out, np.inf)

    def cost_batch(self, G, workers: int | None = None) -> np.ndarray:
        """``J_set`` for each row of ``G`` (shape ``(m, 3n)``); ``inf`` where some model blows up."""
        return self._combine(self.costs(G, workers))

    def __call__(self, G) -> np.ndarray:
        """Vectorized cost for optimizers: ``(m, 3n) -> (m,)``."""
        return self.cost_batch(np.atleast_2d(G))

    def model_costs(self, gains) -> np.ndarray:
        """``J_k`` of every model at one gain vector, shape ``(K,)``."""
        return self.costs(self.check_gains(gains)[None, :])[0]

    def cost(self, gains) -> float:
        """``J_set`` for one gain vector; ``inf`` when some model's response blows up."""
        return float(self._combine(self.model_costs(gains)[None, :])[0])

    def worst_model(self, gains) -> int:
        """Index of the model with the largest J at ``gains``."""
        return int(np.argmax(self.model_costs(gains)))

    def model_gradients(self, gains) -> tuple[np.ndarray, np.ndarray]:
        """``(J_k, dJ_k/dgains)`` of every model: shapes ``(K,)`` and ``(K, 3n)`` (exact AD).

        A model whose J is not finite gets ``inf`` and a zero row.
        """
        g = self.check_gains(gains)
        pc = self._parametric()
        if pc is not None:
            return pc.costs_and_gradients(g)
        out = [p.gradient(g) for p in self._model_problems()]
        return np.array([J for J, _ in out]), np.vstack([dJ for _, dJ in out])

    def gradient(self, gains) -> tuple[float, np.ndarray]:
        """``(J_set, dJ_set/dgains)``: the mean's gradient, or for ``"max"`` the worst model's (a subgradient)."""
        J, dJ = self.model_gradients(gains)
        if not np.all(np.isfinite(J)):
            return math.inf, np.zeros(self.n_gains)
        if self.aggregate == "max":
            k = int(np.argmax(J))
            return float(J[k]), dJ[k]
        return float(J.mean()), dJ.mean(axis=0)

    def model_cost_function(self, block: ca.Function | None = None) -> ca.Function:
        """CasADi function ``gains (3n) -> J (K)`` of every model, differentiable (for the Ipopt polish).

        Built from the set's parametric MX graph mapped over the models' parameters (or, for a set
        evaluated model by model, from each model's MX cost graph), on CasADi's VM. ``block``, for the
        parametric graph: a function of the set's block's signature and values in its place (the
        polish's compiled External, :meth:`set_block`).
        """
        g = ca.MX.sym("gains", self.n_gains)
        r, w = ca.DM(self.setpoints), ca.DM(self.weights)
        if self._set_loop is not None:
            F = self._set_loop.cost_function("set_cost", block=block).map(self.K)
            J = F(ca.repmat(g, 1, self.K), ca.DM(self._set_loop.params.T), r, w)[0]
            return ca.Function("model_costs", [g], [J.T], ["gains"], ["J"])
        Js = [loop.cost_function(f"model{k}_cost")(g, r, w)[0] for k, loop in enumerate(self.loops)]
        return ca.Function("model_costs", [g], [ca.vertcat(*Js)], ["gains"], ["J"])

    def set_block(self) -> ca.Function | None:
        """The SX block of the set's parametric loop (one function for every model, their parameters an
        input), or None for a set evaluated model by model."""
        return None if self._set_loop is None else self._set_loop.block_function()

    def simulate(self, gains, model: int = 0):
        """Closed-loop trajectories of model ``model`` (default the nominal), as :meth:`toolkit.Problem.simulate`."""
        if isinstance(model, bool) or not isinstance(model, (int, np.integer)) or not 0 <= model < self.K:
            raise ValueError(f"model must be an index in 0..{self.K - 1}, got {model!r}")
        return self._model_problems()[model].simulate(gains)

    # ------------------------------------------------------------------ stability on every model
    def holds_on_all(self, accepts) -> bool:
        """Whether ``accepts(loop)`` holds on every model's and every guard model's sampled loop
        (:attr:`stability_loops`); :func:`toolkit.stability.stable_on_all` asks :func:`toolkit.is_stable`.

        Parameters
        ----------
        accepts : callable
            ``accepts(loop) -> bool`` for a :class:`~toolkit.loop.graph.SampledLoop`.

        Returns
        -------
        bool

        Notes
        -----
        Models are visited last-failure first (a model that rejected an earlier
        point is asked first next time), so a rejection usually costs one
        call; the order depends only on the sequence of calls, so a seeded
        run stays reproducible.
        """
        for pos, k in enumerate(self._order):
            if not accepts(self.stability_loops[k]):
                if pos:
                    self._order.insert(0, self._order.pop(pos))
                return False
        return True
