import numpy as np
import pytest


@pytest.fixture
def check_run():
    """The bookkeeping every optimizer result must satisfy: budget, monotone history, box."""
    def check(r, budget):
        assert r.nfev <= budget and r.history[-1, 0] == r.nfev
        assert np.all(np.diff(r.history[:, 0]) > 0) and np.all(np.diff(r.history[:, 1]) <= 0)
        assert r.history[-1, 1] == r.fun and np.isfinite(r.fun)
        assert np.all(np.abs(r.x) <= 6.0)
    return check
