"""Multiloop (decentralized) PID tuning for delayed multivariable plants.

The public namespace::

    plant = toolkit.load_plant("WB")        # catalogue name/alias, TOML path, or Plant
    p = toolkit.Problem(plant)              # compiled J = sum_i int (w1 t e_i^2 + w2 u_i^2) dt
    p.cost(g); p.cost_batch(G); p.gradient(g); p.simulate(g)
"""

from .plants.model import Element, Plant, PlantError
from .plants.catalogue import PAPER_PLANTS, catalogue, load_plant, plant_names
from .loop.problem import GAIN_BOUNDS, Problem, Simulation, default_step
from .plants import nxn as _benchmarks  # noqa: F401  (registers the n x n catalogue plants)
from .plants.files import plant_to_toml, read_plant_file
from .plants.pairing import niederlinski, pairing_advice

__all__ = ["Element", "Plant", "PlantError", "PAPER_PLANTS", "catalogue", "load_plant",
           "plant_names", "GAIN_BOUNDS", "Problem", "Simulation", "default_step",
           "plant_to_toml", "read_plant_file", "niederlinski", "pairing_advice"]
__version__ = "0.1.0"
