"""Classical baselines: ZN and BLT against Luyben (1986); DE and CMA-ES budget and seeds."""

import numpy as np
import pytest

import toolkit
from toolkit.analysis.classical import blt, ultimate_gain, ziegler_nichols
from toolkit.analysis.robustness import luyben_lcm


def test_ultimate_gain_definition():
    el = toolkit.load_plant("WB")[0, 0]
    Ku, wu = ultimate_gain(el)
    G = el.freqresp(wu)
    assert np.angle(G) == pytest.approx(np.pi, abs=1e-9) or np.angle(G) == pytest.approx(-np.pi, abs=1e-9)
    assert Ku * abs(G) == pytest.approx(1.0, rel=1e-12)
    # w + atan(16.7 w) = pi for 12.8 e^{-s}/(16.7 s + 1)
    assert wu + np.arctan(16.7 * wu) == pytest.approx(np.pi, rel=1e-12)


def test_zn_wood_berry_matches_luyben():
    zn = ziegler_nichols(toolkit.load_plant("WB"))
    np.testing.assert_allclose(zn["Kc"], [0.96, -0.19], rtol=0.02)
    np.testing.assert_allclose(zn["tauI"], [3.25, 9.2], rtol=0.02)
    assert zn["gains"][1] == pytest.approx(zn["Kc"][0] / zn["tauI"][0]) and zn["gains"][2] == 0


def test_zn_signs_follow_process_gains():
    for key in ("VL", "WW", "OR"):
        pl = toolkit.load_plant(key)
        zn = ziegler_nichols(pl)
        assert np.all(np.sign(zn["Kc"]) == np.sign(np.diag(pl.dcgain())))
        assert np.all(zn["Ku"] > 0) and np.all(zn["Pu"] > 0)


def test_blt_wood_berry_matches_luyben():
    b = blt(toolkit.load_plant("WB"))
    assert b["F"] == pytest.approx(2.55, rel=0.02)
    np.testing.assert_allclose(b["Kc"], [0.375, -0.075], rtol=0.02)
    np.testing.assert_allclose(b["tauI"], [8.29, 23.6], rtol=0.02)
    assert b["Lcm_db"] == pytest.approx(4.0, abs=1e-6) and b["stable"]


@pytest.mark.slow
def test_blt_three_by_three_hits_6_db():
    pl = toolkit.load_plant("OLMR")
    b = blt(pl)
    assert b["Lcm_db"] == pytest.approx(6.0, abs=1e-6) and b["stable"] and b["F"] > 1
    assert luyben_lcm(pl, b["zn"]["gains"])[0] > 6.0
