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


def test_optimizers_share_one_signature():
    for name, f in toolkit.OPTIMIZERS.items():
        params = inspect.signature(f).parameters
        assert list(params)[:2] == ["fun", "bounds"], name
        for kw in ("budget", "seed", "callback"):
            assert params[kw].kind is inspect.Parameter.KEYWORD_ONLY, (name, kw)
    assert toolkit.PAPER_ALGORITHMS == ("ga", "es", "ca")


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
