"""Stage 3, optimizers: the evolutionary algorithms (GA, ES, cultural algorithm), two library
baselines (differential evolution, CMA-ES), the stability-guarded cost, the Ipopt polish and
:func:`tune`, and :func:`refine_robust` (a robust tuning set refined from the controller's worst models).

Every optimizer has one signature, ``(fun, bounds, *, budget, seed, callback=None, ...)``,
minimizes a vectorized cost ``fun(X) -> (m,)`` over a box within a budget of cost
evaluations and returns a :class:`scipy.optimize.OptimizeResult`.

Imports only :mod:`toolkit.plants` and :mod:`toolkit.loop`.
"""

from ..plants.paper import ALGORITHMS as PAPER_ALGORITHMS
from .cultural import ca
from .cma_es import cmaes
from .common import DEFAULT_BUDGET
from .differential_evolution import de
from .evolution_strategy import es
from .genetic import ga
from .ipopt_options import ipopt_info, linear_solvers
from .ipopt_polish import polish
from .stable_cost import STABILITY_MODES, StableCost
from .refine import RefineResult
from .tuning import TuneResult, refine_robust, tune

#: Every optimizer by name: the paper's three (``PAPER_ALGORITHMS``), then the baselines.
OPTIMIZERS = {"ga": ga, "es": es, "ca": ca, "de": de, "cmaes": cmaes}

__all__ = ["ga", "es", "ca", "de", "cmaes", "OPTIMIZERS", "PAPER_ALGORITHMS", "DEFAULT_BUDGET",
           "StableCost", "STABILITY_MODES", "polish", "ipopt_info", "linear_solvers", "tune", "TuneResult",
           "refine_robust", "RefineResult"]
