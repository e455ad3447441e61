"""Stage 4, analysis of tuned controllers: robustness (Luyben's L_cm, loop margins, worst-case
cost), what an engineer reads off a loop besides J (step metrics, load responses, the frequency
response and its singular-value peaks), the statistics of repeated runs and the classical tuning
rules (Ziegler-Nichols, BLT).

Imports only upstream stages (plants, loop, optimize).
"""

from .controller import Analysis, analyze
from .classical import blt, ziegler_nichols
from .performance import (SETTLE_BAND, cost_parts, disturbance_plant, frequency_response, input_disturbance,
                          load_problem, load_response, step_metrics)
from .robustness import loop_margins, luyben_lcm, worst_case_cost
from .robust_validation import validate_robust
from .statistics import (ALPHA, SUCCESS_TOL, best_at, best_by_median, best_known, convergence_speed, distribution,
                         evaluations_to, holm, mann_whitney, most_effective, pairwise_tests, plant_statistics,
                         study_statistics, success_rate)
from .step_accuracy import convergence_rows

__all__ = ["Analysis", "analyze", "blt", "ziegler_nichols", "loop_margins", "luyben_lcm", "worst_case_cost",
           "convergence_rows", "validate_robust",
           # engineering metrics and frequency responses
           "SETTLE_BAND", "cost_parts", "step_metrics", "input_disturbance", "disturbance_plant", "load_problem",
           "load_response", "frequency_response",
           # statistics of repeated runs
           "ALPHA", "SUCCESS_TOL", "distribution", "best_known", "success_rate", "holm", "mann_whitney",
           "pairwise_tests", "best_by_median", "most_effective", "plant_statistics", "study_statistics", "best_at",
           "evaluations_to", "convergence_speed"]
