"""Stage 1, the sampled closed loop: exact sampling of each element, the CasADi graph of the loop,
the compile cache and :class:`Problem` (the cost J and its gradient); its stability is the next
stage, :mod:`toolkit.stability`.

Imports only :mod:`toolkit.plants`.
"""

from .limits import LimitError, LimitWarning
from .problem import GAIN_BOUNDS, Problem, Simulation, default_step
from .robust_problem import AGGREGATES, RobustProblem

__all__ = ["AGGREGATES", "RobustProblem", "GAIN_BOUNDS", "LimitError", "LimitWarning", "Problem", "Simulation",
           "default_step"]
