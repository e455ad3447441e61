"""Larger catalogue plants (OLMR, TY, A1), their RGAs and the study-horizon rule."""

import math
from pathlib import Path

import numpy as np
import pytest

import toolkit
import toolkit.plants.nxn as bm
from toolkit import Element, Plant

NEW = {"OLMR": (3, "ogunnaike-lemaire-morari-ray"), "TY": (3, "tyreus"), "A1": (4, "alatiqi")}
OLMR_FILE = Path(toolkit.__file__).parent / "plants" / "olmr.toml"


@pytest.mark.parametrize("key", sorted(NEW))
def test_registered(key):
    n, alias = NEW[key]
    plant = toolkit.load_plant(alias)
    assert key in toolkit.plant_names() and plant == toolkit.load_plant(key)
    assert plant.key == key and plant.shape == (n, n) and plant.time_unit == "min"
    assert "1986" in plant.reference and "Luyben" in plant.reference
    assert plant.aliases == (alias,)


def test_olmr_values():
    p = toolkit.load_plant("OLMR")
    assert p[0, 0] == Element.from_lags(0.66, [6.7], [], 2.6)
    assert p[2, 0] == Element.from_lags(-34.68, [8.15], [], 9.2)
    assert p[2, 2] == Element.from_lags(0.87, [3.89, 18.8], [11.61], 1.0)


def test_olmr_file_equals_catalogue():
    assert toolkit.load_plant(str(OLMR_FILE)) == toolkit.load_plant("OLMR")


@pytest.mark.parametrize("key", ["WB", "VL", "WW", "OR", "OLMR", "TY", "A1"])
def test_rga_rows_and_columns_sum_to_one(key):
    lam = toolkit.load_plant(key).rga()
    assert np.allclose(lam.sum(axis=0), 1) and np.allclose(lam.sum(axis=1), 1)
    assert np.all(np.isfinite(lam))


# The paper's equations (7)-(10): lambda_11 of WB, VL, WW, OR.
@pytest.mark.parametrize("key, lam11", [("WB", 2.0094), ("VL", 1.6254), ("WW", 2.6875),
                                        ("OR", 0.7087)])
def test_paper_rga(key, lam11):
    lam = toolkit.load_plant(key).rga()
    assert np.round(lam, 4).tolist() == [[lam11, round(1 - lam11, 4)], [round(1 - lam11, 4), lam11]]


@pytest.mark.parametrize("key, diag", [("OLMR", [1.9618, 1.8921, 1.5192]),
                                       ("TY", [1.0926, 0.1039, 0.0983]),
                                       ("A1", [3.5280, 2.7685, 2.2635, 1.4781])])
def test_rga_diagonal(key, diag):
    assert np.round(np.diag(toolkit.load_plant(key).rga()), 4).tolist() == diag


def test_settling_time_first_order():
    el = Element.from_lags(2.0, [10.0], [], 3.0)
    assert bm.settling_time(el) == pytest.approx(3.0 + 10.0 * math.log(50), rel=1e-3)
    assert bm.settling_time(Element(-1.0, delay=4.0)) == 4.0
    assert bm.settling_time(Element(0.0)) == 0.0


def test_settling_time_double_lag():
    # (1 + x) e^-x = 0.02  ->  x = 5.8339
    t = bm.settling_time(Element.from_lags(1.0, [2.0, 2.0]))
    assert t == pytest.approx(2 * 5.8339, rel=1e-3)


def test_settling_time_overshoot():
    # zeta = 0.3, wn = 0.1: the 2 % envelope bound exp(-zeta wn t)/sqrt(1-zeta^2) gives ~132
    t = bm.settling_time(Element(1.0, (1.0,), (100.0, 6.0, 1.0)))
    assert 90 < t < 135


@pytest.mark.parametrize("x, up", [(288.0, 290.0), (1306.0, 1400.0), (44.0, 44.0), (100.0, 100.0),
                                   (304.3, 310.0), (0.731, 0.74), (152.2, 160.0)])
def test_round_up(x, up):
    assert bm._round_up(x) == pytest.approx(up)


@pytest.mark.slow
@pytest.mark.parametrize("key, horizon", [("OLMR", 160.0), ("TY", 660.0), ("A1", 480.0)])
def test_study_horizon(key, horizon):
    plant = toolkit.load_plant(key)
    assert plant.horizon == horizon == bm.study_horizon(plant)
    slowest = max(bm.settling_time(plant[i, i]) for i in range(plant.shape[0]))
    assert bm.HORIZON_MULTIPLE * slowest <= horizon < 1.2 * bm.HORIZON_MULTIPLE * slowest


def test_study_horizon_multiple_and_no_dynamics():
    plant = Plant(((Element.from_lags(1.0, [10.0]),),))
    assert bm.study_horizon(plant, multiple=1.0) == 40.0       # 39.1 -> 40
    with pytest.raises(ValueError, match="no dynamics"):
        bm.study_horizon(Plant(((Element(1.0),),)))


# OLMR against the public transcriptions cited in toolkit/plants/nxn.py: the delay-free
# matrix of alchemyst/Skogestad-Python tf2ss_test.py (S1) and the delays of
# dkl5m/control-systems-studies .../example2/g2.m (S2). Where they disagree (element (2,3)'s gain,
# S1: -0.012, S2: -0.01; the delays of (3,1) and (3,2), S2: 7 and 7) Luyben's published BLT
# settings decide (tests/plants/test_fingerprints.py).
OLMR_S1 = {  # (i, j): (gain, lags, leads)
    (0, 0): (0.66, [6.7], []), (0, 1): (-0.61, [8.64], []), (0, 2): (-0.0049, [9.06], []),
    (1, 0): (1.11, [3.25], []), (1, 1): (-2.36, [5.0], []), (1, 2): (None, [7.09], []),
    (2, 0): (-34.68, [8.15], []), (2, 1): (46.2, [10.9], []), (2, 2): (0.87, [3.89, 18.8], [11.61]),
}
OLMR_S2_DELAYS = {(0, 0): 2.6, (0, 1): 3.5, (0, 2): 1.0, (1, 0): 6.5, (1, 1): 3.0, (1, 2): 1.2,
                  (2, 2): 1.0}


def test_olmr_matches_public_transcriptions():
    p = toolkit.load_plant("OLMR")
    for (i, j), (gain, lags, leads) in OLMR_S1.items():
        ref = Element.from_lags(1.0 if gain is None else gain, lags, leads, p[i, j].delay)
        if gain is None:
            assert p[i, j].gain == -0.012  # S1's value (S2: -0.01), as Luyben's BLT settings require
            ref = Element.from_lags(p[i, j].gain, lags, leads, p[i, j].delay)
        assert p[i, j] == ref, (i, j)
    for (i, j), delay in OLMR_S2_DELAYS.items():
        assert p[i, j].delay == delay, (i, j)
    assert (p[2, 0].delay, p[2, 1].delay) == (9.2, 9.4)  # not S2's 7, 7: Luyben's BLT settings


def test_benchmark_provenance_is_documented():
    doc = bm.__doc__
    assert "no public copy was found" in doc and "OLMR" in doc
    src = Path(bm.__file__).read_text()
    assert "alchemyst/Skogestad-Python" in src and "dkl5m/control-systems-studies" in src
    assert src.count("UNVERIFIED: no public copy of this matrix was found") == 2  # TY and A1
