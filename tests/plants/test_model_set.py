"""ModelSet: boxes of perturbations (corners, Latin hypercube), explicit lists, excluded models."""

import numpy as np
import pytest

from toolkit.plants import ModelSet, PlantError, load_plant
from toolkit.plants.model_set import MAX_CORNERS, box_parameters, lhs, perturbed


def test_wb_parameters_and_all_corners():
    wb = load_plant("WB")
    params = box_parameters(wb, ("gain", "delay"))
    assert len(params) == 8 and params[:2] == [(0, 0, "gain"), (0, 0, "delay")]
    ms = ModelSet.box(wb, 0.2)
    assert ms.kind == "corners" and ms.seed is None
    assert ms.requested == 256
    assert len(ms) + len(ms.excluded) == 257          # the nominal plus every corner
    assert ms.plants[0] is wb and ms.factors[0] == {}
    # every kept corner multiplies each parameter by 0.8 or 1.2
    for f in ms.factors[1:]:
        assert set(np.round(list(f.values()), 12).tolist()) <= {0.8, 1.2}


def test_excluded_models_are_those_whose_steady_state_sign_flips():
    wb = load_plant("WB")
    sign0 = np.sign(np.linalg.det(wb.dcgain()))
    ms = ModelSet.box(wb, 0.2)
    assert ms.excluded, "at +-20 % some WB corners flip det G(0)"
    for e in ms.excluded:
        assert np.sign(np.linalg.det(e.plant.dcgain())) != sign0
        assert e.reason == "det G(0) changes sign"
    for p in ms.plants:
        assert np.sign(np.linalg.det(p.dcgain())) == sign0
    d = ms.describe()
    assert d["excluded"] == len(ms.excluded) and d["excluded_reasons"] == {"det G(0) changes sign": len(ms.excluded)}
    assert d["size"] == len(ms) and d["drawn"] == 256


def test_random_corners_and_lhs_are_seeded():
    a = ModelSet.box("WB", 0.2, sample="corners", n=16, seed=1)
    b = ModelSet.box("WB", 0.2, sample="corners", n=16, seed=1)
    c = ModelSet.box("WB", 0.2, sample="corners", n=16, seed=2)
    assert a.factors == b.factors and a.factors != c.factors
    assert a.requested == 16 and a.seed == 1
    s1 = ModelSet.box("WB", 0.1, ("gain", "delay", "lag"), sample="lhs", n=40, seed=5)
    s2 = ModelSet.box("WB", 0.1, ("gain", "delay", "lag"), sample="lhs", n=40, seed=5)
    assert [p for p in s1.plants] == [p for p in s2.plants]
    vals = np.array([list(f.values()) for f in s1.factors[1:]])
    assert np.all(vals >= 0.9 - 1e-12) and np.all(vals <= 1.1 + 1e-12)


def test_lhs_has_one_point_per_stratum():
    x = lhs(np.random.default_rng(0), 50, 3)
    assert x.shape == (50, 3)
    strata = np.floor((x + 1) / 2 * 50).astype(int)
    for c in range(3):
        assert sorted(strata[:, c]) == list(range(50))


def test_lag_perturbation_scales_time_constants_not_the_steady_state():
    wb = load_plant("WB")
    p = perturbed(wb, {(0, 0, "lag"): 1.5, (1, 1, "delay"): 0.5})
    assert p[0, 0].den == pytest.approx((16.7 * 1.5, 1.0))
    assert p[0, 0].dcgain == pytest.approx(wb[0, 0].dcgain)
    assert p[1, 1].delay == pytest.approx(wb[1, 1].delay * 0.5)
    assert p[0, 1] == wb[0, 1]


def test_per_kind_sizes():
    ms = ModelSet.box("WB", {"gain": 0.1, "delay": 0.3}, sample="corners", n=8, seed=0)
    for f in ms.factors[1:]:
        for (i, j, kind), v in f.items():
            assert abs(v - 1) == pytest.approx(0.1 if kind == "gain" else 0.3)


def test_explicit_list_keeps_order_and_checks_shape():
    wb = load_plant("WB")
    other = perturbed(wb, {(0, 0, "gain"): 1.1})
    ms = ModelSet.from_plants(wb, [other, "WB"])
    assert len(ms) == 3 and ms.kind == "list" and ms.factors[1] is None
    with pytest.raises(PlantError, match="3x3"):
        ModelSet.from_plants(wb, ["OLMR"])


@pytest.mark.parametrize("kwargs, match", [
    (dict(size=0.0), "in \\(0, 1\\)"),
    (dict(size=1.5), "in \\(0, 1\\)"),
    (dict(perturb=("gain", "tau")), "unknown perturbation 'tau'"),
    (dict(perturb=()), "at least one"),
    (dict(sample="grid"), "sample must be one of"),
    (dict(sample="lhs"), "needs its size n"),
    (dict(sample="lhs", n=0), "n must be an integer"),
    (dict(seed=-1), "seed must be a non-negative"),
    (dict(size={"gain": 0.1}), "no relative size for 'delay'"),
])
def test_bad_boxes_are_one_line_value_errors(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ModelSet.box("WB", **kwargs)


def test_too_many_corners_is_refused_with_the_alternative():
    with pytest.raises(ValueError, match="corners:N"):
        ModelSet.box("OLMR", 0.2)      # 18 gains and delays: 2**18 corners
    assert 2 ** 18 > MAX_CORNERS
    assert len(ModelSet.box("OLMR", 0.2, sample="corners", n=4, seed=0)) >= 1


def test_extended_appends_models_of_another_draw_and_records_its_seed():
    base = ModelSet.box("WB", 0.2, sample="corners", n=3, seed=4)
    search = ModelSet.box("WB", 0.2, sample="lhs", n=6, seed=9)
    ext = base.extended(search, [5, 2])
    assert len(ext) == len(base) + 2 and ext.plants[:len(base)] == base.plants
    assert ext.plants[len(base):] == (search.plants[5], search.plants[2])
    assert ext.factors[len(base):] == (search.factors[5], search.factors[2])
    assert [a["index"] for a in ext.added] == [len(base), len(base) + 1]
    assert [a["drawn_index"] for a in ext.added] == [int(search.plants[5].name.rsplit(" ", 1)[1]),
                                                     int(search.plants[2].name.rsplit(" ", 1)[1])]
    assert ext.added[0]["source"] == {"kind": "lhs", "seed": 9} and ext.added[0]["label"] == search.model_label(5)
    assert ext.model_label(len(base)) == search.model_label(5)
    # the original draw stays what it was; the seeds of both draws are recorded
    assert (ext.kind, ext.seed, ext.requested, ext.excluded) == (base.kind, 4, 3, base.excluded)
    assert base.seeds == (4,) and ext.seeds == (4, 9) and base.added == ()
    d = ext.describe()
    assert d["seeds"] == [4, 9] and d["size"] == len(ext) and len(d["added"]) == 2
    assert "seeds" not in base.describe() and "added" not in base.describe()
    # checked against a draw without taking a model: the seed alone is recorded
    assert base.extended(search).seeds == (4, 9) and len(base.extended(search)) == len(base)


def test_extended_refuses_another_plant_or_a_bad_index():
    base = ModelSet.box("WB", 0.2, sample="corners", n=2, seed=1)
    with pytest.raises(ValueError, match="another nominal plant"):
        base.extended(ModelSet.box("VL", 0.2, sample="lhs", n=2, seed=2), [1])
    search = ModelSet.box("WB", 0.2, sample="lhs", n=2, seed=2)
    for k in (0, len(search)):
        with pytest.raises(ValueError, match="outside 1.."):
            base.extended(search, [k])
