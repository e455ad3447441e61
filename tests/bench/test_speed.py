import pytest

from toolkit.bench.speed import bench_one, format_bench


def test_bench_one_measures_against_baselines():
    r = bench_one("WB", None, quick=True)
    assert r["J"] == pytest.approx(r["J_c_loop"], rel=1e-12)  # the baselines compute the same J
    for k in ("batch_evals_per_s", "cost_evals_per_s", "c_loop_evals_per_s", "numpy_evals_per_s",
              "gradient_over_cost", "batch_over_c"):
        assert r[k] > 0
    text = format_bench({"cpus": 2, "rows": [r]})
    assert "WB" in text and "batch/C" in text
