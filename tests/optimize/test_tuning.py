import json

import numpy as np
import pytest

import toolkit
from toolkit.cli.commands import main
from toolkit.optimize.tuning import TuneResult, tune


@pytest.fixture(scope="module")
def wb_problem():
    return toolkit.Problem("WB")


@pytest.mark.slow
def test_tune_polish_lowers_and_is_reproducible(wb_problem):
    a = tune(wb_problem, "ca", seed=3, budget=400)
    b = tune(wb_problem, "ca", seed=3, budget=400)
    assert isinstance(a, TuneResult)
    np.testing.assert_array_equal(a.x_ea, b.x_ea)
    assert a.fun_ea == b.fun_ea and a.fun == b.fun
    assert a.nfev <= 400 and a.fun <= a.fun_ea and a.polish is not None
    assert a.stable and a.history[-1, 0] == a.nfev
    assert wb_problem.cost(a.x) == pytest.approx(a.fun, rel=1e-12)


def test_tune_without_polish_keeps_the_optimizer_point(wb_problem):
    r = tune(wb_problem, "de", seed=1, budget=600, polish=False, stability="ignore")
    np.testing.assert_array_equal(r.x, r.x_ea)
    assert r.fun == r.fun_ea and r.polish is None and not r.improved and r.guard is None


