"""The sampled loop's one-step map (toolkit.stability.sampled)."""

import casadi as ca
import numpy as np

from toolkit.loop.graph import SampledLoop
from toolkit.stability import one_step_function, sampled_closed_loop_matrix


def test_jacobian_is_the_one_step_map(problems, paper_gains):
    """A z equals the one-step map on the dynamic coordinates (r = 0, linear)."""
    p = problems["OR"]
    g = paper_gains["OR"]["ca"]
    A, idx = sampled_closed_loop_matrix(p, g)
    l1 = SampledLoop(p.loop.plant, p.step, p.horizon, block=1)
    F = one_step_function(l1)
    rng = np.random.default_rng(0)
    z = np.zeros(l1.n_state + l1.n_hist)
    z[idx] = rng.standard_normal(idx.size)
    zn = np.array(F(z, g, ca.DM.zeros(2), ca.DM([0, 0, 0, 0, 1]))).ravel()
    np.testing.assert_allclose(A @ z[idx], zn[idx], rtol=1e-12, atol=1e-12)
    # accumulators and the unused filter state are not in the matrix
    lay = l1.state_layout
    for key in ("itse", "isco", "xi"):
        assert not set(range(lay[key].start, lay[key].stop)) & set(idx.tolist())
