"""The reproduce study's engineering phase: what a control engineer reads off the paper's gain
sets, our optimum and the classical baselines besides J, computed and stored with the study.

Per plant the controllers are the paper's gain sets (paper plants), the polished optimum
(:func:`toolkit.study.tabulated.tabulated_controllers`), BLT and Ziegler-Nichols
(:func:`toolkit.blt`, :func:`toolkit.ziegler_nichols`) (:func:`engineering_controllers`). One
unit per plant and *case* simulates or evaluates all of them (:mod:`toolkit.analysis.performance`):

``parts``
    :func:`~toolkit.analysis.performance.cost_parts`: J, the steady-state part ``w2 T |G(0)^-1 r|^2``
    no controller changes, J minus it, and ``dJ/dT``.
``setpoint``
    Unit steps on all set-points (the cost's response): trajectories and
    :func:`~toolkit.analysis.performance.step_metrics` per loop.
``r1``, ``r2``, ...
    A unit step on one set-point alone (interaction: the other loops' deviation).
``load1``, ``load2``, ...
    A unit load step at one plant input, set-points at zero.
``feed``
    A measured disturbance (:data:`DISTURBANCES`; Wood-Berry's feed flow).
``frequency``
    :func:`~toolkit.analysis.performance.frequency_response` (``det(I + GC)``, ``sigma_max`` of S and T).
``convergence``
    :func:`toolkit.convergence_rows` of the paper's CA gains at the study's step (paper plants):
    the table ``python -m toolkit convergence`` prints.

Stored in ``<results_dir>/`` :data:`ENGINEERING_FILE` under :func:`engineering_key` (plant
digest, step, horizon, case and the controllers' gains); the trajectories are kept at most
:data:`KEEP_POINTS` samples (the metrics are computed on the full grid). A resumed phase
recomputes nothing; the report only reads the store (:func:`read_engineering`).
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Callable

import numpy as np

from ..plants import paper
from .runner import KeyedStore, Phase, UnitProgress, cached_problem, counting, run_phase
from .store import KeyedFile
from .tabulated import tabulated_controllers
from .tuning_study import load_results, plant_digest

__all__ = ["ENGINEERING_FILE", "ENGINEERING_SCHEMA", "DISTURBANCES", "KEEP_POINTS", "cases",
           "controllers_unit", "engineering_controllers", "engineering_key", "engineering_store", "engineering_unit",
           "run_engineering", "read_engineering"]

#: The store, in the results folder.
ENGINEERING_FILE = "report-engineering.json"
ENGINEERING_SCHEMA = "report-engineering-1"
#: Measured disturbances per plant: ``name -> ((gain, lag, delay) to each output)``. Wood-Berry's
#: feed-flow disturbance, 3.8 e^(-8.1 s)/(14.9 s + 1) on x_D and 4.9 e^(-3.4 s)/(13.2 s + 1) on
#: x_B (Wood and Berry, Chem. Eng. Sci. 28, 1973), minutes.
DISTURBANCES = {"WB": {"feed": ((3.8, 14.9, 8.1), (4.9, 13.2, 3.4))}}
#: Trajectories are stored thinned to at most this many samples (enough to draw).
KEEP_POINTS = 800


def cases(plant: str, n: int) -> list[str]:
    """The cases of a plant, in report order.

    Parameters
    ----------
    plant : str
        Catalogue key (a measured disturbance of :data:`DISTURBANCES`; the paper's gains for
        ``convergence``).
    n : int
        Its number of loops.

    Returns
    -------
    list of str
    """
    return (["parts", "setpoint"] + [f"r{i + 1}" for i in range(n)] + [f"load{j + 1}" for j in range(n)]
            + list(DISTURBANCES.get(plant, {})) + ["frequency"] + (["convergence"] if plant in paper.GAINS else []))


def _baselines_key(plant: str, step: float, horizon: float, optimum) -> str:
    return KeyedFile.key("controllers", plant_digest(plant), float(step), float(horizon), list(map(float, optimum)))


def controllers_unit(spec: dict, threads: int = 1) -> dict:
    """The controllers of one plant (top level: executors pickle it): the paper's gain sets, the
    polished optimum, BLT and ZN.

    Parameters
    ----------
    spec : dict
        ``plant``, ``optimum`` (gains).
    threads : int
        Unused.

    Returns
    -------
    dict
        ``controllers`` (``{label: gains}``), ``stable`` (``{label: Nyquist verdict}``) and ``seconds``.
    """
    from ..analysis.classical import blt, ziegler_nichols
    from ..stability import nyquist_stable
    from ..plants.registry import load_plant
    t0 = time.perf_counter()
    p = spec["plant"]
    ctrl = {f"Paper {paper.ALGORITHM_NAMES[a]}": paper.gains(p, a).tolist()
            for a in (paper.ALGORITHMS if p in paper.GAINS else ())}
    ctrl["Optimum"] = list(map(float, spec["optimum"]))
    pl = load_plant(p)
    ctrl["BLT"] = np.asarray(blt(pl)["gains"], dtype=float).tolist()
    ctrl["ZN"] = np.asarray(ziegler_nichols(pl)["gains"], dtype=float).tolist()
    stable = {k: bool(nyquist_stable(pl, g)["stable"]) for k, g in ctrl.items()}
    return {"controllers": ctrl, "stable": stable, "seconds": time.perf_counter() - t0}


def engineering_controllers(records: list[dict], store: KeyedStore | None = None) -> dict:
    """Per plant the optimum's identity and, when ``store`` holds them, the phase's controllers.

    Parameters
    ----------
    records : list of dict
        :func:`toolkit.load_results` of the study.
    store : KeyedStore, optional
        :func:`engineering_store`; without it (or before the phase ran) ``controllers`` is None.

    Returns
    -------
    dict
        ``{plant: {"step", "horizon", "optimum", "key", "controllers"}}``; ``controllers`` is
        ``{label: gains}`` with labels ``Paper GA``, ``Paper ES``, ``Paper CA`` (paper plants),
        ``Optimum``, ``BLT``, ``ZN``.
    """
    out = {}
    for p, c in tabulated_controllers(records, paper_sets=False).items():
        k = _baselines_key(p, c["step"], c["horizon"], c["gains"][-1])
        rec = store.read(k) if store is not None else None
        out[p] = {"step": c["step"], "horizon": c["horizon"], "optimum": list(c["gains"][-1]), "key": k,
                  "controllers": rec["controllers"] if rec else None, "stable": rec["stable"] if rec else None}
    return out


def engineering_key(plant: str, step: float, horizon: float, case: str, controllers: dict) -> str:
    """The store key of one (plant, case) unit.

    Parameters
    ----------
    plant : str
        Catalogue key.
    step, horizon : float
    case : str
        One of :func:`cases`.
    controllers : dict
        ``{label: gains}``.

    Returns
    -------
    str
    """
    return KeyedFile.key("engineering", plant_digest(plant), float(step), float(horizon), case,
                         [[k, list(map(float, g))] for k, g in controllers.items()])


def engineering_store(results_dir) -> KeyedStore:
    """The phase's store, ``<results_dir>/ENGINEERING_FILE``."""
    return KeyedStore(Path(results_dir) / ENGINEERING_FILE, ENGINEERING_SCHEMA, nonfinite="string")


