"""The work estimate and the documented limits of the sampled loop (toolkit.loop.limits)."""

import warnings

import numpy as np
import pytest

import toolkit
from toolkit.codegen import compile as compile_mod
from toolkit.loop.graph import SampledLoop
from toolkit.loop.limits import (COARSE_STEP_LIMIT, MAX_BLOCK_OPS, MAX_COMPILE_SECONDS, MAX_HISTORY, MAX_STEPS,
                                 NOTICE_SECONDS, LimitError, LimitWarning, check_work, estimate_work, option)
from toolkit.plants.model import Element, Plant


def _plant(n, delay=1.0, lag=10.0, horizon=100.0):
    rows = tuple(tuple(Element.from_lags(2.0 if i == j else 0.1, [lag], [], delay) for j in range(n))
                 for i in range(n))
    return Plant(rows, name=f"p{n}", horizon=horizon)


@pytest.mark.slow
@pytest.mark.parametrize("key, h", [("WB", 0.05), ("OR", 0.01), ("OLMR", 0.05), ("A1", 0.1)])
def test_estimate_matches_the_graph(key, h):
    """Steps, history and block are the graph's own; the block's size within 30 % of CasADi's count."""
    plant = toolkit.load_plant(key)
    loop = SampledLoop(plant, h, plant.horizon)
    w = estimate_work(plant, h, plant.horizon)
    assert round(w.steps) == loop.N and w.elements == len(loop.elements)
    assert w.history == sum(loop.history) and w.block >= loop.L - 1
    assert w.block_ops == pytest.approx(loop.block_function().n_instructions(), rel=0.3)


def test_paper_plants_at_their_default_steps_pass_without_notice():
    for key in toolkit.PAPER_PLANTS:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            toolkit.Problem(key)


@pytest.mark.parametrize("kw, needle", [
    (dict(step=1e-9), f"limit MAX_STEPS = {MAX_STEPS}"),
    (dict(horizon=1e12), "set by the cap of 20000 steps"),
    (dict(step=2.0), "shortest delay 1"),
    (dict(step=1.0, horizon=1e6), "limit MAX_COMPILE_SECONDS"),
])
def test_wood_berry_beyond_a_limit_is_refused_in_one_line(kw, needle):
    with pytest.raises(LimitError, match=needle) as e:
        toolkit.Problem("WB", **kw)
    assert "\n" not in str(e.value) and "\x00" not in str(e.value)


def test_the_vm_has_no_compile_limit():
    with pytest.warns(LimitWarning, match="J may be off"):  # a step of the shortest delay
        p = toolkit.Problem("WB", step=1.0, horizon=1e6, backend="vm")
    assert p.work.steps == 1e6 and p.work.compile_seconds > 600


def test_the_notice_models_the_kernels_not_casadis_chain():
    """The kernels' C does not grow with the steps; CasADi's C of the chain does (and still sets the refusal)."""
    ty = toolkit.load_plant("TY")
    short, long_ = estimate_work(ty, 0.05, ty.horizon), estimate_work(ty, 0.02, ty.horizon)
    assert short.kernel_seconds == long_.kernel_seconds < 10
    assert long_.compile_seconds > 4 * short.compile_seconds
    assert NOTICE_SECONDS < long_.build_seconds + long_.compile_seconds < MAX_COMPILE_SECONDS
    assert check_work(ty, 0.02, ty.horizon, compiled=True)[1] == []
    # a plant that builds long: the notice names both compiled functions
    _, notices = check_work(_plant(18, delay=4.0, horizon=10.0), 0.05, 10.0, compiled=True)
    assert len(notices) == 1 and "building and compiling the cost and its gradient will take about" in notices[0]


@pytest.mark.slow
def test_history_and_block_limits():
    far = Plant(((Element.from_lags(1.0, [5.0], [], 1e12), Element(0.5, delay=1.0)),
                 (Element(0.5, delay=1.0), Element.from_lags(1.0, [5.0], [], 1.0))), name="far", horizon=100.0)
    with pytest.raises(LimitError, match=f"limit MAX_HISTORY = {MAX_HISTORY}.*longer than the horizon"):
        toolkit.Problem(far)
    with pytest.raises(LimitError, match="3600 elements.*MAX_BLOCK_OPS"):
        toolkit.Problem(_plant(60, delay=5.0), backend="vm")
    assert estimate_work(_plant(60, delay=5.0), 0.05, 100.0).block_ops > MAX_BLOCK_OPS


def test_coarse_step_notice_and_limit():
    with pytest.warns(LimitWarning, match="J may be off"):
        toolkit.Problem("WB", step=0.7, backend="vm")
    _, notices = check_work(toolkit.load_plant("WB"), COARSE_STEP_LIMIT * 1.0, 100.0, compiled=False)
    assert notices  # at the limit: a notice, not a refusal


