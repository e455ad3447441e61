"""Stage 1, plants: the transfer-function model, the catalogue (the paper's four plants and larger
benchmarks), TOML plant files, pairing analysis and the paper's published numbers.

Imports nothing else from toolkit.
"""

from .model import Element, Plant, PlantError
from .registry import PAPER_PLANTS, Verification, catalogue, load_plant, plant_names, verification
from . import nxn as _nxn  # noqa: F401  (registers the larger catalogue plants: OLMR, TY, A1)
from .files import plant_to_toml, read_plant_file
from .pairing import PairingAdvice, niederlinski, pairing_advice
from .model_set import ModelSet

__all__ = ["Element", "Plant", "PlantError", "PAPER_PLANTS", "catalogue", "load_plant", "plant_names",
           "Verification", "verification", "plant_to_toml", "read_plant_file", "PairingAdvice", "niederlinski",
           "pairing_advice", "ModelSet"]