def _thin(sim) -> dict:
    k = max(1, math.ceil(sim.t.size / KEEP_POINTS))
    return {"t": sim.t[::k].tolist(), "y": np.asarray(sim.y)[:, ::k].tolist(), "u": np.asarray(sim.u)[:, ::k].tolist()}


def engineering_unit(spec: dict, threads: int = 1) -> dict:
    """One (plant, case) unit for all its controllers (top level: executors pickle it).

    Parameters
    ----------
    spec : dict
        ``plant``, ``step``, ``case``, ``controllers`` (``{label: gains}``).
    threads : int
        Unused: simulations run on the CasADi VM.

    Returns
    -------
    dict
        ``case``, ``results`` (``{label: ...}``: the case's figures; ``metrics`` per loop and
        thinned ``t``, ``y``, ``u`` for a response) and ``seconds``.
    """
    from ..analysis.performance import (cost_parts, frequency_response, input_disturbance, load_problem,
                                        load_response, step_metrics)
    from ..loop.problem import Problem
    from ..plants.model import Element
    from ..plants.registry import load_plant
    t0 = time.perf_counter()
    p, case, step = spec["plant"], spec["case"], float(spec["step"])
    plant = load_plant(p)
    n = plant.shape[0]
    res = {}
    if case == "convergence":  # the table of `python -m toolkit convergence`: the paper's CA gains
        from ..analysis.step_accuracy import convergence_rows
        res["Paper CA"] = convergence_rows(p, spec["controllers"]["Paper CA"], step)
        return {"case": case, "results": res, "seconds": time.perf_counter() - t0}
    if case == "frequency":
        for k, g in spec["controllers"].items():
            res[k] = frequency_response(plant, g)
        return {"case": case, "results": res, "seconds": time.perf_counter() - t0}
    if case in ("parts", "setpoint"):
        prob = cached_problem(p, step=step)
    elif case.startswith("r"):
        r = np.zeros(n)
        r[int(case[1:]) - 1] = 1.0
        prob = Problem(plant, step=step, setpoints=r, backend="vm")
    else:
        path = (input_disturbance(plant, int(case[4:]) - 1) if case.startswith("load")
                else [Element.from_lags(kd, [lag], delay=d) for kd, lag, d in DISTURBANCES[p][case]])
        prob = load_problem(plant, path, step=step)
    for k, g in spec["controllers"].items():
        if prob.n > n:
            sim = load_response(prob, g)
        else:
            sim = prob.simulate(np.asarray(g, dtype=float))
        if case == "parts":
            res[k] = cost_parts(prob, g, sim)
            continue
        res[k] = dict(_thin(sim), metrics=step_metrics(sim.t, sim.y, sim.u, sim.r), J=float(sim.J))
    return {"case": case, "results": res, "seconds": time.perf_counter() - t0}


