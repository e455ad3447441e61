"""Stage 5, studies: the one study runner (phases of units, executor, atomic store, resume, progress,
interruption) and the study definitions that run on it. A study builds one :class:`Runner` and hands
it to each of its phases (``runner=``); a phase is data (:class:`Phase`: its name, store, unit and
where each record is kept).

=====================================  ==========================================================
:mod:`toolkit.study.store`             atomic JSON files, the one JSON codec, keyed files
:mod:`toolkit.study.runner`            :class:`Runner`, :class:`Phase`, :class:`Unit`, the default process pool
:mod:`toolkit.study.console`           progress lines, SIGTERM and exit statuses of a study on the console
:mod:`toolkit.study.tuning_study`      :func:`run_study`: (plant, algorithm, run) -> :func:`toolkit.tune`
:mod:`toolkit.study.tabulated`         the reproduce study's robustness phase
:mod:`toolkit.study.paper_inputs`      the reproduce study's report-inputs phase (fidelity, RGA, responses)
:mod:`toolkit.study.responses`         stored step responses (any study's response figures)
:mod:`toolkit.study.nxn_checks`        the n x n study's check phase
:mod:`toolkit.study.analysis_study`    the analysis study's statistics and robustness units
:mod:`toolkit.study.analysis_inputs`   the analysis study's report-inputs phase (Nyquist checks, det G(0) flips)
:mod:`toolkit.study.cluster`           a Dask cluster's executor (needs ``distributed``; not imported here)
=====================================  ==========================================================

Imports only upstream stages.
"""

from .runner import FileStore, KeyedStore, MemoryStore, Phase, Runner, Unit, UnitProgress, run_phase, run_units
from .store import atomic_write_json, read_unit
from .tuning_study import (ALGORITHMS, SCHEMA, Progress, load_results, plant_digest, run_study, unit_path,
                           unit_seed, versions, write_study_meta)

# what a user calls: a study, the runner it is handed, phases and their stores, the records;
# the JSON codec, keyed files, the per-process Problem cache and the thread decision are
# plumbing, imported from their modules (toolkit.study.store, toolkit.study.runner)
__all__ = ["run_study", "load_results", "unit_seed", "unit_path", "plant_digest", "versions", "write_study_meta",
           "Progress", "SCHEMA", "ALGORITHMS", "Runner", "Phase", "Unit", "UnitProgress", "run_phase", "run_units",
           "FileStore", "KeyedStore", "MemoryStore", "atomic_write_json", "read_unit"]