def test_messages_spell_options_for_their_caller(tmp_path):
    f = tmp_path / "nohorizon.toml"
    f.write_text("gain = [[1.0]]\nlags = [[5.0]]\ndelay = [[1.0]]\n")
    with pytest.raises(LimitError) as e:
        toolkit.Problem(str(f))
    assert str(e.value).endswith("pass horizon=")
    assert e.value.spelled({"horizon": "--horizon"}).endswith("pass --horizon")
    assert LimitError(f"try {option('backend_vm')}").spelled({}) == "try backend_vm"


@pytest.mark.slow
def test_long_compile_says_so_while_it_runs(tmp_path, monkeypatch, capfd):
    cc = compile_mod.find_compiler()
    if cc is None:
        pytest.skip("no C compiler")
    slow = tmp_path / "slowcc"
    slow.write_text(f"#!/bin/sh\nsleep 0.6\nexec {cc} \"$@\"\n")
    slow.chmod(0o755)
    monkeypatch.setattr(compile_mod, "NOTICE_AFTER", 0.2)
    import casadi as ca
    x = ca.SX.sym("x")
    f = ca.Function("f_notice", [x], [x * 3.0])
    (g,), how = compile_mod.compile_functions([f], cache=tmp_path / "cache", compiler=str(slow))
    err = capfd.readouterr().err
    assert how == "compiled" and float(g(2.0)) == 6.0
    assert "note: compiling the generated C" in err and "note: compiled in" in err
    # a cache hit never compiles and says nothing
    compile_mod.compile_functions([f], cache=tmp_path / "cache", compiler=str(slow))
    assert capfd.readouterr().err == ""


def test_weights_setpoints_workers_are_checked():
    for kw in (dict(weights=(1.0,)), dict(setpoints=[np.nan, 1.0]), dict(workers=-1), dict(step="x"),
               dict(horizon=10**400)):
        with pytest.raises(ValueError):
            toolkit.Problem("WB", backend="vm", **kw)


def test_readme_lists_the_limits_of_the_code():
    import re
    from pathlib import Path

    from toolkit.loop import limits
    from toolkit.plants import files, model
    text = (Path(__file__).resolve().parents[2] / "README.md").read_text()
    section = text[text.index("## Limits"):]
    section = section[:section.index("\n## ")]
    rows = {m[1]: line for line in section.splitlines() if line.startswith("|")
            for m in [re.search(r"\(`([\w.]+)`", line)] if m}

    def fmt(v):
        return f"{v:,}".replace(",", " ") if isinstance(v, int) else f"{v:g}"

    for mod, name in [(limits, "MAX_STEPS"), (limits, "MAX_HISTORY"), (limits, "MAX_BLOCK_OPS"),
                      (limits, "MAX_COMPILE_SECONDS"), (limits, "NOTICE_SECONDS"), (limits, "COARSE_STEP_LIMIT"),
                      (limits, "COARSE_STEP_NOTICE"), (model, "MAX_ORDER")]:
        assert f"| {fmt(getattr(mod, name))}" in rows[name], (name, rows[name])
    assert f"| {model.MAX_PLANT_SIZE} |" in rows["toolkit.plants.model.MAX_PLANT_SIZE"]
    assert f"| {files.MAX_FILE_BYTES // 2**20} MB |" in rows["toolkit.plants.files.MAX_FILE_BYTES"]


# ------------------------------------------------------------------ the Python API, generated input
from hypothesis import HealthCheck, given, settings, strategies as st  # noqa: E402

_ANY = st.one_of(st.none(), st.booleans(), st.integers(-10, 10), st.sampled_from([10**400, -10**400, 2**63]),
                 st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=5),
                 st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=3),
                 st.dictionaries(st.text(max_size=2), st.integers(), max_size=1))
_POSITIVE = st.one_of(st.floats(1e-3, 1e3), st.sampled_from([1e-300, 1e-9, 1e9, 1e300]))


@settings(max_examples=150, deadline=None, suppress_health_check=list(HealthCheck))
@given(plant=st.sampled_from(["WB", "OR", "OLMR"]),
       kw=st.fixed_dictionaries({}, optional={"step": st.one_of(_POSITIVE, _ANY), "horizon": st.one_of(_POSITIVE, _ANY),
                                              "weights": _ANY, "setpoints": _ANY, "pairing": _ANY,
                                              "derivative_filter": _ANY, "workers": _ANY, "backend": _ANY}))
def test_problem_arguments_property(plant, kw):
    """A one-line ValueError (the API's spelling) or a Problem within every limit; nothing is built."""
    try:
        p = toolkit.Problem(plant, **kw)
    except ValueError as e:
        assert "\n" not in str(e) and "--" not in str(e) and "\x00" not in str(e), repr(e)
        return
    except LimitWarning:
        return
    w = p.work
    assert w.steps <= MAX_STEPS and w.history <= MAX_HISTORY and w.block_ops <= MAX_BLOCK_OPS
    assert p.step <= p.horizon and np.all(np.isfinite(p.weights)) and np.all(np.isfinite(p.setpoints))