def test_tune_cli_json(capsys):
    assert main(["tune", "--plant", "WB", "--algorithm", "es", "--budget", "200", "--seed", "1", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert {"gains", "J", "polished_gains", "J_polished", "nfev", "status", "seed"} <= set(out)
    assert out["seed"] == 1 and out["status"] == "not polished" and out["paper_mean"] > 14


@pytest.mark.parametrize("kw, msg", [(dict(method="pso"), "unknown algorithm"), (dict(budget=0), "budget"),
                                     (dict(stability="maybe"), "stability")])
def test_tune_bad_input(wb_problem, kw, msg):
    args = dict(method="ga", budget=100) | kw
    with pytest.raises(ValueError, match=msg):
        tune(wb_problem, args.pop("method"), **args)


def test_tune_checks_polish_options_before_the_optimizer(wb_problem, monkeypatch):
    from toolkit import optimize

    def never(*a, **k):
        raise AssertionError("the optimizer ran before the polish options were checked")
    monkeypatch.setitem(optimize.OPTIMIZERS, "ga", never)
    with pytest.raises(ValueError, match="unknown Ipopt option 'tool'"):
        tune(wb_problem, "ga", budget=100, polish_options={"tool": 1e-8})
    with pytest.raises(ValueError, match="'nope' is not a valid setting"):
        tune(wb_problem, "ga", budget=100, polish_options={"linear_solver": "nope"})


@pytest.mark.slow
@pytest.mark.parametrize("argv, msg", [
    (["--polish", "--linear-solver", "nope"], "'nope' is not a valid setting"),
    (["--polish", "--ipopt", "acceptable_toll=1e-6"], "unknown Ipopt option 'acceptable_toll'"),
    (["--polish", "--ipopt", "acceptable_tol"], "--ipopt expects NAME=VALUE"),
    (["--linear-solver", "mumps"], "add --polish"),
])
def test_tune_cli_bad_ipopt_options_one_line_exit_2(argv, msg):
    import subprocess
    import sys
    proc = subprocess.run([sys.executable, "-m", "toolkit", "tune", "--plant", "WB", "--algorithm", "ga",
                           "--budget", "100", *argv], capture_output=True, text=True, timeout=120)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1 and msg in lines[0], proc.stderr


@pytest.mark.slow
def test_tune_cli_polish_options_reach_the_polish(capsys):
    assert main(["tune", "--plant", "WB", "--algorithm", "ca", "--budget", "200", "--polish",
                 "--linear-solver", "mumps", "--ipopt", "max_iter=3", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["iterations"] <= 3 and out["linear_solver"].lower().startswith("mumps")


# ---------------------------------------------------------------------- a start point, a set of models
@pytest.mark.parametrize("method", ["ga", "es", "ca", "de", "cmaes"])
def test_every_optimizer_takes_a_start(method):
    # a sphere in the paper's box: the start is its minimum; the GA, ES, CA and DE evaluate it in
    # their first generation (DE to rounding: scipy maps it to its unit cube and back), CMA-ES
    # centres its first generation on it
    from toolkit.optimize import OPTIMIZERS
    c = np.array([1.5, -2.0, 0.25, 3.0, -0.5, 4.0])
    first = []

    def fun(X):
        X = np.atleast_2d(X)
        if not first:
            first.append(X.copy())
        return np.sum((X - c) ** 2, axis=1)
    bounds = (np.full(6, -6.0), np.full(6, 6.0))
    r = OPTIMIZERS[method](fun, bounds, budget=200, seed=0, x0=c)
    if method == "cmaes":
        assert np.all(np.abs(first[0].mean(axis=0) - c) < 2.5)
        assert r.fun < OPTIMIZERS[method](fun, bounds, budget=200, seed=0).fun
    else:
        assert np.min(np.abs(first[0] - c).max(axis=1)) <= 1e-12 and r.fun <= 1e-24


def test_tune_from_a_start_point(wb_problem):
    x0 = np.array(toolkit.plants.paper.GAINS["WB"]["ca"])
    a = tune(wb_problem, "ga", budget=100, seed=2, polish=False, x0=x0)
    b = tune(wb_problem, "ga", budget=100, seed=2, polish=False, x0=x0)
    np.testing.assert_array_equal(a.x0, x0)
    assert a.fun == b.fun and a.fun_ea <= wb_problem.cost(x0)   # the (stable) start is in the population
    plain = tune(wb_problem, "ga", budget=100, seed=2, polish=False)
    assert plain.x0 is None and plain.nominal is None and "models" not in plain


@pytest.mark.parametrize("x0, msg", [([0.1, 0.2], "expected 6 gains"), ([np.nan] * 6, "finite"),
                                     ([7.0, 0, 0, 0, 0, 0], "outside the box: gain 1 is 7"),
                                     ("nominal", "needs a RobustProblem"), ("best", "gains or 'nominal'")])
def test_tune_refuses_a_bad_start(wb_problem, x0, msg):
    with pytest.raises(ValueError, match=msg):
        tune(wb_problem, "ga", budget=100, x0=x0)


def test_tune_refuses_a_start_for_an_optimizer_without_one(wb_problem, monkeypatch):
    from toolkit import optimize

    def startless(fun, bounds, *, budget, seed, callback=None):
        raise AssertionError("must not run")
    monkeypatch.setitem(optimize.OPTIMIZERS, "ga", startless)
    with pytest.raises(ValueError, match="takes no start point"):
        tune(wb_problem, "ga", budget=100, x0=np.zeros(6))


@pytest.fixture(scope="module")
def wb_robust():
    from toolkit.plants.model_set import perturbed
    wb = toolkit.load_plant("WB")
    models = [perturbed(wb, {(0, 0, "gain"): 1.2, (1, 0, "delay"): 1.2, (0, 1, "gain"): 0.8}),
              perturbed(wb, {(1, 1, "gain"): 0.8, (0, 1, "delay"): 0.8, (1, 0, "gain"): 1.2})]
    return toolkit.RobustProblem(toolkit.ModelSet.from_plants(wb, models))


@pytest.mark.slow
def test_robust_tune_from_the_nominal_optimum(wb_robust):
    rp = wb_robust
    r = tune(rp, "cmaes", budget=150, seed=0, x0="nominal")
    assert isinstance(r.nominal, TuneResult) and "models" not in r.nominal
    np.testing.assert_array_equal(r.x0, r.nominal.x)
    assert r.nominal.fun == pytest.approx(14.6405, rel=1e-4)      # WB's nominal optimum
    assert r.models == rp.K == 3 and r.excluded == 0 and r.aggregate == "max"
    np.testing.assert_array_equal(r.model_J, rp.model_costs(r.x))
    assert r.worst_model == int(np.argmax(r.model_J)) and r.worst_J == r.fun == rp.cost(r.x)
    assert r.worst_model_label == rp.models.model_label(r.worst_model)
    assert r.fun_nominal == r.model_J[0] > r.nominal.fun          # robustness costs nominal J
    assert r.stable and r.worst_J < rp.cost(r.nominal.x)            # and buys the worst case
    assert r.polish.active and r.improved
    assert r.wall_time["nominal"] > 0 and r.wall_time["total"] >= r.wall_time["nominal"] + r.wall_time["ea"]


def test_robust_tune_mean_without_polish(wb_robust):
    from toolkit import RobustProblem
    rm = RobustProblem(wb_robust.models, aggregate="mean")
    r = tune(rm, "de", budget=300, seed=1, polish=False, stability="ignore")
    assert r.aggregate == "mean" and r.fun == pytest.approx(r.model_J.mean(), rel=1e-15)
