"""The analysis study's report-inputs phase: the checks its report section quotes beyond the
statistics and robustness records, computed and stored with the study.

Per plant of the study:

* ``paper_sets``: the Nyquist verdict (:func:`toolkit.nyquist_stable`, the plant's default
  step's derivative filter) of each of the paper's gain sets (Tables I-II).
* ``paper_best``: the lowest J (EA or polished) of the paper study's runs whose controller is
  Nyquist-stable, checked in increasing order of J until one is (``inf`` without a paper
  study or a stable run); the candidates are part of the key, so another paper study is
  another entry.
* ``det_flips``: how many of the +-``rel`` corners flip the sign of ``det G(0)``, and of how
  many corners (:func:`det_flip_corners`).

Stored in ``<out>/`` :data:`INPUTS_FILE` under :func:`inputs_key`; a resumed phase
recomputes nothing and the report only reads them (:func:`read_inputs`).
"""

from __future__ import annotations

import itertools
import math
import time
from pathlib import Path
from typing import Callable

import numpy as np

from ..plants import paper
from .analysis_study import paper_study_records
from .runner import KeyedStore, Phase, UnitProgress, cached_problem, counting, run_phase
from .store import KeyedFile
from .tuning_study import plant_digest

__all__ = ["INPUTS_FILE", "INPUTS_SCHEMA", "inputs_key", "inputs_store", "paper_candidates", "det_flip_corners",
           "inputs_unit", "statistics_steps", "run_analysis_inputs", "read_inputs"]

#: The store of the phase, in the analysis results folder.
INPUTS_FILE = "report-inputs.json"
INPUTS_SCHEMA = "analysis-inputs-1"


def inputs_key(kind: str, plant: str, *parts) -> str:
    """The store key of one check (its kind, the plant's digest and what it depends on).

    Parameters
    ----------
    kind : {"paper_sets", "paper_best", "det_flips"}
    plant : str
        Catalogue key.
    *parts
        The check's inputs: the paper's gain sets, the candidates, ``rel``.

    Returns
    -------
    str
    """
    return KeyedFile.key(kind, plant_digest(plant), *parts)


def inputs_store(out_dir) -> KeyedStore:
    """The phase's store, ``<out_dir>/INPUTS_FILE``."""
    return KeyedStore(Path(out_dir) / INPUTS_FILE, INPUTS_SCHEMA, nonfinite="string")


def paper_candidates(recs: list[dict]) -> list[list]:
    """``[J, gains]`` of every EA and polished controller of the paper study's runs, by increasing J.

    Parameters
    ----------
    recs : list of dict
        :func:`toolkit.study.analysis_study.paper_study_records` of one plant.

    Returns
    -------
    list of [float, list of float]
        Finite J only.
    """
    def f(v):
        try:
            return float(v)
        except (TypeError, ValueError):
            return math.inf

    cands = sorted(((f(r.get(kj)), r.get(kg)) for r in recs for kj, kg in (("J", "gains"),
                                                                             ("J_polished", "polished_gains"))
                    if r.get(kg) is not None and math.isfinite(f(r.get(kj)))), key=lambda c: c[0])
    return [[J, [float(x) for x in g]] for J, g in cands]


def det_flip_corners(plant, rel: float) -> tuple[int, int]:
    """``(corners where det G(0) changes sign, all corners)`` of the +-rel perturbations.

    At such a corner a decentralized controller with integral action in every loop (and the
    nominal signs) cannot be stable (Niederlinski's condition, see
    :func:`toolkit.worst_case_cost`), whatever its gains. Delays do not change ``G(0)``, so
    only the gains' signs are enumerated.

    Parameters
    ----------
    plant : str or Plant
    rel : float
        Relative perturbation of every gain and delay.

    Returns
    -------
    (int, int)
    """
    from ..plants.registry import load_plant
    pl = load_plant(plant)
    idx = [(i, j) for i, row in enumerate(pl.elements) for j, el in enumerate(row) if not el.is_zero]
    n_delay = sum(pl.elements[i][j].delay > 0 for i, j in idx)
    n_par = len(idx) + n_delay
    G0 = np.array([[el.dcgain for el in row] for row in pl.elements], dtype=float)
    s0 = np.sign(np.linalg.det(G0))
    flips = 0
    for signs in itertools.product((-1, 1), repeat=len(idx)):
        G = G0.copy()
        for (i, j), sg in zip(idx, signs):
            G[i, j] *= 1 + rel * sg
        flips += int(np.sign(np.linalg.det(G)) != s0)
    return flips * 2 ** n_delay, 2 ** n_par


