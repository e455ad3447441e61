"""The public face: every name in ``toolkit.__all__`` is importable from ``toolkit`` and documented."""

import inspect
import re

import pytest

import toolkit

#: Names that are data (constants, mappings), not callables: documented where they are defined.
DATA = {name for name in toolkit.__all__ if not callable(getattr(toolkit, name))}


def _callables():
    return [n for n in toolkit.__all__ if n not in DATA]


def test_all_names_exist_and_are_unique():
    assert len(set(toolkit.__all__)) == len(toolkit.__all__)
    for name in toolkit.__all__:
        assert hasattr(toolkit, name), name


@pytest.mark.parametrize("name", _callables())
def test_public_callable_has_numpydoc_docstring(name):
    obj = getattr(toolkit, name)
    doc = inspect.getdoc(obj) or ""
    assert doc.strip(), f"toolkit.{name} has no docstring"
    if inspect.isclass(obj) and issubclass(obj, Exception):
        return
    if inspect.isclass(obj):
        # a class documents its fields (Attributes) or its constructor (Parameters)
        assert re.search(r"^(Attributes|Parameters)\n-{3,}", doc, re.M), f"toolkit.{name}: no Attributes/Parameters"
        return
    if inspect.signature(obj).parameters:
        assert re.search(r"^Parameters\n-{3,}", doc, re.M), f"toolkit.{name}: no Parameters section"
    assert re.search(r"^Returns\n-{3,}", doc, re.M), f"toolkit.{name}: no Returns section"


@pytest.mark.parametrize("name", _callables())
def test_documented_parameters_exist(name):
    """Every parameter of a public function appears in its docstring."""
    obj = getattr(toolkit, name)
    if inspect.isclass(obj):
        return
    doc = inspect.getdoc(obj) or ""
    for p in inspect.signature(obj).parameters.values():
        if p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD):
            continue
        assert re.search(rf"\b{p.name}\b", doc), f"toolkit.{name}: parameter {p.name!r} is not documented"


def test_no_private_name_is_public():
    assert [n for n in toolkit.__all__ if n.startswith("_")] == []


#: The engineering metrics, frequency responses and statistics made public (issue 27): each has an
#: Examples section, run here as a doctest.
ANALYSIS = ["cost_parts", "step_metrics", "input_disturbance", "disturbance_plant", "load_problem",
            "load_response", "frequency_response", "distribution", "best_known", "success_rate", "holm",
            "mann_whitney", "pairwise_tests", "best_by_median", "most_effective", "plant_statistics",
            "study_statistics", "best_at", "evaluations_to", "convergence_speed"]


def test_the_analysis_functions_are_public():
    import toolkit.analysis
    for name in ANALYSIS:
        assert name in toolkit.__all__ and name in toolkit.analysis.__all__, name
        assert getattr(toolkit, name) is getattr(toolkit.analysis, name), name


@pytest.mark.parametrize("name", ANALYSIS)
def test_analysis_examples_run(name):
    import doctest
    obj = getattr(toolkit, name)
    doc = inspect.getdoc(obj) or ""
    assert re.search(r"^Examples\n-{3,}", doc, re.M), f"toolkit.{name}: no Examples section"
    assert re.search(r"^Raises\n-{3,}", doc, re.M), f"toolkit.{name}: no Raises section"
    tests = doctest.DocTestFinder().find(obj, name, globs={})
    assert tests and tests[0].examples, name
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS)
    for t in tests:
        runner.run(t)
    res = runner.summarize(verbose=False)
    assert res.attempted > 0 and res.failed == 0, f"toolkit.{name}: {res.failed} example(s) failed"


