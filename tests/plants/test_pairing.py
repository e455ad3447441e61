"""Niederlinski index and RGA pairing advice."""

import itertools

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

import toolkit
import toolkit.plants.nxn  # noqa: F401  (registers OLMR, TY, A1)
from toolkit import Element, Plant, PlantError
from toolkit.plants.pairing import niederlinski, pairing_advice


def _static(K) -> Plant:
    return Plant(tuple(tuple(Element(float(k)) for k in row) for row in K), name="static")


def test_niederlinski_wood_berry():
    K = np.array([[12.8, -18.9], [6.6, -19.4]])
    ni = niederlinski(toolkit.load_plant("WB"))
    assert ni == pytest.approx(np.linalg.det(K) / (12.8 * -19.4))
    assert ni == pytest.approx(1 / 2.0094, abs=1e-4)                 # 2x2: NI = 1 / lambda_11
    off = niederlinski(toolkit.load_plant("WB"), pairing=(1, 0))
    assert off == pytest.approx(np.linalg.det(K[:, [1, 0]]) / (-18.9 * 6.6)) and off < 0


def test_niederlinski_errors():
    with pytest.raises(PlantError, match="zero steady-state gain"):
        niederlinski(_static([[0, 1], [1, 1]]))
    with pytest.raises(PlantError, match="only 2 inputs"):
        niederlinski(_static([[1, 2], [3, 4], [5, 6]]))
    wide = _static([[1, 2, 3], [4, 5, 6]])                 # unpaired input 1 is dropped
    assert niederlinski(wide, pairing=(0, 2)) == pytest.approx((6 - 12) / 6)


@pytest.mark.parametrize("key", toolkit.PAPER_PLANTS)
def test_paper_plants_pair_diagonally(key):
    advice = pairing_advice(toolkit.load_plant(key))
    assert advice.recommended.pairing == (0, 1)
    assert "(the diagonal)" in advice.explain()


@pytest.mark.parametrize("key, pairing", [("OLMR", (0, 1, 2)), ("A1", (0, 1, 2, 3)),
                                          ("TY", (0, 2, 1))])
def test_larger_plants(key, pairing):
    plant = toolkit.load_plant(key)
    advice = pairing_advice(plant)
    best = advice.recommended
    assert best.pairing == pairing and best.feasible
    assert best.niederlinski == pytest.approx(niederlinski(plant, pairing))
    assert len(advice.options) == len(list(itertools.permutations(range(plant.shape[0]))))


def test_options_match_paired_plant():
    plant = toolkit.load_plant("OLMR")
    for opt in pairing_advice(plant).options:
        paired = plant.paired(opt.pairing)
        assert np.allclose(opt.rga, np.diag(paired.rga()))
        assert opt.niederlinski == pytest.approx(niederlinski(plant, opt.pairing))


def test_log_score_rejects_tiny_relative_gains():
    # A1: sum |lambda - 1| would prefer (2, 3, 1, 0), whose lambdas include 0.05 and 0.13
    options = {o.pairing: o for o in pairing_advice(toolkit.load_plant("A1")).options}
    tiny = options[(2, 3, 1, 0)]
    assert tiny.feasible and min(tiny.rga) < 0.06
    assert sum(abs(x - 1) for x in tiny.rga) < sum(abs(x - 1) for x in options[(0, 1, 2, 3)].rga)
    assert tiny.score > options[(0, 1, 2, 3)].score


def test_no_feasible_pairing():
    advice = pairing_advice(_static([[-2, -2, -1], [-1, -1, 0], [3, 2, 2]]))
    assert advice.recommended is None and not any(o.feasible for o in advice.options)
    assert "None is recommended" in advice.explain()


def test_explain_is_one_paragraph():
    text = pairing_advice(toolkit.load_plant("TY")).explain()
    assert "\n" not in text and "y2-u3" in text and "Niederlinski" in text


@pytest.mark.parametrize("K", [[[1, 2, 3], [4, 5, 6]], np.eye(7)])
def test_pairing_advice_size_limits(K):
    with pytest.raises(PlantError, match="square plant of at most 6x6"):
        pairing_advice(_static(K))


def test_pairing_advice_singular():
    with pytest.raises(PlantError, match="singular"):
        pairing_advice(_static([[1, 2], [2, 4]]))


def test_six_by_six_is_fast_enough():
    rng = np.random.default_rng(0)
    advice = pairing_advice(_static(np.eye(6) * 3 + rng.uniform(-0.5, 0.5, (6, 6))))
    assert len(advice.options) == 720 and advice.recommended.pairing == tuple(range(6))


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(-5, 5).filter(lambda x: abs(x) > 1e-2), min_size=9, max_size=9))
def test_advice_properties(values):
    K = np.array(values).reshape(3, 3)
    if abs(np.linalg.det(K)) < 1e-3:
        return
    advice = pairing_advice(_static(K))
    scores = [o.score for o in advice.options if o.feasible]
    assert scores == sorted(scores)
    best = advice.recommended
    if best is not None:
        assert all(x > 0 for x in best.rga) and best.niederlinski > 0
        assert best.score == min(scores)
