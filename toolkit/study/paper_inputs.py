"""The reproduce study's report-inputs phase: what the paper section shows beyond the runs and
the robustness figures, computed and stored with the study.

* Fidelity: J of the paper's gain sets (Tables I-II) by our cost, per paper plant in the
  study, at the study's step (:func:`fidelity_unit`).
* RGA: each plant's relative gain array, ``Plant.rga()`` (:func:`rga_unit`).

Both are stored in ``<results_dir>/`` :data:`INPUTS_FILE` (keyed by plant digest, step,
horizon and the gains, :func:`inputs_key`). Then the step responses that the response
figures draw, each algorithm's best run (EA gains) and the polished optimum
(:func:`drawn_controllers`), go to the response store (:mod:`toolkit.study.responses`).
A resumed phase recomputes nothing; the report only reads the stores.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Callable

import numpy as np

from ..plants import paper
from .responses import run_responses
from .runner import KeyedStore, Phase, UnitProgress, cached_problem, counting, run_phase
from .store import KeyedFile
from .tabulated import tabulated_controllers
from .tuning_study import load_results, plant_digest

__all__ = ["INPUTS_FILE", "INPUTS_SCHEMA", "inputs_key", "inputs_store", "fidelity_unit", "rga_unit", "inputs_unit",
           "drawn_controllers", "run_paper_inputs", "read_paper_inputs"]

#: The store of the fidelity and RGA figures, in the results folder.
INPUTS_FILE = "report-inputs.json"
INPUTS_SCHEMA = "report-inputs-1"


def inputs_key(kind: str, plant: str, step: float = 0.0, horizon: float = 0.0, gains=()) -> str:
    """The store key of one input (its kind, the plant's digest, step, horizon and gains).

    Parameters
    ----------
    kind : {"fidelity", "rga"}
    plant : str
        Catalogue key.
    step, horizon : float
        The study's step and horizon (0 for the RGA, which depends on the plant only).
    gains : sequence of sequences of float
        The gain sets evaluated (fidelity).

    Returns
    -------
    str
    """
    return KeyedFile.key(kind, plant_digest(plant), float(step), float(horizon), [list(g) for g in gains])


def inputs_store(results_dir) -> KeyedStore:
    """The phase's store, ``<results_dir>/INPUTS_FILE``."""
    return KeyedStore(Path(results_dir) / INPUTS_FILE, INPUTS_SCHEMA, nonfinite="string")


def fidelity_unit(spec: dict, threads: int = 1) -> dict:
    """J of the paper's gain sets of one plant by our cost (top level: executors pickle it).

    Parameters
    ----------
    spec : dict
        ``plant``, ``step``, ``algorithms`` and their ``gains``.
    threads : int
        Unused: the cost runs on the problem's default threads.

    Returns
    -------
    dict
        ``J`` (``{algorithm: J}``) and ``seconds``.
    """
    t0 = time.perf_counter()
    prob = cached_problem(spec["plant"], step=spec["step"])
    J = {a: float(prob.cost(np.asarray(g, dtype=float))) for a, g in zip(spec["algorithms"], spec["gains"])}
    return {"J": J, "seconds": time.perf_counter() - t0}


def rga_unit(spec: dict, threads: int = 1) -> dict:
    """The relative gain array of one plant (top level: executors pickle it).

    Parameters
    ----------
    spec : dict
        ``plant``.
    threads : int
        Unused.

    Returns
    -------
    dict
        ``rga`` (nested lists) and ``seconds``.
    """
    from ..plants.registry import load_plant
    t0 = time.perf_counter()
    return {"rga": np.asarray(load_plant(spec["plant"]).rga(), dtype=float).tolist(),
            "seconds": time.perf_counter() - t0}


def inputs_unit(spec: dict, threads: int = 1) -> dict:
    """One unit of the phase, by its ``kind``: :func:`rga_unit` or :func:`fidelity_unit`
    (top level: executors pickle it)."""
    return (rga_unit if spec["kind"] == "rga" else fidelity_unit)(spec, threads)


def _paper_sets(plant: str) -> tuple[list[str], list[list[float]]]:
    algs = list(paper.ALGORITHMS)
    return algs, [paper.gains(plant, a).tolist() for a in algs]


def drawn_controllers(records: list[dict]) -> list[tuple]:
    """The controllers of the paper section's response figures.

    Parameters
    ----------
    records : list of dict
        :func:`toolkit.load_results` of the study.

    Returns
    -------
    list of tuple
        ``(label, plant, step, horizon, gains)``: per plant, each algorithm's best run (EA
        gains) and the polished optimum (:func:`toolkit.study.tabulated.tabulated_controllers`
        without the paper's gain sets).
    """
    return [(p, p, c["step"], c["horizon"], g)
            for p, c in tabulated_controllers(records, paper_sets=False).items() for g in c["gains"]]


def run_paper_inputs(results_dir, *, fresh: bool = False,
                     progress: Callable[[UnitProgress], None] | None = None, runner=None) -> dict:
    """Run (or resume) the phase for the study in ``results_dir``.

    Parameters
    ----------
    results_dir : path
        The study's results (:func:`toolkit.load_results`); the figures go to ``INPUTS_FILE``
        and the responses to :data:`toolkit.study.responses.RESPONSES_FILE` there.
    fresh : bool
        Recompute what is stored.
    progress : callable, optional
        ``progress(p)`` with a :class:`toolkit.study.runner.UnitProgress` per unit; its key is
        ``(store key, plant)`` and its spec has ``kind``.
    runner : toolkit.study.runner.Runner, optional
        Where the units run (default: serial, in this process); a study hands the same
        runner to each of its phases.

    Returns
    -------
    dict
        ``computed`` (units computed now), ``units`` (distinct ones), ``seconds``.
    """
    t0 = time.perf_counter()
    records = load_results(results_dir)
    specs = {}
    for p, c in tabulated_controllers(records).items():
        specs[(inputs_key("rga", p), p)] = {"kind": "rga", "plant": p}
        if p in paper.GAINS:
            algs, gains = _paper_sets(p)
            k = inputs_key("fidelity", p, c["step"], c["horizon"], gains)
            specs[(k, p)] = {"kind": "fidelity", "plant": p, "step": float(c["step"]), "algorithms": algs,
                             "gains": gains}
    computed, report = counting(progress)
    run_phase(Phase("report inputs", inputs_store(results_dir), inputs_unit), specs, fresh=fresh, progress=report,
              runner=runner)
    resp = run_responses(results_dir, drawn_controllers(records), fresh=fresh, progress=progress, runner=runner)
    return {"computed": computed[0] + resp["computed"], "units": len(specs) + resp["controllers"],
            "seconds": time.perf_counter() - t0}


def read_paper_inputs(results_dir, plants, steps: dict, horizons: dict) -> tuple[dict, dict]:
    """The stored fidelity figures (paper plants among ``plants``) and RGAs.

    Parameters
    ----------
    results_dir : path
    plants : sequence of str
    steps, horizons : dict
        The study's step and horizon per plant.

    Returns
    -------
    (dict, dict)
        ``{plant: {algorithm: J}}`` and ``{plant: RGA as nested lists}``.

    Raises
    ------
    FileNotFoundError
        When a plant's figures are not stored.
    """
    store = inputs_store(results_dir)

    def get(what, key, p):
        rec = store.read(key)
        if rec is None:
            raise FileNotFoundError(f"{p}: no {what} in {store.file.path}; run the study again to compute it")
        return rec

    fid = {p: {a: float(get("fidelity figures (the paper's gains by our cost)",
                            inputs_key("fidelity", p, steps[p], horizons[p], _paper_sets(p)[1]), p)["J"][a])
               for a in paper.ALGORITHMS} for p in plants if p in paper.GAINS}
    rga = {p: get("RGA", inputs_key("rga", p), p)["rga"] for p in plants}
    return fid, rga
