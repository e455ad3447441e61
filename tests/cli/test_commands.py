import json
import subprocess
import sys
from pathlib import Path

import pytest

import toolkit
from toolkit.cli.commands import main

CA_WB = "0.273853,0.001801,0.25349,-0.25855,-0.01177,-0.5521"


def test_cost_json(capsys):
    assert main(["cost", "--plant", "WB", "--gains", CA_WB, "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert {"J", "itse", "isco", "horizon", "step"} <= set(out)
    assert out["horizon"] == 100 and len(out["itse"]) == 2
    assert out["J"] == pytest.approx(sum(out["itse"]) + sum(out["isco"]))


def test_cost_text_and_negative_first_gain(capsys):
    assert main(["cost", "--plant", "vinante-luyben", "--gains",
                 "-1.21045,-0.15963,-0.41414,1.648765,0.16293,0.572449"]) == 0
    assert "J = 34.88" in capsys.readouterr().out


@pytest.mark.slow
@pytest.mark.parametrize("argv, msg", [
    (["cost", "--plant", "nope", "--gains", CA_WB], "unknown plant 'nope'"),
    (["cost", "--plant", "WB", "--gains", "1,2,3"], "expected 6 gains"),
    (["cost", "--plant", "WB", "--gains", "1,2,x,4,5,6"], "'x' is not a number"),
    (["cost", "--plant", "WB", "--gains", CA_WB, "--horizon", "-5"], "argument --horizon: expected a positive number"),
    (["cost", "--plant", "WB", "--gains", CA_WB, "--step", "0"], "argument --step: expected a positive number"),
    (["cost", "--plant", "WB"], "--gains"),
    (["analyze", "--plant", "OLMR", "--gains", "0,0,0,0,0,0,0,0,0", "--all-corners"], "262144 corners (limit 4096)"),
    (["cost", "--plant", "WB", "--gains", CA_WB, "--step", "1e-9"], "use a longer step (--step)"),
    (["frobnicate"], "invalid choice"),
    (["bench", "--robust", "--ipopt"], "--ipopt and --robust are separate benchmarks"),
    (["bench", "--breakdown", "--robust"], "--robust and --breakdown are separate benchmarks"),
    (["bench", "--robust", "--plants", "nope"], "unknown plant 'nope'"),
])
def test_bad_input_one_line_exit_2(argv, msg):
    proc = subprocess.run([sys.executable, "-m", "toolkit", *argv], capture_output=True, text=True)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and msg in lines[0] and "Traceback" not in proc.stderr


@pytest.mark.slow
def test_malformed_plant_file(tmp_path):
    f = tmp_path / "bad.toml"
    f.write_text("gain = [[1, 2], [3]]\n")
    proc = subprocess.run([sys.executable, "-m", "toolkit", "cost", "--plant", str(f), "--gains", CA_WB],
                          capture_output=True, text=True)
    assert proc.returncode == 2 and "bad.toml" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1


@pytest.mark.slow
def test_fidelity_and_convergence(capsys):
    assert main(["fidelity", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)["rows"]
    assert len(rows) == 12 and max(abs(r["rel_diff"]) for r in rows) < 0.015
    assert main(["convergence", "--plant", "OR"]) == 0
    assert "OR" in capsys.readouterr().out


def test_baseline_blt_reproduces_wood_berry(capsys):
    assert main(["baseline", "--plant", "WB", "--method", "blt", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["Kc"] == pytest.approx([0.375, -0.075], rel=0.02)
    assert out["tauI"] == pytest.approx([8.29, 23.6], rel=0.02)
    assert out["F"] > 1 and out["stable"]


def test_baseline_blt_olmr_prints_luybens_figures(capsys):
    assert main(["baseline", "--plant", "OLMR", "--method", "blt"]) == 0
    text = capsys.readouterr().out
    assert "(F = 2.1496," in text  # 2.15 to Luyben's rounding
    assert "published, Luyben (1986): F = 2.15, Kc = 1.51, -0.295, 2.63; tauI = 16.4, 18.0, 6.61 min" in text
    assert "UNVERIFIED" not in text


@pytest.mark.slow
def test_baseline_labels_unverified_plants_and_files(capsys, tmp_path):
    assert main(["baseline", "--plant", "TY", "--method", "zn", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["verified"] is False and out["checks"] == [] and "no public copy" in out["note"]
    assert main(["baseline", "--plant", "A1", "--method", "zn"]) == 0
    assert "UNVERIFIED plant data: no public copy" in capsys.readouterr().out
    # a plant file is checked data only while it equals its catalogue entry
    text = (Path(toolkit.__file__).parent / "plants" / "olmr.toml").read_text()
    f = tmp_path / "olmr.toml"
    f.write_text(text)
    assert main(["baseline", "--plant", str(f), "--method", "zn", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["verified"] is True and "published" in out
    assert "-2.36, -0.012]" in text
    f.write_text(text.replace("-2.36, -0.012]", "-2.36, -0.01]"))
    assert main(["baseline", "--plant", str(f), "--method", "zn", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert "verified" not in out and "published" not in out


def test_plants_lists_the_catalogue_with_its_verification(capsys):
    assert main(["plants", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    rows = {r["key"]: r for r in out["plants"]}
    assert list(rows) == toolkit.plant_names()
    for key, r in rows.items():
        v = toolkit.verification(key)
        assert r["verified"] == v.verified and r["checks"] == list(v.checks) and r["note"] == v.note
    assert [k for k, r in rows.items() if not r["verified"]] == ["TY", "A1"]
    assert rows["OLMR"]["shape"] == [3, 3] and rows["OLMR"]["checks"] == ["fingerprint"]
    assert set(out["checks"]) == {"table3", "fingerprint"}
    assert main(["plants"]) == 0
    lines = capsys.readouterr().out.splitlines()
    ty = next(line for line in lines if line.startswith("TY "))
    assert "UNVERIFIED: no public copy" in ty
    assert "verified (table3, fingerprint)" in next(line for line in lines if line.startswith("WB "))


def test_analyze_json(capsys):
    gains = "0.65208,0.241827,-0.01971,0.25331,0.144433,0.053634"
    assert main(["analyze", "--plant", "OR", "--gains", gains, "--samples", "3", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert {"stable", "spectral_radius", "Lcm_db", "margins", "J_worst_20pct"} <= set(out)
    assert out["stable"] is True and out["spectral_radius"] < 1 and len(out["margins"]) == 2
    assert out["J_worst_20pct"] >= out["J"] * 0.5
    assert out["J_worst_stable_20pct"] <= out["J_worst_20pct"]


# ---------------------------------------------------------------------- bad and borderline input
# Property tests: generated options and plant files, on the command line (main(argv) in-process)
# and through the Python API. Each answer is one line "error: ..." with exit 2, or a valid result:
# finite J for stabilizing gains (never NaN), notices as one-line "note: ..." only, within TIME_BOUND.

import contextlib  # noqa: E402
import io  # noqa: E402
import math  # noqa: E402
import re  # noqa: E402
import signal  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402

from hypothesis import HealthCheck, assume, example, given, settings, strategies as st  # noqa: E402

from toolkit.loop.limits import API_SPELLING, MAX_STEPS  # noqa: E402
from toolkit.plants.paper import GAINS  # noqa: E402

#: Seconds one command may take (a refusal takes well under one).
TIME_BOUND = 20
_API = re.compile("|".join(re.escape(v) for v in API_SPELLING.values()))
_EXTREME = [0.0, -0.0, -1.0, 1e-300, 1e-12, 1e-9, 1e-6, 1e-3, 0.5, 1.0, 2.0, 37.0, 1e6, 1e12, 1e300,
            math.inf, -math.inf, math.nan]


class _Timeout(Exception):
    pass


def _alarm(signum, frame):
    raise _Timeout(f"no answer within {TIME_BOUND} s")


def run_cli(argv):
    """``(status, stdout, stderr, seconds)`` of ``main(argv)`` in this process, stopped at TIME_BOUND."""
    out, err = io.StringIO(), io.StringIO()
    old = signal.signal(signal.SIGALRM, _alarm)
    signal.alarm(TIME_BOUND)
    t0 = time.perf_counter()
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                rc = main(argv)
            except SystemExit as e:
                rc = e.code
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)
    return rc, out.getvalue(), err.getvalue(), time.perf_counter() - t0


def _text(x) -> str:
    return repr(x) if isinstance(x, float) else str(x)


def assert_answer(argv, stable_gains=False):
    """One-line error and exit 2, or exit 0 with a result free of NaN (finite J for stabilizing gains)."""
    rc, out, err, seconds = run_cli(argv)
    assert "Traceback" not in err and seconds < TIME_BOUND, (argv, err)
    lines = err.strip().splitlines()
    if rc == 2:
        assert len(lines) == 1 and lines[0].startswith("error: "), (argv, err)
        assert not _API.search(lines[0]), f"the Python API's spelling on the command line: {lines[0]}"
        return None
    assert rc == 0, (argv, rc, err)
    assert all(line.startswith("note: ") for line in lines), (argv, err)
    payload = json.loads(out)
    for key in ("J", "J_polished", "J_worst_20pct"):
        if key in payload:
            assert not math.isnan(payload[key]), (argv, payload[key])
            if stable_gains and key == "J":
                assert math.isfinite(payload[key]), (argv, payload[key])
    for key in ("itse", "isco"):
        assert not any(math.isnan(v) for v in payload.get(key, [])), (argv, payload)
    return payload


def _numbers(values, lo, hi):
    """Mostly plausible numbers in [lo, hi], else extremes and non-numbers."""
    return st.one_of(st.floats(lo, hi).map(lambda v: float(f"{v:.3g}")), st.sampled_from(values),
                     st.floats(allow_nan=True, allow_infinity=True), st.sampled_from(["x", "", "1e999", "0x10", "1,2"]))


def _cost_steps(plant, step, horizon):
    """Steps of a valid-looking step/horizon: long-but-valid VM runs are left to the unit tests."""
    try:
        T = float(horizon) if horizon is not None else toolkit.load_plant(plant).horizon
        h = float(step) if step is not None else toolkit.default_step(toolkit.load_plant(plant), T)
        return T / h
    except (ValueError, ZeroDivisionError, OverflowError):
        return 0.0


WB_CA = ",".join(map(repr, GAINS["WB"]["ca"]))


@pytest.mark.slow
@settings(max_examples=45, deadline=None, suppress_health_check=list(HealthCheck))
@given(plant=st.sampled_from(["WB", "OR", "VL", "WW", "wood-berry", "XX", ""]),
       step=st.one_of(st.none(), st.none(), _numbers(_EXTREME, 0.005, 2.0)),
       horizon=st.one_of(st.none(), st.none(), _numbers(_EXTREME, 1.0, 200.0)),
       gains=st.one_of(st.just("paper"), st.just("paper"),
                       st.lists(st.one_of(st.floats(-6, 6), st.floats(allow_nan=True, allow_infinity=True)),
                                min_size=5, max_size=7)),
       weights=st.one_of(st.none(), st.lists(st.floats(0, 10), min_size=2, max_size=2),
                         st.lists(st.sampled_from(_EXTREME), min_size=1, max_size=3)),
       setpoints=st.one_of(st.none(), st.lists(st.floats(-10, 10), min_size=2, max_size=2),
                           st.lists(st.sampled_from(_EXTREME), min_size=1, max_size=3)))
@example(plant="WB", step=1e-9, horizon=None, gains="paper", weights=None, setpoints=None)
@example(plant="WB", step=None, horizon=1e12, gains="paper", weights=None, setpoints=None)
def test_cost_options_property(plant, step, horizon, gains, weights, setpoints):
    key = toolkit.plants.registry.catalogue_key(plant) if plant else None
    if gains == "paper":
        g = ",".join(map(repr, GAINS[key]["ca"])) if key else WB_CA
    else:
        g = ",".join(map(repr, gains))
    N = _cost_steps(plant, step, horizon) if key else 0.0
    assume(not (2e4 < N <= MAX_STEPS))  # valid but long: not a question of bad input
    argv = ["cost", "--plant", plant, "--gains", g, "--backend", "vm", "--json"]
    for opt, v in (("--step", step), ("--horizon", horizon)):
        if v is not None:
            argv += [opt, _text(v)]
    for opt, v in (("--weights", weights), ("--setpoints", setpoints)):
        if v is not None:
            argv += [opt, ",".join(map(_text, v))]
    moderate = all(abs(x) <= 1e3 for x in (weights or []) + (setpoints or []))
    assert_answer(argv, stable_gains=gains == "paper" and moderate)


def _ints(lo, hi):
    """Mostly plausible integers in [lo, hi], else extremes and non-integers."""
    return st.one_of(st.integers(lo, hi), st.integers(lo, hi),
                     st.sampled_from([-1, 0, 2**64 - 1, 2**64, 10**9, 10**400, -10**400]),
                     st.sampled_from(["1.5", "x", "", "1e3", "nan", "-0", " 7"]))


@pytest.mark.slow
@settings(max_examples=25, deadline=None, suppress_health_check=list(HealthCheck))
@given(command=st.sampled_from(["tune", "tune", "analyze", "convergence", "baseline"]), seed=_ints(0, 2**32),
       budget=_ints(1, 30), samples=_ints(1, 2), algorithm=st.sampled_from(["ga", "es", "ca", "de", "cmaes", "nope"]))
@example(command="tune", seed=-1, budget=20, samples=1, algorithm="ga")
def test_other_commands_property(command, seed, budget, samples, algorithm):
    if command == "tune":
        # a valid budget is kept small (a large one is a long run, not bad input)
        assume(not (isinstance(budget, int) and 30 < budget <= 10**8))
        argv = ["tune", "--plant", "WB", "--algorithm", algorithm, "--seed", _text(seed), "--budget", _text(budget)]
    elif command == "analyze":
        # a valid analysis takes seconds (test_analyze_json): only the bad counts here
        assume(not (isinstance(samples, int) and 0 < samples <= 4096))
        argv = ["analyze", "--plant", "WB", "--gains", WB_CA, "--samples", _text(samples), "--backend", "vm"]
    elif command == "convergence":
        argv = ["convergence", "--plant", "WB", "--gains", WB_CA, "--step", _text(samples)]
        assume(not (isinstance(samples, int) and 0 < samples <= 1))
    else:
        argv = ["baseline", "--plant", algorithm, "--method", "zn"]
    assert_answer(argv + ["--json"], stable_gains=command != "tune")


# ------------------------------------------------------------------ plant files
_TOML_NUMBERS = [0, 1, -1, 0.5, 2.0, 10.0, 1e-300, 1e300, 10**400, "nan", "inf", "-inf", '"a"', "true", "[]",
                 "[1.0, [2.0]]"]


def _value(draw, reasonable, junk):
    """A reasonable number, or (in a file drawn to be corrupt, now and then) an extreme or a non-number."""
    v = draw(st.sampled_from(_TOML_NUMBERS)) if junk and draw(st.integers(0, 3)) == 0 else draw(reasonable)
    return v if isinstance(v, str) else repr(v) if isinstance(v, float) else str(v)


def _matrix_text(draw, n, m, entry):
    rows = []
    for _ in range(n):
        width = m if draw(st.integers(0, 19)) else draw(st.integers(0, m + 1))  # now and then ragged
        rows.append("[" + ", ".join(entry() for _ in range(width)) + "]")
    return "[" + ", ".join(rows) + "]"


def _big_plant(n, m=None, delay="1.0"):
    m = n if m is None else m
    row = lambda i: "[" + ", ".join("2.0" if i == j else "0.1" for j in range(m)) + "]"  # noqa: E731
    rect = lambda v: "[" + ", ".join("[" + ", ".join([v] * m) + "]" for _ in range(n)) + "]"  # noqa: E731
    return (f"horizon = 100.0\ngain = [{', '.join(row(i) for i in range(n))}]\n"
            f"delay = {rect(delay)}\nlags = {rect('5.0')}\n")


@st.composite
def plant_files(draw):
    kind = draw(st.sampled_from(["matrix"] * 6 + ["empty", "binary", "text", "deep", "big"]))
    if kind == "empty":
        return b""
    if kind == "binary":
        return draw(st.binary(max_size=64))
    if kind == "text":
        return draw(st.text(max_size=80)).encode("utf-8", "surrogatepass")
    if kind == "deep":
        depth = draw(st.sampled_from([30, 2000, 200000]))
        key = draw(st.sampled_from(["gain", "name", "lags"]))
        return f"{key} = {'[' * depth}1.0{']' * depth}\n".encode()
    if kind == "big":
        n, m = draw(st.sampled_from([(1, 100001), (101, 101), (60, 60), (12, 12)]))
        return _big_plant(n, m).encode()
    n = draw(st.integers(0, 3))
    m = n if draw(st.integers(0, 4)) else draw(st.integers(1, 3))
    junk = not draw(st.integers(0, 2))
    gains = st.floats(-20, 20, allow_nan=False).map(lambda v: round(v, 3))
    times = st.floats(0, 30, allow_nan=False).map(lambda v: round(v, 2))
    lines = []
    if draw(st.integers(0, 19)):
        lines.append(f"gain = {_matrix_text(draw, n, m, lambda: _value(draw, gains, junk))}")
    if draw(st.booleans()):
        lines.append(f"delay = {_matrix_text(draw, n, m, lambda: _value(draw, times, junk))}")
    if draw(st.booleans()):
        lag = lambda: "[" + ", ".join(_value(draw, times, junk) for _ in range(draw(st.integers(0, 3)))) + "]"  # noqa: E731
        lines.append(f"lags = {_matrix_text(draw, n, m, lag)}")
    if draw(st.integers(0, 3)):
        lines.append(f"horizon = {_value(draw, st.floats(1, 200).map(lambda v: round(v, 1)), junk)}")
    if junk and not draw(st.integers(0, 4)):
        lines.append(draw(st.sampled_from(["colour = 1", "name = 3", "time_unit = []", "[other]", "gain = ["])))
    return ("\n".join(lines) + "\n").encode()


FAR = b'horizon = 100.0\ngain = [[1.0, 0.5], [0.5, 1.0]]\ndelay = [[1e12, 1.0], [1.0, 1.0]]\nlags = [[5.0, 5.0], [5.0, 5.0]]\n'
NO_HORIZON = b'gain = [[1.0, 0.5], [0.5, 1.0]]\ndelay = [[1.0, 1.0], [1.0, 1.0]]\nlags = [[5.0, 5.0], [5.0, 5.0]]\n'


@pytest.mark.slow
@settings(max_examples=40, deadline=None, suppress_health_check=list(HealthCheck))
@given(content=plant_files(), horizon=st.one_of(st.none(), st.sampled_from(["50", "1e12", "0"])))
@example(content=FAR, horizon=None)
@example(content=NO_HORIZON, horizon=None)
@example(content=_big_plant(60).encode(), horizon=None)
def test_plant_files_property(content, horizon):
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "plant.toml"
        path.write_bytes(content)
        # the Python API: a PlantError (a ValueError) with one line, or a plant
        try:
            plant = toolkit.load_plant(path)
        except ValueError as e:
            assert isinstance(e, toolkit.PlantError) and "\n" not in str(e), repr(e)
            plant = None
        n = plant.shape[0] if plant is not None else 2
        gains = ",".join(["0.1,0.01,0"] * n)
        argv = ["cost", "--plant", str(path), "--gains", gains, "--backend", "vm", "--json"]
        assert_answer(argv + (["--horizon", horizon] if horizon else []))


# ------------------------------------------------------------------ tune --robust
def test_tune_robust_json(capsys):
    rc = main(["tune", "--plant", "WB", "--algorithm", "ga", "--budget", "60", "--robust", "0.2",
               "--models", "corners:2", "--model-seed", "1", "--backend", "vm", "--json"])
    out, err = capsys.readouterr()
    assert rc == 0, err
    r = json.loads(out)
    assert {"gains", "J", "polished_gains", "J_polished", "nfev", "status", "seed", "stable"} <= set(r)
    assert r["models"] + r["excluded"] == 3 and r["model_set"]["seed"] == 1 and r["model_set"]["kind"] == "corners"
    assert 0 <= r["worst_model"] < r["models"] and r["worst_J"] == max(r["model_J"]) == r["J_polished"]
    assert r["J_nominal"] == r["model_J"][0] and r["aggregate"] == "max" and "paper_mean" not in r
    assert err.strip().splitlines()[0].startswith(f"note: tuning over {r['models']} models")


@pytest.mark.slow
def test_tune_robust_guard_models(capsys):
    argv = ["tune", "--plant", "WB", "--algorithm", "ga", "--budget", "40", "--robust", "0.2", "--models", "lhs:2",
            "--guard-models", "corners:3", "--model-seed", "1", "--backend", "vm"]
    rc = main(argv + ["--json"])
    out, err = capsys.readouterr()
    assert rc == 0, err
    r = json.loads(out)
    assert r["model_set"]["kind"] == "lhs" and r["guard_model_set"]["kind"] == "corners"
    assert r["guard_model_set"]["size"] + r["guard_model_set"]["excluded"] == 4 and r["guard_model_set"]["seed"] == 1
    assert main(argv) == 0
    assert "stable also on: " in capsys.readouterr().out
    for bad, needle in ((["--guard-models", "corners:3"], "--guard-models needs --robust R"),
                        (["--robust", "0.2", "--guard-models", "WB"], "--guard-models draws from the box")):
        rc = main(["tune", "--plant", "WB", "--algorithm", "ga", "--budget", "40"] + bad)
        err = capsys.readouterr().err
        assert rc == 2 and needle in err and err.count("\n") == 1, err


@pytest.mark.slow
def test_tune_robust_refine_json_and_text(capsys):
    argv = ["tune", "--plant", "WB", "--algorithm", "cmaes", "--budget", "30", "--robust", "0.2", "--step", "0.05",
            "--models", "corners:2", "--model-seed", "3", "--x0", "0.31202,0.0465099,0.397351,-0.175697,-0.0136746,"
            "-0.41865", "--refine", "1", "--search-models", "6", "--refine-add", "1"]
    rc = main(argv + ["--json"])
    out, err = capsys.readouterr()
    assert rc == 0, err
    r = json.loads(out)
    ref = r["refine"]
    assert {"rounds", "retunes", "added", "seeds", "converged", "stable_on_all", "J_set", "message"} <= set(ref)
    assert 1 <= len(ref["rounds"]) <= 2 and ref["retunes"] <= 1 and len(ref["added"]) <= 1
    assert ref["seeds"][0] == 3 and len(ref["seeds"]) == 1 + len(ref["rounds"])
    first = ref["rounds"][0]
    assert {"search_seed", "search_worst_J", "set_worst_J", "unstable", "worse", "added"} <= set(first)
    # the set in the JSON is the refined one: its size, its added models and seeds
    assert r["models"] == r["model_set"]["size"] == 3 - r["excluded"] + len(ref["added"])
    assert r["model_set"]["seeds"] == ref["seeds"] and r["model_set"]["added"] == ref["added"]
    assert r["J_polished"] == ref["J_set"] == max(r["model_J"])
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "refine round 1: search worst J" in text and "refine: " in text


@pytest.mark.parametrize("extra, msg", [
    (["--refine", "2"], "--refine needs --robust R"),
    (["--search-models", "4"], "--search-models needs --refine N"),
    (["--robust", "0.2", "--refine-add", "2"], "--refine-add needs --refine N"),
    (["--robust", "0.2", "--refine", "0"], "argument --refine: expected a positive integer"),
    (["--robust", "0.2", "--refine", "21"], "argument --refine"),
    (["--robust", "0.2", "--refine", "1", "--search-models", "0"], "argument --search-models"),
    (["--models", "OLMR", "--refine", "1"], "--refine needs --robust R")])
def test_tune_refine_bad_flags(extra, msg):
    rc, out, err, seconds = run_cli(["tune", "--plant", "WB", "--algorithm", "cmaes", "--budget", "20", *extra])
    lines = [line for line in err.strip().splitlines() if not line.startswith("note: ")]
    assert rc == 2 and len(lines) == 1 and msg in lines[0] and "Traceback" not in err, (extra, err)


def _robust_valid(robust, perturb, models, aggregate, seed, start):
    """Whether ``tune --robust ...`` with these option texts (None: not given) is a valid command."""
    def number(t, lo, hi, open_=True):
        try:
            v = float(t)
        except ValueError:
            return False
        return lo < v < hi if open_ else lo <= v <= hi
    listed = models is not None and models not in ("corners",) and not models.startswith(("corners:", "lhs"))
    if robust is not None and not number(robust, 0, 1):
        return False
    kinds = [k for k in (perturb or "").split(",") if k]
    if perturb is not None and not (kinds and all(k in ("gain", "delay", "lag") for k in kinds)):
        return False
    if aggregate not in (None, "max", "mean"):
        return False
    if seed is not None and not (seed.isdigit() and int(seed) < 2**64):
        return False
    if models is not None and not listed:
        head, _, n = models.partition(":")
        if head == "lhs" and not n or n and not (n.isdigit() and 1 <= int(n) <= 10_000):
            return False
    if listed:   # the files drawn are missing or of another shape
        return False
    if robust is None and (perturb, models, seed) != (None, None, None):
        return False
    if robust is None and (aggregate is not None or start == "--from-nominal"):
        return False
    if start == "bad":
        return False
    return True


@settings(max_examples=40, deadline=None, suppress_health_check=list(HealthCheck))
@given(robust=st.one_of(st.none(), st.sampled_from(["0.2", "0.05", "0", "1", "-0.1", "1.5", "nan", "x", ""])),
       perturb=st.one_of(st.none(), st.sampled_from(["gain", "gain,delay,lag", "lag,", "gains", "", ",", "delay,foo"])),
       models=st.one_of(st.none(), st.sampled_from(["corners:2", "corners:0", "lhs", "lhs:3", "lhs:-1", "lhs:x",
                                                     "corners:10001", "nofile.toml", "OLMR", "a.toml,,b.toml", ""])),
       aggregate=st.one_of(st.none(), st.sampled_from(["max", "mean", "median"])),
       seed=st.one_of(st.none(), st.sampled_from(["0", "7", "-1", "1.5", "x", str(2**64)])),
       start=st.sampled_from([None, "--from-nominal", "bad"]))
@example(robust=None, perturb="gain", models=None, aggregate=None, seed=None, start=None)
@example(robust="0.2", perturb=None, models="OLMR", aggregate=None, seed=None, start=None)
@example(robust=None, perturb=None, models=None, aggregate="mean", seed=None, start=None)
def test_tune_robust_options_property(robust, perturb, models, aggregate, seed, start):
    # every invalid combination of the robust options: one line, exit 2, before anything is compiled
    assume(not _robust_valid(robust, perturb, models, aggregate, seed, start))
    argv = ["tune", "--plant", "WB", "--algorithm", "ga", "--budget", "20", "--json"]
    for opt, v in (("--robust", robust), ("--perturb", perturb), ("--models", models), ("--aggregate", aggregate),
                   ("--model-seed", seed)):
        if v is not None:
            argv += [opt, v]
    if start == "--from-nominal":
        argv.append(start)
    elif start == "bad":
        argv += ["--x0", "9,0,0,0,0,0" if robust else "0.1,0.2"]
    rc, out, err, seconds = run_cli(argv)
    lines = [line for line in err.strip().splitlines() if not line.startswith("note: ")]
    assert rc == 2 and len(lines) == 1 and lines[0].startswith("error: "), (argv, rc, err)
    assert "Traceback" not in err and seconds < 5, (argv, seconds)


@pytest.mark.parametrize("name", ["reproduce", "analysis", "robust", "nxn", "convergence"])
def test_study_command_runs_the_study_module(name, monkeypatch):
    """``python -m toolkit study NAME args`` is the study's own ``main(args)``, exit status included."""
    import importlib
    mod = importlib.import_module(f"toolkit.cli.studies.{name}")
    seen = []
    monkeypatch.setattr(mod, "main", lambda argv=None: seen.append(argv) or 7)
    assert main(["study", name, "--quick", "--seed", "-1"]) == 7
    assert seen == [["--quick", "--seed", "-1"]]


def test_study_command_unknown_or_missing_name(capsys):
    assert main(["study", "nope"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "unknown study 'nope'" in err and "reproduce, analysis" in err
    assert main(["study"]) == 2 and "NAME is one of" in capsys.readouterr().err
    assert main(["study", "--help"]) == 0 and "reproduce" in capsys.readouterr().out


@pytest.mark.slow
def test_study_command_and_script_share_the_checks():
    """The script and the command run the same parser: the same one-line error, status 2."""
    root = Path(__file__).resolve().parents[2]
    runs = [subprocess.run(cmd, cwd=root, capture_output=True, text=True, timeout=120)
            for cmd in ([sys.executable, "-m", "toolkit", "study", "nxn", "--budget", "0"],
                        [sys.executable, str(root / "studies" / "nxn.py"), "--budget", "0"])]
    assert [r.returncode for r in runs] == [2, 2]
    assert runs[0].stderr == runs[1].stderr and "argument --budget: expected a positive integer" in runs[0].stderr


@pytest.mark.slow
@pytest.mark.parametrize("name", ["reproduce", "analysis", "robust", "nxn", "convergence"])
def test_study_script_outside_the_venv_says_which_python(name):
    """A study script run by a Python without the package (-I -S: no site-packages, no PYTHONPATH)
    says in one line what is missing and which Python to use, instead of a traceback."""
    root = Path(__file__).resolve().parents[2]
    r = subprocess.run([sys.executable, "-I", "-S", str(root / "studies" / f"{name}.py")], cwd=root,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 1 and "Traceback" not in r.stderr
    assert r.stderr.splitlines() == [f"studies/{name}.py: No module named 'toolkit'; run `make setup`, "
                                     f"then .venv/bin/python studies/{name}.py"]
