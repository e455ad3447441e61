"""The robust benchmark end to end on a small set: its rows, ratios and the check against each model's Problem."""

import pytest

from toolkit.bench.robust import format_robust_bench, run_robust_bench


@pytest.mark.slow
def test_small_robust_bench_runs_and_checks_every_model():
    res = run_robust_bench(["WB"], K=3, m=2, kinds=("lhs",), quick=True)
    (row,) = res["rows"]
    assert row["plant"] == "WB" and row["K"] == 3 and row["kind"] == "lhs"
    assert row["max_rel_diff_J"] < 1e-12
    assert row["how"] == "compiled"  # a fresh cache: a real compile, timed
    assert row["kernel"]  # the set's costs ran in its SIMD kernel
    for key in ("eval_ratio", "eval_ratio_cpu", "grad_ratio", "grad_ratio_1thread", "compile_ratio"):
        assert row[key] > 0
    assert row["block_parametric"] < 20 * 1.2  # below the shortest lag of the set (WB: 1.0 / 0.05 = 20 steps, +-20 %)
    assert row["block_parametric"] < row["block_nominal"]
    text = format_robust_bench(res)
    assert "WB    lhs" in text and "target <= 1.2" in text and "the SIMD kernel" in text
