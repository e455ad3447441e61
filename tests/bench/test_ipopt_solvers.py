import subprocess
import sys

import pytest

import toolkit
from toolkit.bench.ipopt_solvers import format_ipopt_bench, run_ipopt_bench
from toolkit.optimize.ipopt_options import ipopt_info


@pytest.mark.slow
def test_every_loading_solver_polishes_the_same_start_to_the_same_j():
    res = run_ipopt_bench(plants=["WW"], budget=100, repeats=1)
    rows = res["rows"]
    usable = [s for s, why in res["solvers"].items() if not why]
    assert sorted(r["solver"] for r in rows) == sorted(usable) and "custom" in res["solvers"]
    # the first row is the default solver with the study's options: the study's polish exactly
    assert rows[0]["linear_solver"] == ipopt_info()["linear_solver"]
    p = toolkit.Problem("WW")
    x0 = toolkit.tune(p, "ca", budget=100, seed=0, polish=False).x_ea
    assert rows[0]["J"] == toolkit.polish(p, x0, require_stable=True).fun
    for r in rows:
        assert r["J"] == pytest.approx(rows[0]["J"], rel=1e-9) and r["J"] <= r["J_start"]
        assert r["best_s"] > 0 and r["first_s"] > 0
    text = format_ipopt_bench(res)
    assert all(r["linear_solver"] in text for r in rows) and "custom: not available" in text


@pytest.mark.slow
def test_hsllib_without_ipopt_is_a_one_line_error():
    proc = subprocess.run([sys.executable, "-m", "toolkit", "bench", "--hsllib", "/x.so"], capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 2 and proc.stderr.strip() == "error: --hsllib goes with --ipopt"