def inputs_unit(spec: dict, threads: int = 1) -> dict:
    """One check of the phase (top level: executors pickle it).

    Parameters
    ----------
    spec : dict
        ``kind``, ``plant`` and ``gains`` (``paper_sets``: ``{algorithm: gains}``),
        ``candidates`` (``paper_best``) or ``rel`` (``det_flips``).
    threads : int
        Unused.

    Returns
    -------
    dict
        ``stable`` (``{algorithm: bool}``), ``J`` or ``flips`` and ``corners``; and ``seconds``.
    """
    from ..stability import nyquist_stable
    t0 = time.perf_counter()
    kind, p = spec["kind"], spec["plant"]
    if kind == "det_flips":
        flips, corners = det_flip_corners(p, spec["rel"])
        out = {"flips": flips, "corners": corners}
    else:
        loop = cached_problem(p).loop

        def stable(g):
            return bool(nyquist_stable(loop.plant, np.asarray(g, dtype=float), loop.derivative_filter)["stable"])

        if kind == "paper_sets":
            out = {"stable": {a: stable(g) for a, g in spec["gains"].items()}}
        elif kind == "paper_best":
            out = {"J": next((J for J, g in spec["candidates"] if stable(g)), math.inf)}
        else:
            raise ValueError(f"unknown check {kind!r}")
    out["seconds"] = time.perf_counter() - t0
    return out


def _specs(plants, steps: dict, paper_results, rel: float) -> list[tuple[str, dict]]:
    specs = []
    for p in plants:
        cands = paper_candidates(paper_study_records(paper_results, p, steps[p]))
        specs.append((inputs_key("paper_best", p, cands), {"kind": "paper_best", "plant": p, "candidates": cands}))
        if p in paper.GAINS:
            g = {a: paper.gains(p, a).tolist() for a in paper.ALGORITHMS}
            specs.append((inputs_key("paper_sets", p, [g[a] for a in paper.ALGORITHMS]),
                          {"kind": "paper_sets", "plant": p, "gains": g}))
        specs.append((inputs_key("det_flips", p, float(rel)), {"kind": "det_flips", "plant": p, "rel": float(rel)}))
    return specs


def statistics_steps(out_dir) -> dict:
    """The step of each plant of the statistics records in ``out_dir`` (``<plant>/<algorithm>-<run>.json``).

    Parameters
    ----------
    out_dir : path

    Returns
    -------
    dict
        ``{plant: step}``, of each plant's first record.
    """
    from .store import read_unit
    steps = {}
    for path in sorted(Path(out_dir).glob("*/*.json")):
        rec = read_unit(path)
        if rec is not None and rec.get("kind") == "statistics" and path.parent.name != "robustness":
            steps.setdefault(rec["plant"], float(rec["step"]))
    return steps


def run_analysis_inputs(out_dir, paper_results, rel: float, *, fresh: bool = False,
                        progress: Callable[[UnitProgress], None] | None = None, runner=None) -> dict:
    """Run (or resume) the phase for every plant of the statistics records in ``out_dir``.

    Parameters
    ----------
    out_dir : path
        The analysis results; the checks go to ``INPUTS_FILE`` there.
    paper_results : path or None
        The paper study's results folder.
    rel : float
        Relative perturbation of the worst case.
    fresh : bool
    progress : callable, optional
        ``progress(p)`` per check; ``p.unit.key`` is ``(store key, plant)``, ``p.unit.spec["kind"]`` the check.
    runner : toolkit.study.runner.Runner, optional
        Where the units run (default: serial, in this process); a study hands the same
        runner to each of its phases.

    Returns
    -------
    dict
        ``computed``, ``checks``, ``seconds``.
    """
    t0 = time.perf_counter()
    steps = statistics_steps(out_dir)
    specs = {(k, s["plant"]): s for k, s in _specs(list(steps), steps, paper_results, rel)}
    computed, report = counting(progress)
    run_phase(Phase("report inputs", inputs_store(out_dir), inputs_unit), specs, fresh=fresh, progress=report,
              runner=runner)
    return {"computed": computed[0], "checks": len(specs), "seconds": time.perf_counter() - t0}


def read_inputs(out_dir, plants, steps: dict, paper_results, rel: float) -> dict:
    """The stored checks, as the report section takes them.

    Parameters
    ----------
    out_dir, paper_results, rel
        As :func:`run_analysis_inputs`.
    plants : sequence of str
    steps : dict
        The statistics study's step per plant (the paper study's runs at that step count).

    Returns
    -------
    dict
        ``paper_best`` (``{plant: J}``), ``paper_sets`` (``{plant: {algorithm: bool}}``, paper
        plants only) and ``det_flips`` (``{plant: (flips, corners)}``).

    Raises
    ------
    FileNotFoundError
        When a check is not stored.
    """
    store = inputs_store(out_dir)
    out = {"paper_best": {}, "paper_sets": {}, "det_flips": {}}
    for k, s in _specs(plants, steps, paper_results, rel):
        rec = store.read(k)
        if rec is None:
            raise FileNotFoundError(f"{s['plant']}: no {s['kind']} check in {store.file.path}; "
                                    "run the study again to compute it")
        p = s["plant"]
        if s["kind"] == "paper_best":
            out["paper_best"][p] = float(rec["J"])
        elif s["kind"] == "paper_sets":
            out["paper_sets"][p] = {a: bool(rec["stable"][a]) for a in paper.ALGORITHMS}
        else:
            out["det_flips"][p] = (int(rec["flips"]), int(rec["corners"]))
    return out