def test_wb_paper_gains_match_the_report():
    """The public functions on WB with the paper's CA gains give what the report's engineering
    tables print for "Paper CA" (metrics.tex, costparts.tex, frequency.tex of the quick study)."""
    from toolkit.plants import paper
    g = paper.gains("WB", "ca")
    p = toolkit.Problem("WB", backend="vm")
    sim = p.simulate(g)
    m1, m2 = toolkit.step_metrics(sim.t, sim.y, sim.u, sim.r)
    # OS (%), t_s, IAE, max|u|, TV(u) of loops 1 and 2, as printed
    assert [f"{m1['overshoot_pct']:.1f}", f"{m1['settling_time']:.1f}", f"{m1['iae']:.2f}", f"{m1['peak_u']:.3f}",
            f"{m1['tv_u']:.2f}"] == ["12.5", "33.6", "4.78", "0.276", "1.73"]
    assert [f"{m2['overshoot_pct']:.1f}", f"{m2['settling_time']:.1f}", f"{m2['iae']:.2f}", f"{m2['peak_u']:.3f}",
            f"{m2['tv_u']:.2f}"] == ["10.2", "33.6", "5.53", "0.293", "4.22"]
    c = toolkit.cost_parts(p, g, sim)
    assert [f"{c['J']:.5f}", f"{c['J_ss']:.5f}", f"{100 * c['ss_share']:.1f}", f"{c['J_ctrl']:.5f}",
            f"{c['dJ_dT']:.4f}", f"{c['elasticity']:.3f}"] == ["14.64624", "0.25334", "1.7", "14.39290", "0.0060",
                                                                "0.041"]
    f = toolkit.frequency_response(toolkit.load_plant("WB"), g)
    assert [f"{f['Ms_db']:.2f}", f"{f['w_Ms']:.3f}", f"{f['Mt_db']:.2f}", f"{f['w_Mt']:.3f}",
            f"{f['min_det']:.3f}"] == ["14.43", "3.146", "13.36", "3.146", "0.187"]
    # the statistics on the paper's Table III means: CA's mean is the lowest on WB, and the
    # distribution and a rank test of two samples agree with the arithmetic done by hand
    d = toolkit.distribution([paper.j_mean("WB", a) for a in paper.ALGORITHMS])
    assert d["min"] == paper.j_mean("WB", "ca") and d["n"] == 3
    mw = toolkit.mann_whitney([1.0, 1.1, 1.2], [2.0, 2.1, 2.2])
    assert mw["U"] == 0.0 and mw["p"] == pytest.approx(0.1) and mw["lower"] == "x"


def test_optimizers_share_one_signature():
    for name, f in toolkit.OPTIMIZERS.items():
        params = inspect.signature(f).parameters
        assert list(params)[:2] == ["fun", "bounds"], name
        for kw in ("budget", "seed", "callback"):
            assert params[kw].kind is inspect.Parameter.KEYWORD_ONLY, (name, kw)
    assert toolkit.PAPER_ALGORITHMS == ("ga", "es", "ca")


@pytest.mark.slow
def test_import_is_light():
    """``import toolkit`` needs no report, CLI, plotting or cluster machinery."""
    import subprocess
    import sys
    code = ("import sys, toolkit; bad = [m for m in ('matplotlib', 'cma', 'toolkit.report', 'toolkit.cli', "
            "'distributed') if m in sys.modules]; print(','.join(bad))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""


SCRIPT = """
import numpy as np
import toolkit

p = toolkit.Problem(toolkit.load_plant("WB"))
for name in ("ga", "es", "ca", "de", "cmaes"):
    opt = getattr(toolkit, name)
    budget = 4000 if name == "de" else 2000   # DE's population of 90 needs more generations
    res = opt(toolkit.StableCost(p), p.bounds, budget=budget, seed=1)
    pol = toolkit.polish(p, res.x, require_stable=True, max_iter=30)
    x = pol.x if pol.fun <= p.cost(res.x) else res.x
    a = toolkit.analyze(p, x, n=2)
    print(name, res.nfev, float(p.cost(res.x)), float(pol.fun), a.stable, a.Lcm_db)
t = toolkit.tune(p, "ca", budget=2000, seed=1)
print("tune", t.fun <= t.fun_ea, t.stable)
"""


@pytest.mark.slow
def test_a_fresh_script_with_public_names_only(tmp_path):
    """The issue's acceptance script: tune WB with every optimizer, polish, analyze -- public names only."""
    import subprocess
    import sys
    assert "toolkit._" not in SCRIPT and "toolkit.optimize" not in SCRIPT
    path = tmp_path / "script.py"
    path.write_text(SCRIPT)
    out = subprocess.run([sys.executable, str(path)], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    rows = [line.split() for line in out.stdout.splitlines()]
    assert [r[0] for r in rows] == ["ga", "es", "ca", "de", "cmaes", "tune"]
    for r in rows[:5]:
        assert int(r[1]) <= 4000 and float(r[3]) <= float(r[2]) and r[4] == "True"
    assert rows[5][1:] == ["True", "True"]
