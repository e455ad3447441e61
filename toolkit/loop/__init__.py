"""Stage 1, the sampled closed loop: exact sampling of each element, the one builder of the loop
block (:mod:`toolkit.loop.block`), the CasADi graph of the loop and :class:`Problem` (the cost J and
its gradient, compiled by :mod:`toolkit.codegen`); its stability is the next stage,
:mod:`toolkit.stability`.

Imports only :mod:`toolkit.plants` and :mod:`toolkit.codegen`.
"""

from .limits import LimitError, LimitWarning
from .problem import GAIN_BOUNDS, Problem, Simulation, default_step
from .robust_problem import AGGREGATES, RobustProblem

__all__ = ["AGGREGATES", "RobustProblem", "GAIN_BOUNDS", "LimitError", "LimitWarning", "Problem", "Simulation",
           "default_step"]
