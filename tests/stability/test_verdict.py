"""The guard's verdict (toolkit.stability.verdict): is_stable against both tests, the recorded
verdicts and the straightforward computation; closed_loop_stable; the verdict log."""

import numpy as np
import pytest

import toolkit
from toolkit.stability import (closed_loop_stable, is_stable, neutral_stable, nyquist_stable, real_axis_root,
                               verdict_log, winding_count)

PAPER = ("WB", "VL", "WW", "OR")


@pytest.mark.slow
@pytest.mark.parametrize("key", PAPER)
@pytest.mark.parametrize("alg", ("ga", "es", "ca"))
def test_paper_gains_stable_both_ways(problems, paper_gains, key, alg):
    r = closed_loop_stable(problems[key], paper_gains[key][alg])
    assert r["stable"] and r["sampled_stable"] and r["agree"]
    assert 0.99 < r["spectral_radius"] < 1.0          # slow integrating modes just inside
    ny = r["nyquist"]
    assert ny["encirclements"] == 0 and abs(ny["winding"]) < 1e-3
    assert ny["n_integrators"] == pytest.approx(2.0, abs=0.01)
    assert ny["neutral"]["stable"] and ny["unresolved"] == 0


@pytest.mark.parametrize("name,scale", [
    ("10x", np.full(6, 10.0)),
    ("flip loop 1", np.array([-1, -1, -1, 1, 1, 1.0])),
    ("flip loop 2", np.array([1, 1, 1, -1, -1, -1.0])),
    ("flip both", -np.ones(6)),
    ("3x derivative", np.array([1, 1, 3, 1, 1, 3.0])),
])
def test_unstable_gains_both_ways(problems, paper_gains, name, scale):
    r = closed_loop_stable(problems["WB"], paper_gains["WB"]["ca"] * scale)
    assert not r["stable"] and not r["sampled_stable"] and r["agree"]
    assert r["spectral_radius"] > 1.0
    assert r["nyquist"]["encirclements"] >= 1 or not r["nyquist"]["neutral"]["stable"]


@pytest.mark.slow
def test_filtered_derivative_agrees(paper_gains):
    p = toolkit.Problem("WB", derivative_filter=0.1, backend="vm")
    for scale, stable in ((1.0, True), (3.0, False)):
        r = closed_loop_stable(p, paper_gains["WB"]["ca"] * scale)
        assert r["agree"] and r["stable"] is stable


@pytest.mark.slow
@pytest.mark.parametrize("scale", [1.0, 10.0, -1.0])
@pytest.mark.parametrize("key", PAPER)
def test_is_stable_is_the_nyquist_verdict(problems, paper_gains, key, scale):
    g = paper_gains[key]["ca"] * scale
    assert is_stable(problems[key], g) == closed_loop_stable(problems[key], g)["stable"]
    if scale != 10.0:                                # 10x is stable on WW, unstable elsewhere
        assert is_stable(problems[key], g) == (scale == 1.0)


def test_is_stable_matches_the_verdicts_recorded_before_the_cheap_guard(recorded_verdicts):
    """Gains from real EA runs on the catalogue plants: the verdicts stored when is_stable still
    took the roots of the neutral polynomial and the whole contour, for plain stability and decay 1/T."""
    assert {"WB", "VL", "WW", "OR", "OLMR"} <= set(recorded_verdicts)
    for key, rec in recorded_verdicts.items():
        p = toolkit.Problem(key, step=rec["step"], backend="vm")
        assert 0 < sum(rec["stable"]) < len(rec["stable"])       # both verdicts occur
        for g, stable, settled in zip(rec["gains"], rec["stable"], rec["settled"]):
            assert is_stable(p, g) is stable, (key, g)
            assert is_stable(p, g, 1.0 / p.horizon) is settled, (key, g)


