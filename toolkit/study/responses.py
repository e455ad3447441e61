"""Stored step responses: the trajectories a study's response figures draw.

A response unit simulates one controller (:meth:`toolkit.Problem.simulate`, CasADi VM)
and returns what a response figure draws: the sample times ``t``, the outputs ``y`` and
the controls ``u`` (``n x len(t)`` nested lists), the set-points and the horizon. The
records are kept in ``<results_dir>/`` :data:`RESPONSES_FILE` under
:func:`response_key` (plant digest, step, horizon, gains; non-finite floats as strings,
so a diverging response survives the round trip), so that a resumed study recomputes
nothing and the report only reads them (:func:`read_response`).

:func:`run_responses` is the phase's runner call for any study; the study says which
controllers (the reproduce study: :func:`toolkit.study.paper_inputs.run_paper_inputs`; the
n x n study: :func:`toolkit.study.nxn_checks.run_checks`).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Callable

import numpy as np

from .runner import KeyedStore, Phase, UnitProgress, cached_problem, counting, run_phase
from .store import KeyedFile
from ..plants.registry import plant_digest

__all__ = ["RESPONSES_FILE", "RESPONSES_SCHEMA", "response_key", "responses_store", "response_unit",
           "run_responses", "read_response"]

#: The store of the trajectories, in the results folder.
RESPONSES_FILE = "responses.json"
RESPONSES_SCHEMA = "responses-1"


def response_key(digest: str, step: float, horizon: float, gains) -> str:
    """The store key of one controller's response.

    Parameters
    ----------
    digest : str
        :func:`toolkit.study.plant_digest` of the plant.
    step, horizon : float
        Sample step and horizon of the study's problem.
    gains : sequence of float

    Returns
    -------
    str
    """
    return KeyedFile.key("response", digest, float(step), float(horizon), list(gains))


def responses_store(results_dir) -> KeyedStore:
    """The phase's store, ``<results_dir>/RESPONSES_FILE``."""
    return KeyedStore(Path(results_dir) / RESPONSES_FILE, RESPONSES_SCHEMA, nonfinite="string")


def response_unit(spec: dict, threads: int = 1) -> dict:
    """The closed-loop response of one controller (top level: executors pickle it).

    Parameters
    ----------
    spec : dict
        ``plant`` (catalogue key or :class:`toolkit.Plant`), ``step``, ``gains`` (``kind`` is
        ``"trajectory"``, for progress lines).
    threads : int
        Unused: the simulation runs on the CasADi VM.

    Returns
    -------
    dict
        ``t`` (plant time unit), ``y``, ``u`` (one list per loop), ``setpoints``, ``horizon``,
        ``J`` and ``seconds``.
    """
    t0 = time.perf_counter()
    prob = cached_problem(spec["plant"], step=spec["step"])
    sim = prob.simulate(np.asarray(spec["gains"], dtype=float))
    return {"t": sim.t.tolist(), "y": np.asarray(sim.y).tolist(), "u": np.asarray(sim.u).tolist(),
            "setpoints": np.asarray(prob.setpoints, dtype=float).tolist(), "horizon": float(prob.horizon),
            "J": float(sim.J), "seconds": time.perf_counter() - t0}


def run_responses(results_dir, controllers, *, fresh: bool = False, progress: Callable[[UnitProgress], None] | None = None, runner=None) -> dict:
    """Run (or resume) the response phase: simulate and store each controller not stored yet.

    Parameters
    ----------
    results_dir : path
        The study's results; the trajectories go to ``RESPONSES_FILE`` there.
    controllers : iterable of (label, plant, step, horizon, gains)
        ``plant`` a catalogue key or a :class:`toolkit.Plant`; ``label`` names the unit in
        progress reports (its key is ``(store key, label)``).
    fresh : bool
        Recompute what is stored.
    progress : callable, optional
        ``progress(p)`` with a :class:`toolkit.study.runner.UnitProgress` per controller.
    runner : toolkit.study.runner.Runner, optional
        Where the units run (default: serial, in this process); a study hands the same
        runner to each of its phases.

    Returns
    -------
    dict
        ``computed`` (simulated now), ``controllers`` (distinct ones), ``seconds``.
    """
    t0 = time.perf_counter()
    specs, seen = {}, set()
    for label, plant, step, horizon, gains in controllers:
        k = response_key(plant_digest(plant), step, horizon, gains)
        if k not in seen:
            seen.add(k)
            specs[(k, label)] = {"kind": "trajectory", "plant": plant, "step": float(step),
                                 "gains": [float(g) for g in gains]}
    computed, report = counting(progress)
    run_phase(Phase("responses", responses_store(results_dir), response_unit), specs, fresh=fresh,
              progress=report, runner=runner)
    return {"computed": computed[0], "controllers": len(specs), "seconds": time.perf_counter() - t0}


def read_response(results_dir, plant, step: float, horizon: float, gains, *, store: KeyedStore | None = None) -> dict:
    """The stored response of one controller, with ``t``, ``y``, ``u`` and ``setpoints`` as arrays.

    Parameters
    ----------
    results_dir : path
    plant : str or Plant
    step, horizon : float
    gains : sequence of float
    store : KeyedStore, optional
        An open :func:`responses_store` (read once for many controllers).

    Returns
    -------
    dict

    Raises
    ------
    FileNotFoundError
        When the response is not stored (the study's response phase has not run).
    """
    store = store or responses_store(results_dir)
    rec = store.read(response_key(plant_digest(plant), step, horizon, gains))
    if rec is None:
        name = plant if isinstance(plant, str) else getattr(plant, "key", None) or plant.name
        raise FileNotFoundError(f"{name}: no stored step response in {store.file.path}; "
                                "run the study again to compute it")
    return dict(rec, **{k: np.asarray(rec[k], dtype=float) for k in ("t", "y", "u", "setpoints")})
