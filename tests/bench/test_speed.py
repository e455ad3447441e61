import pytest

from toolkit.bench.speed import bench_one, format_bench


@pytest.mark.slow
def test_bench_one_measures_against_baselines():
    r = bench_one("WB", None, quick=True)
    assert r["J"] == pytest.approx(r["J_c_loop"], rel=1e-12)  # the baselines compute the same J
    for k in ("batch_evals_per_s", "cost_evals_per_s", "c_loop_evals_per_s", "c_loop_all_cores_evals_per_s",
              "c_loop_O2_evals_per_s", "c_loop_fast_math_evals_per_s", "numpy_evals_per_s",
              "gradient_over_cost", "batch_over_c", "batch_over_c_all_cores", "first_cost_s", "first_gradient_s",
              "first_cost_cpu_s", "first_gradient_cpu_s"):
        assert r[k] > 0
    for k in ("plant", "step", "steps", "batch_evals_per_s", "c_loop_evals_per_s"):  # the --json keys kept
        assert k in r
    text = format_bench({"cpus": 2, "rows": [r]})
    assert "WB" in text and "batch/Call" in text and "first call from an empty cache" in text
    assert "s CPU), first gradient" in text
