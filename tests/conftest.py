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
