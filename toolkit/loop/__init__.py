"""Stage 2, the sampled closed loop: exact sampling of each element, the CasADi graph of the loop,
the compile cache, :class:`Problem` (the cost J and its gradient) and closed-loop stability.

Imports only :mod:`toolkit.plants`.
"""

from .limits import LimitError, LimitWarning
from .problem import GAIN_BOUNDS, Problem, Simulation, default_step
from .robust_problem import AGGREGATES, RobustProblem
from .stability import is_stable, nyquist_stable, sampled_spectral_radius

__all__ = ["AGGREGATES", "RobustProblem", "GAIN_BOUNDS", "LimitError", "LimitWarning", "Problem", "Simulation", "default_step", "is_stable", "nyquist_stable",
           "sampled_spectral_radius"]
