"""The engineer's figures of a tuned loop: the controllable part of J, time-domain metrics, load
responses through the augmented plant, and the frequency response."""

from __future__ import annotations

import math

import numpy as np
import pytest

from toolkit import Problem, load_plant
from toolkit.analysis.performance import (cost_parts, frequency_response, input_disturbance, load_problem,
                                          load_response, step_metrics)
from toolkit.stability import return_difference
from toolkit.plants import paper


@pytest.mark.slow
def test_cost_parts_constant_and_horizon_sensitivity():
    """J_ss is w2 T |G(0)^-1 r|^2, and dJ/dT agrees with J at a longer horizon (finite difference)."""
    prob = Problem("VL", backend="vm")
    g = paper.gains("VL", "ca")
    c = cost_parts(prob, g)
    K = load_plant("VL").dcgain()
    u = np.linalg.solve(K, np.ones(2))
    assert c["J_ss"] == pytest.approx(prob.horizon * float(u @ u), rel=1e-12)
    assert c["J"] == pytest.approx(prob.cost(g), rel=1e-9)
    assert c["J_ctrl"] == pytest.approx(c["J"] - c["J_ss"])
    assert 0.75 < c["ss_share"] < 0.85  # about 80 % of J on VL is no controller's doing
    longer = Problem("VL", step=prob.step, horizon=prob.horizon + 10, backend="vm")
    assert (longer.cost(g) - c["J"]) / 10 == pytest.approx(c["dJ_dT"], rel=0.02)
    assert c["elasticity"] == pytest.approx(prob.horizon * c["dJ_dT"] / c["J"])


def test_step_metrics_of_a_first_order_response():
    t = np.linspace(0, 50, 50001)
    tau = 4.0
    y = 1 - np.exp(-t / tau)
    u = np.exp(-t / tau)  # monotone: total variation |u(T) - u(0)|
    m, = step_metrics(t, y[None], u[None], [1.0])
    assert m["overshoot_pct"] == 0.0
    assert m["settling_time"] == pytest.approx(tau * math.log(50), abs=2e-3)
    assert m["iae"] == pytest.approx(tau * (1 - math.exp(-50 / tau)), rel=1e-6)
    assert m["peak_u"] == 1.0 and m["tv_u"] == pytest.approx(1 - math.exp(-50 / tau))
    y2 = 1 - np.exp(-t / tau) * np.cos(t)  # underdamped: the envelope's settling, at the last excursion
    m2, = step_metrics(t, y2[None], u[None], [1.0])
    assert m2["overshoot_pct"] == pytest.approx(100 * np.max(y2 - 1))
    assert m["settling_time"] - math.pi < m2["settling_time"] <= m["settling_time"]
    assert abs(np.cos(m2["settling_time"])) * math.exp(-m2["settling_time"] / tau) == pytest.approx(0.02, abs=1e-3)
    m3, = step_metrics(t, (0.5 * np.exp(-t))[None], u[None], [0.0])  # a disturbed loop: r = 0
    assert m3["overshoot_pct"] is None and m3["peak_dev"] == 0.5
    assert m3["settling_time"] == pytest.approx(math.log(50), abs=2e-3)
    never, = step_metrics(t, (0.5 * y)[None], u[None], [1.0])
    assert never["settling_time"] is None


def test_load_response_open_loop_is_the_plant_column():
    """With every gain zero the loop is open: the load at input 1 gives column 1's step response."""
    wb = load_plant("WB")
    prob = load_problem(wb, input_disturbance(wb, 0), step=0.05)
    sim = load_response(prob, [0.0] * 6)
    for i, (K, tau, theta) in enumerate(((12.8, 16.7, 1.0), (6.6, 10.9, 7.0))):
        want = np.where(sim.t > theta, K * (1 - np.exp(-(sim.t - theta) / tau)), 0.0)
        assert np.allclose(sim.y[i], want, atol=1e-9 * K)
    assert np.all(sim.u == 0) and sim.y.shape[0] == 2


@pytest.mark.slow
def test_load_response_closed_loop_rejects_the_load():
    """A stabilizing PI(D) with integral action ends with y = 0 and u = -(the load) at that input."""
    orp = load_plant("OR")
    prob = load_problem(orp, input_disturbance(orp, 1), step=0.01, horizon=400)
    sim = load_response(prob, paper.gains("OR", "ca"))
    assert np.allclose(sim.y[:, -1], 0, atol=1e-3)
    assert np.allclose(sim.u[:, -1], [0.0, -1.0], atol=1e-3)


def test_frequency_response_agrees_with_the_return_difference():
    wb = load_plant("WB")
    g = paper.gains("WB", "ca")
    f = frequency_response(wb, g)
    w = np.asarray(f["w"])
    det = return_difference(wb, g, 1j * w)
    assert np.allclose(np.asarray(f["det_re"]) + 1j * np.asarray(f["det_im"]), det, rtol=1e-9)
    assert f["Ms"] == max(f["sigma_S"]) and f["Ms_db"] == pytest.approx(20 * math.log10(f["Ms"]))
    # S + T = I: at every frequency the two largest singular values differ by at most 1
    assert np.all(np.abs(np.asarray(f["sigma_S"]) - np.asarray(f["sigma_T"])) <= 1 + 1e-9)
    assert 0 < f["min_det"] <= np.min(np.abs(det)) + 1e-12
