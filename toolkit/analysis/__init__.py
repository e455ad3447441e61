"""Stage 4, analysis of tuned controllers: robustness (Luyben's L_cm, loop margins, worst-case
cost), the statistics of repeated runs and the classical tuning rules (Ziegler-Nichols, BLT).

Imports only upstream stages (plants, loop, optimize).
"""

from .controller import Analysis, analyze
from .classical import blt, ziegler_nichols
from .robustness import loop_margins, luyben_lcm, worst_case_cost
from .robust_validation import validate_robust
from .step_accuracy import convergence_rows

__all__ = ["Analysis", "analyze", "blt", "ziegler_nichols", "loop_margins", "luyben_lcm", "worst_case_cost",
           "convergence_rows", "validate_robust"]
