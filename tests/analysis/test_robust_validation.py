"""Validation of fixed gains on held-out Latin-hypercube models (toolkit.validate_robust)."""

import json
import math

import numpy as np
import pytest

import toolkit
from toolkit.cli.commands import main
from toolkit.plants.model_set import ModelSet

#: The paper's CA gains on Wood-Berry (stable on the nominal plant, unstable on some +-20 % models).
WB_CA = np.array([0.273853, 0.001801, 0.25349, -0.25855, -0.01177, -0.5521])


@pytest.fixture(scope="module")
def wb():
    return toolkit.Problem("WB", backend="vm")


@pytest.fixture(scope="module")
def wb_validation(wb):
    return toolkit.validate_robust(wb, WB_CA, 0.2, n=12, seed=5)


@pytest.mark.slow
def test_counts_and_convention(wb_validation):
    v = wb_validation
    assert v["drawn"] == 12 and v["evaluated"] + v["excluded"] == 12
    assert len(v["J"]) == len(v["stable"]) == len(v["model_index"]) == v["evaluated"]
    J, st = np.array(v["J"]), np.array(v["stable"])
    assert v["unstable"] == int(np.sum(~st))
    # worst and median over the stable models only; the worst over all includes the unstable ones
    assert v["worst_J"] == pytest.approx(J[st].max()) and v["median_J"] == pytest.approx(np.median(J[st]))
    assert v["worst_J_all"] >= v["worst_J"]
    assert v["worst_model"]["J"] == v["worst_J"]
    assert v["stable_on_all"] is (v["unstable"] == 0)
    assert v["nominal_J"] == pytest.approx(14.6462, abs=1e-3)
    json.dumps(v)  # JSON-ready as it is


@pytest.mark.slow
def test_same_sample_as_model_set_and_cost_equals_problem(wb, wb_validation):
    """The sample is ModelSet.box(lhs, seed); a model's J is that model's Problem cost."""
    v = wb_validation
    ms = ModelSet.box("WB", 0.2, sample="lhs", n=12, seed=5)
    assert v["excluded"] == len(ms.excluded) and v["evaluated"] == len(ms) - 1
    k = v["worst_model"]["index"]
    model = next(p for p in ms.plants[1:] if p.name.endswith(f" model {k}"))
    factors = ms.factors[ms.plants.index(model)]
    assert v["worst_model"]["factors"] == {f"{i + 1},{j + 1},{kind}": f for (i, j, kind), f in factors.items()}
    J = toolkit.Problem(model, step=wb.step, backend="vm").cost(WB_CA)
    assert v["worst_J"] == pytest.approx(J, rel=1e-9)
    st = toolkit.is_stable(toolkit.Problem(model, step=wb.step, backend="vm"), WB_CA)
    assert st


@pytest.mark.slow
def test_finds_unstable_models_and_is_reproducible(wb):
    a = toolkit.validate_robust(wb, WB_CA, 0.2, n=30, seed=3)
    b = toolkit.validate_robust(wb, WB_CA, 0.2, n=30, seed=3)
    assert a["J"] == b["J"] and a["stable"] == b["stable"]
    assert a["unstable"] > 0                      # the nominal optimum is not robust at +-20 %
    small = toolkit.validate_robust(wb, WB_CA, 0.02, n=10, seed=3)
    assert small["unstable"] == 0 and small["worst_J"] < 1.1 * small["nominal_J"]


@pytest.mark.slow
def test_tuning_seed_refused(wb):
    rp = toolkit.RobustProblem(ModelSet.box("WB", 0.2, sample="corners", n=2, seed=4), backend="vm")
    with pytest.raises(ValueError, match="seed 4 is a seed the tuning used"):
        toolkit.validate_robust(rp, WB_CA, n=3, seed=4)
    with pytest.raises(ValueError, match="seed 7 is a seed the tuning used"):
        toolkit.validate_robust(wb, WB_CA, n=3, seed=7, tuning_seeds=(0, 7))
    with pytest.raises(ValueError, match="relative size"):
        toolkit.validate_robust(wb, WB_CA, 1.5, n=3)
    with pytest.raises(ValueError, match="expected 6 gains"):
        toolkit.validate_robust(wb, WB_CA[:3], n=3)


@pytest.mark.slow
def test_decay_counts_unsettled_models(wb):
    # the paper's WB optimum has a mode slower than the horizon (the README): every stable model as well
    v = toolkit.validate_robust(wb, WB_CA, 0.02, n=3, seed=2, decay=1 / wb.horizon)
    assert v["unsettled"] == v["evaluated"] - v["unstable"] == 3


@pytest.mark.slow
def test_cli_analyze_robust_json(capsys):
    argv = ["analyze", "--plant", "WB", "--gains", ",".join(map(str, WB_CA)), "--robust", "0.2",
            "--samples", "4", "--seed", "3", "--perturb", "gain,delay", "--backend", "vm", "--json"]
    assert main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    v = out["validation"]
    assert {"unstable", "worst_J", "median_J", "worst_model", "excluded", "seed"} <= set(v)
    assert v["drawn"] == 4 and v["seed"] == 3 and v["perturb"] == ["gain", "delay"]
    assert math.isnan(out["J_worst_20pct"]) and out["worst_case_corners"] == 0   # no corner worst case
    assert main(argv[:-1]) == 0
    assert "held-out models: 4 drawn" in capsys.readouterr().out


@pytest.mark.parametrize("extra, msg", [
    (["--robust", "1.2"], "relative size in (0, 1)"),
    (["--robust", "0.2", "--perturb", "gain,nope"], "unknown perturbation 'nope'"),
    (["--seed", "3"], "--seed needs --robust"),
    (["--robust", "0.2", "--all-corners"], "exclude each other"),
])
def test_cli_analyze_robust_bad_input(capsys, extra, msg):
    assert main(["analyze", "--plant", "WB", "--gains", ",".join(map(str, WB_CA)), *extra]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and msg in err[0]
