"""The reproduce study's robustness phase: stability and robustness figures of every
tabulated controller, stored with the study.

The controllers are those the report tabulates (Tables I-II): per plant, each
algorithm's best run (its EA gains), the polished optimum and the paper's gain sets
(:func:`tabulated_controllers`; "best" over the runs whose controller is not known to be
unstable, :func:`toolkit.study.tuning_study.best_index`). Each gets one
:func:`toolkit.analyze` (:data:`ROB_CORNERS` sampled +-:data:`ROB_REL` corners, or
:data:`ROB_CORNERS_QUICK` for a quick study, seed :data:`ROB_SEED`), stored in
``<results_dir>/`` :data:`ROB_FILE` under :func:`robustness_key` (plant digest, step,
horizon, gains and those settings; non-finite floats as strings), so a resumed phase
recomputes nothing and the report only reads the file.
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Callable

import numpy as np

from ..plants import paper
from .runner import KeyedStore, Phase, UnitProgress, cached_problem, counting, run_phase
from .store import KeyedFile, as_float
from .tuning_study import ALGORITHMS, best_index, load_results, plant_digest, plant_order

__all__ = ["ROB_REL", "ROB_CORNERS", "ROB_CORNERS_QUICK", "ROB_SEED", "ROB_FILE", "ROB_SCHEMA",
           "tabulated_controllers", "robustness_key", "robustness_store", "run_robustness", "robustness_unit",
           "has_stable_worst"]

#: Every plant gain and delay off by this relative amount in the worst-case J.
ROB_REL = 0.2
#: Corners of the worst case sampled (full study, quick study), and their seed.
ROB_CORNERS = 32
ROB_CORNERS_QUICK = 8
ROB_SEED = 0
#: The store of the robustness figures, in the results folder.
ROB_FILE = "report-robustness.json"
ROB_SCHEMA = "report-robustness-1"
def tabulated_controllers(records: list[dict], *, stable_best: bool = True, paper_sets: bool = True) -> dict:
    """The controllers of Tables I-II, per plant, from the study's records.

    Parameters
    ----------
    records : list of dict
        :func:`toolkit.load_results` of the study (its order breaks ties).
    stable_best : bool
        "Best" over the runs not known to be unstable (:func:`toolkit.study.tuning_study.best_index`).
    paper_sets : bool
        Include the paper's gain sets (paper plants).

    Returns
    -------
    dict
        ``plant -> {"step", "horizon", "gains": [gains, ...]}``: each algorithm's best
        run (EA gains), the best polished run of the plant, the paper's gain sets.
    """
    out = {}
    for p in plant_order(records):
        recs_p = [r for r in records if r["plant"] == p]
        gains = []
        for a in [a for a in ALGORITHMS if any(r["algorithm"] == a for r in recs_p)]:
            rs = sorted((r for r in recs_p if r["algorithm"] == a), key=lambda r: r["run"])
            J = [as_float(r["J"], math.inf) for r in rs]
            gains.append(list(rs[best_index(rs, J, "stable_ea", stable_best)]["gains"]))
        ipol = best_index(recs_p, [as_float(r["J_polished"], math.inf) for r in recs_p], "stable", stable_best)
        gains.append(list(recs_p[ipol]["polished_gains"]))
        gains += [paper.gains(p, a).tolist() for a in (paper.ALGORITHMS if paper_sets and p in paper.GAINS else ())]
        out[p] = {"step": recs_p[0]["step"], "horizon": recs_p[0]["horizon"], "gains": gains}
    return out


def robustness_key(plant: str, step: float, horizon: float, gains, corners: int, seed: int = ROB_SEED) -> str:
    """The store key of one controller's figures.

    Parameters
    ----------
    plant : str
        Catalogue key.
    step, horizon : float
        The study's sample step and horizon of the plant.
    gains : sequence of float
    corners, seed : int
        Worst-case corners sampled and their seed.

    Returns
    -------
    str
    """
    return KeyedFile.key("analyze", plant_digest(plant), float(step), float(horizon), list(gains), "sample",
                         int(corners), int(seed), ROB_REL)


def robustness_store(results_dir) -> KeyedStore:
    """The phase's store, ``<results_dir>/ROB_FILE``.

    Parameters
    ----------
    results_dir : path

    Returns
    -------
    KeyedStore
    """
    return KeyedStore(Path(results_dir) / ROB_FILE, ROB_SCHEMA, nonfinite="string")


def has_stable_worst(record: dict) -> bool:
    """Whether a stored record carries the stable-only worst J (``J_worst_stable_20pct``);
    a record stored before it existed is recomputed (same corners, same numbers otherwise).

    Parameters
    ----------
    record : dict

    Returns
    -------
    bool
    """
    return "J_worst_stable_20pct" in record


def robustness_unit(spec: dict, threads: int = 1) -> dict:
    """:func:`toolkit.analyze` of one controller, with its ``seconds`` (top level: executors pickle it).

    Parameters
    ----------
    spec : dict
        ``plant, step, gains, n`` (corners), ``seed``.
    threads : int
        Unused: the analysis runs on the problem's default threads.

    Returns
    -------
    dict
        :class:`toolkit.Analysis` as a dict, plus ``seconds``.
    """
    from ..analysis.controller import analyze
    t0 = time.perf_counter()
    r = analyze(cached_problem(spec["plant"], step=spec["step"]), np.asarray(spec["gains"], dtype=float),
                worst_case="sample", n=spec["n"], seed=spec["seed"])
    return dict(r, seconds=time.perf_counter() - t0)


def run_robustness(results_dir, *, corners: int, seed: int = ROB_SEED, fresh: bool = False,
                   progress: Callable[[UnitProgress], None] | None = None, runner=None) -> dict:
    """Run (or resume) the phase for the study in ``results_dir``.

    Parameters
    ----------
    results_dir : path
        The study's results (read with :func:`toolkit.load_results`); the figures go to ``ROB_FILE`` there.
    corners : int
        Worst-case corners sampled (:data:`ROB_CORNERS`, :data:`ROB_CORNERS_QUICK`).
    seed : int
        Seed of the corner sample.
    fresh : bool
        Recompute what is stored.
    progress : callable, optional
        ``progress(p)`` with a :class:`toolkit.study.runner.UnitProgress` per controller; the
        unit's key is ``(store key, plant)``.
    runner : toolkit.study.runner.Runner, optional
        Where the units run (default: serial, in this process); a study hands the same
        runner to each of its phases (with ``env=ONE_BLAS_THREAD`` for a local pool).

    Returns
    -------
    dict
        ``computed`` (controllers analyzed now), ``controllers`` (distinct ones), ``seconds``.
    """
    t0 = time.perf_counter()
    specs, seen = {}, set()
    for p, c in tabulated_controllers(load_results(results_dir)).items():
        for g in c["gains"]:
            k = robustness_key(p, c["step"], c["horizon"], g, corners, seed)
            if k not in seen:
                seen.add(k)
                specs[(k, p)] = {"plant": p, "step": float(c["step"]), "gains": g, "n": int(corners),
                                 "seed": int(seed)}
    phase = Phase("robustness analyses", robustness_store(results_dir), robustness_unit,
                  matches=lambda rec, spec: has_stable_worst(rec))
    computed, report = counting(progress)
    run_phase(phase, specs, fresh=fresh, progress=report, runner=runner)
    return {"computed": computed[0], "controllers": len(specs), "seconds": time.perf_counter() - t0}
