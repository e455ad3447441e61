import os
import tempfile

import numpy as np
import pytest
from hypothesis import settings

# The same property-test examples on every machine and every run: a test result must not depend on
# the clock or on a local example database.
settings.register_profile("deterministic", derandomize=True, database=None)
settings.load_profile("deterministic")

# One compile cache per test session, shared by its subprocesses; set before toolkit is used.
os.environ.setdefault("TOOLKIT_CACHE", os.path.join(tempfile.gettempdir(), "toolkit-test-cache"))

from toolkit.plants.paper import GAINS  # noqa: E402

PAPER = ("WB", "VL", "WW", "OR")


@pytest.fixture(scope="session")
def paper_gains():
    return {k: {a: np.asarray(g) for a, g in v.items()} for k, v in GAINS.items()}


@pytest.fixture(scope="session")
def odd_plant():
    """3x3 with a biproper element, a second-order element, a zero path and fractional delays.

    Shared by the loop's and the code generator's tests.
    """
    from toolkit import Element, Plant
    E = Element.from_lags
    return Plant(((E(1.0, [5.0], [], 0.37), E(-0.4, [3.0, 2.0], [], 1.1), Element(0.0)),
                  (E(0.3, [4.0], [2.0], 0.5), Element(0.8, (1.0,), (4.0, 1.6, 1.0), 0.2), E(0.2, [6.0], [], 0.9)),
                  (Element(0.0), E(0.5, [2.0], [], 0.3), E(1.2, [3.0], [], 0.25))),
                 name="odd", horizon=20.0)
