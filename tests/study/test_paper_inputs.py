"""The reproduce study's report-inputs phase: fidelity, RGA and step responses, stored and resumed."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from toolkit import Problem, load_plant
from toolkit.plants import paper
from toolkit.study import load_results, read_unit
from toolkit.study.paper_inputs import INPUTS_FILE, drawn_controllers, read_paper_inputs, run_paper_inputs
from toolkit.study.responses import RESPONSES_FILE, read_response


@pytest.mark.slow
def test_phase_stores_what_the_report_reads(tiny_results, tmp_path):
    res = tmp_path / "res"
    shutil.copytree(tiny_results, res)
    first = run_paper_inputs(res)
    drawn = drawn_controllers(load_results(res))
    assert len(drawn) == 2 + 1  # GA, CA best runs and the polished optimum; not the paper's sets
    assert first["computed"] == first["units"] == 2 + len(drawn)  # RGA, fidelity, responses
    step, horizon = drawn[0][2], drawn[0][3]
    prob = Problem("WW", step=step)
    fid, rga = read_paper_inputs(res, ["WW"], {"WW": step}, {"WW": horizon})
    assert fid == {"WW": {a: float(prob.cost(paper.gains("WW", a))) for a in paper.ALGORITHMS}}
    assert rga == {"WW": np.asarray(load_plant("WW").rga(), float).tolist()}
    for _, p, st, hz, g in drawn:  # the stored trajectory is the simulation, bit for bit
        r, sim = read_response(res, p, st, hz, g), prob.simulate(np.asarray(g))
        assert np.array_equal(r["t"], sim.t) and np.array_equal(r["y"], sim.y) and np.array_equal(r["u"], sim.u)
        assert np.array_equal(r["setpoints"], prob.setpoints) and r["horizon"] == prob.horizon
    assert not list(res.glob(".*.tmp"))
    # resumed: nothing computed, the files untouched
    mtimes = [(res / f).stat().st_mtime_ns for f in (INPUTS_FILE, RESPONSES_FILE)]
    again = run_paper_inputs(res)
    assert again["computed"] == 0
    assert [(res / f).stat().st_mtime_ns for f in (INPUTS_FILE, RESPONSES_FILE)] == mtimes
    assert run_paper_inputs(res, fresh=True)["computed"] == first["computed"]
    assert len(read_unit(res / RESPONSES_FILE)["entries"]) == len(drawn)


def test_missing_store_says_run_again(tmp_path):
    with pytest.raises(FileNotFoundError, match="run the study again"):
        read_paper_inputs(tmp_path, ["WB"], {"WB": 1.0}, {"WB": 100.0})
    with pytest.raises(FileNotFoundError, match="run the study again"):
        read_response(tmp_path, "WW", 1.0, 100.0, [0.0] * 6)