def run_engineering(results_dir, *, fresh: bool = False,
                    progress: Callable[[UnitProgress], None] | None = None, runner=None) -> dict:
    """Run (or resume) the phase for the study in ``results_dir``.

    Parameters
    ----------
    results_dir : path
        The study's results (:func:`toolkit.load_results`); the figures go to ``ENGINEERING_FILE`` there.
    fresh : bool
        Recompute what is stored.
    progress : callable, optional
        ``progress(p)`` with a :class:`toolkit.study.runner.UnitProgress` per unit; its key is
        ``(store key, plant)`` and its spec has ``kind`` (the case).
    runner : toolkit.study.runner.Runner, optional
        Where the units run (default: serial, in this process); a study hands the same
        runner to each of its phases.

    Returns
    -------
    dict
        ``computed`` (units computed now), ``units``, ``seconds``.
    """
    from ..plants.registry import load_plant
    t0 = time.perf_counter()
    store = engineering_store(results_dir)
    records = load_results(results_dir)
    computed, report = counting(progress)
    specs = {(c["key"], p): {"kind": "controllers", "plant": p, "optimum": c["optimum"]}
             for p, c in engineering_controllers(records).items()}
    run_phase(Phase("engineering controllers", store, controllers_unit), specs, fresh=fresh, progress=report,
              runner=runner)
    n_ctrl, specs = len(specs), {}
    for p, c in engineering_controllers(records, engineering_store(results_dir)).items():
        for case in cases(p, load_plant(p).shape[0]):
            k = engineering_key(p, c["step"], c["horizon"], case, c["controllers"])
            specs[(k, p)] = {"kind": case, "plant": p, "step": float(c["step"]), "case": case,
                             "controllers": c["controllers"]}
    run_phase(Phase("engineering figures", store, engineering_unit), specs, fresh=fresh, progress=report,
              runner=runner)
    return {"computed": computed[0], "units": len(specs) + n_ctrl, "seconds": time.perf_counter() - t0}


def read_engineering(results_dir, records: list[dict]) -> dict:
    """The stored figures of the phase: ``{plant: {"controllers": {label: gains}, "stable": {label: bool},
    case: {label: ...}}}``.

    Parameters
    ----------
    results_dir : path
    records : list of dict
        :func:`toolkit.load_results` of the study (which controllers).

    Returns
    -------
    dict

    Raises
    ------
    FileNotFoundError
        When a unit is not stored (the phase has not run).
    """
    from ..plants.registry import load_plant
    store = engineering_store(results_dir)
    out = {}
    for p, c in engineering_controllers(records, store).items():
        if c["controllers"] is None:
            raise FileNotFoundError(f"{p}: no controllers in {store.file.path}; run the study again to compute them")
        out[p] = {"controllers": c["controllers"], "stable": c["stable"]}
        for case in cases(p, load_plant(p).shape[0]):
            rec = store.read(engineering_key(p, c["step"], c["horizon"], case, c["controllers"]))
            if rec is None:
                raise FileNotFoundError(f"{p}: no {case} figures in {store.file.path}; "
                                        "run the study again to compute them")
            out[p][case] = rec["results"]
    return out