@pytest.mark.slow
@pytest.mark.parametrize("key", ("VL", "OR", "OLMR"))
def test_is_stable_matches_the_old_computation_on_perturbed_gains(paper_gains, reference_is_stable, key):
    """Around a stabilizing controller (Kp and Kd scaled, including into the neutral-unstable
    region): the cheap verdict is the one of the roots and the full contour."""
    p = toolkit.Problem(key, backend="vm")
    base = np.asarray(paper_gains[key]["ca"] if key in paper_gains else [], dtype=float)
    if base.size == 0:
        base = np.tile([0.5, 0.01, 0.1], p.loop.n) * np.sign(np.repeat([p.plant[i, i].gain
                                                                         for i in range(p.loop.n)], 3))
    rng = np.random.default_rng(7)
    seen = set()
    for _ in range(16):
        g = base * np.exp(rng.normal(0.0, 1.5, base.size))
        ref = reference_is_stable(p, g)
        assert is_stable(p, g) is ref
        seen.add(ref)
    assert seen == {True, False}


def test_verdict_log_counts_the_deciding_step(problems, paper_gains):
    p, g = problems["WB"], np.asarray(paper_gains["WB"]["ca"], dtype=float)
    flip = g * np.repeat([-1.0, 1.0], 3)               # F(0+) and F(R) of opposite signs
    with verdict_log() as outer:
        with verdict_log() as inner:
            assert is_stable(p, g)                      # the Nyquist count
            assert not is_stable(p, flip)               # a real right-half-plane pole
            assert not is_stable(p, -g)                 # one the screen's ends miss: the count
        assert not is_stable(p, [np.nan] * 6)
    assert inner.counts["nyquist"] == 2 and inner.counts["screen"] == 1 and inner.total == 3
    assert outer.total == 4 and outer.counts["nonfinite"] == 1 and outer.unstable == 3
    st = outer.stats()
    assert st["verdicts"] == 4 and st["seconds"] >= sum(v["seconds"] for v in inner.stats()["by_step"].values())
    assert is_stable(p, g) and outer.total == 4        # outside the block: not counted


def test_verdict_log_records_the_calls_when_asked(problems, paper_gains):
    p, g = problems["WB"], np.asarray(paper_gains["WB"]["ca"], dtype=float)
    with verdict_log(record=True) as rec, verdict_log() as plain:
        is_stable(p, g)
        flip = g * np.repeat([-1.0, 1.0], 3)
        is_stable(p, flip, 0.01)
    assert plain.calls is None and len(rec.calls) == 2
    (loop, g1, d1, s1, how1), (_, g2, d2, s2, how2) = rec.calls
    assert loop is p.loop and np.array_equal(g1, g) and d1 == 0.0 and s1 and how1 == "nyquist"
    assert np.array_equal(g2, flip) and d2 == 0.01 and not s2 and how2 == "screen"


@pytest.mark.parametrize("key", PAPER)
def test_one_pass_verdict_is_the_reference_verdict_around_the_paper_gains(problems, paper_gains, reference_is_stable,
                                                                         key):
    """80 gain vectors around the paper's gain sets (log-normal scalings of every gain, some with
    a loop's sign flipped): is_stable gives the verdict of the straightforward computation (roots of
    the neutral polynomial, the Nyquist count on the whole contour), and its winding number is the
    whole contour's to rounding."""
    p = problems[key]
    plant = p.loop.plant
    rng = np.random.default_rng(hash(key) % 2 ** 32)
    seen = set()
    for k in range(80):
        base = paper_gains[key][("ga", "es", "ca")[k % 3]]
        g = base * np.exp(rng.normal(0.0, 0.2 if k % 2 else 0.8, base.size))
        if k % 10 == 9:
            g[3 * (k % 2):3 * (k % 2) + 3] *= -1.0
        ref = reference_is_stable(p, g)
        assert is_stable(p, g) is ref, (key, g)
        seen.add(ref)
        if neutral_stable(plant, g) and not real_axis_root(plant, g):
            winding, _, unresolved = winding_count(plant, g)
            full = nyquist_stable(plant, g)
            assert abs(winding - full["winding"]) < 1e-9 and unresolved == full["unresolved"]
    assert seen == {True, False}
