import pytest

import toolkit
from toolkit import PlantError, load_plant

RGA11 = {"WB": 2.0094, "VL": 1.6254, "WW": 2.6875, "OR": 0.7087}


@pytest.mark.parametrize("alias, key", [("wood-berry", "WB"), ("WB", "WB"), ("vinante-luyben", "VL"),
                                        ("VL", "VL"), ("wardle-wood", "WW"), ("ogunnaike-ray", "OR"),
                                        ("or", "OR")])
def test_aliases(alias, key):
    assert load_plant(alias).key == key


@pytest.mark.parametrize("key, T", [("WB", 100), ("VL", 100), ("WW", 500), ("OR", 100)])
def test_paper_plants(key, T):
    p = load_plant(key)
    assert p.shape == (2, 2) and p.horizon == T and p.reference
    lam = p.rga()
    assert lam[0, 0] == pytest.approx(RGA11[key], abs=5e-5)
    assert lam[0, 1] == pytest.approx(1 - RGA11[key], abs=5e-5)


def test_unknown_plant_message():
    with pytest.raises(PlantError, match="unknown plant 'nope'.*WB"):
        load_plant("nope")


def test_paper_plants_listed():
    assert set(toolkit.PAPER_PLANTS) <= set(toolkit.plant_names())
