"""Multiloop (decentralized) PID tuning for delayed multivariable plants.

The pipeline, one subpackage per stage, each importing only the stages before it. The library:

========================  ==============================================================
:mod:`toolkit.plants`     plant model, catalogue, TOML files, pairing, the paper's numbers
:mod:`toolkit.codegen`    C code generator: CasADi functions to compiled, cached kernels
:mod:`toolkit.loop`       sampled closed loop, its one loop block, the cost (:class:`Problem`)
:mod:`toolkit.stability`  closed-loop stability: sampled radius, neutral test, Nyquist count
:mod:`toolkit.optimize`   GA, ES, CA, DE, CMA-ES, :class:`StableCost`, :func:`polish`, :func:`tune`
:mod:`toolkit.analysis`   robustness, metrics, statistics, classical tuning rules (ZN, BLT)
========================  ==============================================================

The application built on it (the paper's study and its report):

========================  ==============================================================
:mod:`toolkit.study`      the studies, their runner and their result store
:mod:`toolkit.report`     the report's tables, macros and figures, from study stores
:mod:`toolkit.bench`      benchmarks that print measured ratios against a baseline
:mod:`toolkit.cli`        ``python -m toolkit``
========================  ==============================================================

Everything a user needs is re-exported here::

    plant = toolkit.load_plant("WB")            # catalogue name/alias, TOML path, or Plant
    p = toolkit.Problem(plant)                  # J = sum_i int (w1 t e_i^2 + w2 u_i^2) dt, compiled
    res = toolkit.tune(p, "ca", budget=8000, seed=0)       # optimizer, Ipopt polish, verdicts
    toolkit.analyze(p, res.x)                   # stability, L_cm, margins, worst J
    models = toolkit.ModelSet.box(plant, 0.2, sample="corners", n=16, seed=1)
    rp = toolkit.RobustProblem(models)          # max_k J_k over the set, stable on every model
    toolkit.validate_robust(p, res.x, 0.2, n=200, seed=2)  # held-out Latin-hypercube models
"""

from .plants import (PAPER_PLANTS, Element, ModelSet, PairingAdvice, Plant, PlantError, Verification, catalogue,
                     load_plant, niederlinski, pairing_advice, plant_names, plant_to_toml, read_plant_file,
                     verification)
from .loop import (AGGREGATES, GAIN_BOUNDS, LimitError, LimitWarning, Problem, RobustProblem, Simulation,
                   default_step)
from .stability import is_stable, nyquist_stable, sampled_spectral_radius, stable_on_all
from .optimize import (DEFAULT_BUDGET, OPTIMIZERS, PAPER_ALGORITHMS, STABILITY_MODES, StableCost, TuneResult,
                       RefineResult, ca, cmaes, de, es, ga, ipopt_info, linear_solvers, polish, refine_robust, tune)
from .analysis import (Analysis, analyze, best_at, best_by_median, best_known, blt, convergence_rows,
                       convergence_speed, cost_parts, disturbance_plant, distribution, evaluations_to,
                       frequency_response, holm, input_disturbance, load_problem, load_response, loop_margins,
                       luyben_lcm, mann_whitney, most_effective, pairwise_tests, plant_statistics, step_metrics,
                       study_statistics, success_rate, validate_robust, worst_case_cost, ziegler_nichols)
from .study import Runner, load_results, run_study

__all__ = [
    # plants
    "Element", "Plant", "PlantError", "PAPER_PLANTS", "catalogue", "load_plant", "plant_names",
    "verification", "Verification", "read_plant_file", "plant_to_toml", "pairing_advice", "PairingAdvice",
    "niederlinski", "ModelSet",
    # the cost
    "GAIN_BOUNDS", "LimitError", "LimitWarning", "Problem", "Simulation", "default_step", "RobustProblem",
    "AGGREGATES",
    # stability
    "is_stable", "nyquist_stable", "sampled_spectral_radius", "stable_on_all",
    # optimizers
    "ga", "es", "ca", "de", "cmaes", "OPTIMIZERS", "PAPER_ALGORITHMS", "DEFAULT_BUDGET", "StableCost",
    "STABILITY_MODES", "polish", "ipopt_info", "linear_solvers", "tune", "TuneResult", "refine_robust", "RefineResult",
    # analysis
    "analyze", "Analysis", "loop_margins", "luyben_lcm", "worst_case_cost", "convergence_rows",
    "ziegler_nichols", "blt", "validate_robust",
    # engineering metrics, frequency responses and the statistics of repeated runs
    "cost_parts", "step_metrics", "input_disturbance", "disturbance_plant", "load_problem", "load_response",
    "frequency_response", "distribution", "best_known", "success_rate", "holm", "mann_whitney", "pairwise_tests",
    "best_by_median", "most_effective", "plant_statistics", "study_statistics", "best_at", "evaluations_to",
    "convergence_speed",
    # studies (a Runner: where a study's units run, handed to it as runner=)
    "run_study", "load_results", "Runner",
]
__version__ = "0.1.0"
