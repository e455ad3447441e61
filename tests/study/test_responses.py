"""The stored step responses (the n x n study's response phase, shared with the reproduce study)."""

from __future__ import annotations

import math
import shutil

import numpy as np
import pytest

from toolkit import Problem, load_plant
from toolkit.study import load_results
from toolkit.study.nxn_checks import response_controllers
from toolkit.study.responses import RESPONSES_FILE, read_response, run_responses


def test_controllers_are_best_runs_over_all_runs_and_the_optimum(tiny_results):
    recs = load_results(tiny_results)
    ww = load_plant("WW")
    ctrls = response_controllers(["WW"], {"WW": ww}, recs)
    assert len(ctrls) == 3 and all(c[1] is ww for c in ctrls)
    for c, a in zip(ctrls, ("ga", "ca")):
        assert c[4] == min((r for r in recs if r["algorithm"] == a), key=lambda r: r["J"])["gains"]
    assert ctrls[2][4] == min(recs, key=lambda r: r["J_polished"])["polished_gains"]


def test_phase_stores_resumes_and_keys_by_plant(tiny_results, tmp_path):
    res = tmp_path / "res"
    shutil.copytree(tiny_results, res)
    ww = load_plant("WW")
    prob = Problem(ww)
    g = min(load_results(res), key=lambda r: r["J_polished"])["polished_gains"]
    ctrls = [("WW", ww, prob.step, prob.horizon, g), ("WW", "WW", prob.step, prob.horizon, g)]
    first = run_responses(res, ctrls)
    assert first["computed"] == first["controllers"] == 1  # a Plant and its catalogue key: one plant, one entry
    r, sim = read_response(res, ww, prob.step, prob.horizon, g), prob.simulate(np.asarray(g))
    assert np.array_equal(r["t"], sim.t) and np.array_equal(r["y"], sim.y) and np.array_equal(r["u"], sim.u)
    assert r["J"] == sim.J and r["horizon"] == prob.horizon
    mtime = (res / RESPONSES_FILE).stat().st_mtime_ns
    assert run_responses(res, ctrls)["computed"] == 0 and (res / RESPONSES_FILE).stat().st_mtime_ns == mtime
    with pytest.raises(FileNotFoundError, match="run the study again"):
        read_response(res, ww, prob.step / 2, prob.horizon, g)


def test_a_diverging_response_survives_the_store(tmp_path):
    prob = Problem("WB")
    g = [50.0, 0.0, 5.0, -50.0, 0.0, -5.0]  # far too much gain: the loop diverges
    run_responses(tmp_path, [("WB", "WB", prob.step, prob.horizon, g)])
    r, sim = read_response(tmp_path, "WB", prob.step, prob.horizon, g), prob.simulate(np.asarray(g))
    assert np.array_equal(r["y"], sim.y, equal_nan=True) and (r["J"] == sim.J or math.isnan(sim.J))
