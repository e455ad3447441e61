"""The reproduce study's engineering phase: stored, resumed, read back; the report reads only it."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from toolkit import Problem
from toolkit.plants import paper
from toolkit.study import load_results
from toolkit.study.engineering import ENGINEERING_FILE, cases, read_engineering, run_engineering


@pytest.mark.slow
def test_phase_stores_what_the_report_reads(tiny_results, tmp_path):
    res = tmp_path / "res"
    shutil.copytree(tiny_results, res)
    with pytest.raises(FileNotFoundError, match="run the study again"):
        read_engineering(res, load_results(res))
    first = run_engineering(res)
    assert first["computed"] == first["units"] == 1 + len(cases("WW", 2))
    assert run_engineering(res)["computed"] == 0  # resumed: nothing recomputed
    eng = read_engineering(res, load_results(res))["WW"]
    assert list(eng["controllers"]) == ["Paper GA", "Paper ES", "Paper CA", "Optimum", "BLT", "ZN"]
    assert eng["controllers"]["Paper CA"] == paper.gains("WW", "ca").tolist()
    assert all(isinstance(v, bool) for v in eng["stable"].values())
    prob = Problem("WW", step=load_results(res)[0]["step"])
    # the set-point case is the cost's experiment: its J is the cost of the gains
    for k, g in eng["controllers"].items():
        assert eng["setpoint"][k]["J"] == pytest.approx(prob.cost(np.asarray(g)), rel=1e-9)
        assert eng["parts"][k]["J"] == pytest.approx(eng["setpoint"][k]["J"], rel=1e-12)
    assert len(eng["setpoint"]["Optimum"]["t"]) <= 801 and len(eng["load1"]["Optimum"]["metrics"]) == 2
    r1 = eng["r1"]["Paper CA"]  # a step on r1 alone: the simulation with set-points (1, 0), thinned
    sim = Problem("WW", step=prob.step, setpoints=[1.0, 0.0], backend="vm").simulate(paper.gains("WW", "ca"))
    k = round(r1["t"][1] / prob.step)
    assert np.array_equal(np.asarray(r1["y"]), sim.y[:, ::k]) and np.array_equal(np.asarray(r1["u"]), sim.u[:, ::k])
    assert (res / ENGINEERING_FILE).exists()
