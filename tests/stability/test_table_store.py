"""The stability guard's tables on disk: the same bits as computed, keyed on what they depend on."""

import dataclasses

import numpy as np
import pytest

from toolkit.plants.registry import load_plant
from toolkit.stability import cache, contour, contour_samples, contour_values, table_store, winding_count


@pytest.fixture
def store(tmp_path, monkeypatch):
    """A private cache folder, every table stored however fast it was computed, and no tables in
    memory from an earlier test."""
    monkeypatch.setenv("TOOLKIT_CACHE", str(tmp_path))
    monkeypatch.setattr(contour, "STORE_SECONDS", 0.0)
    cache.clear()
    yield tmp_path
    cache.clear()


def _fresh(plant, Tf, shift, gains):
    """From an empty memory: the contour's samples, F at each of ``gains`` and their counts, as bytes."""
    cache.clear()
    s, bounds = contour_samples(plant, Tf, shift)
    out = [s.tobytes(), bounds.tobytes()]
    for g in gains:
        out += [contour_values(plant, g, Tf, shift).tobytes(), repr(winding_count(plant, g, Tf, shift))]
    return out


def _gains(plant):
    sign = np.sign(np.repeat([plant[i, i].gain for i in range(plant.shape[0])], 3))
    # a stabilizing PID, a larger one, and one whose count refines (which reads the blocks' bounds)
    return [np.tile([0.5, 0.02, 0.1], plant.shape[0]) * sign, np.tile([3.0, 0.3, 1.0], plant.shape[0]) * sign,
            np.tile([40.0, 2.0, 0.0], plant.shape[0]) * sign]


def _no_compute(*args, **kwargs):
    raise AssertionError("the tables were computed, not loaded")


@pytest.mark.parametrize("key", ["OR", "OLMR"])
def test_stored_tables_are_the_computed_bits(store, key, monkeypatch):
    """Computed (and stored), then loaded in a fresh state: the contour's samples, F and the counts are
    the same bytes, for the plain and the shifted contour and with a derivative filter."""
    plant = load_plant(key)
    gains = _gains(plant)
    for Tf, shift in ((0.0, 0.0), (0.1, 0.0), (0.0, 1.0 / plant.horizon)):
        first = _fresh(plant, Tf, shift, gains)
        files = sorted(p.name for p in (store / "tables").iterdir())
        with monkeypatch.context() as m:
            m.setattr(contour, "plant_response", _no_compute)      # G on the contour: not computed
            cache.clear()
            s, _ = contour_samples(plant, Tf, shift)
        assert _fresh(plant, Tf, shift, gains) == first, (key, Tf, shift)
        assert sorted(p.name for p in (store / "tables").iterdir()) == files
    # the minors do not depend on the filter: one file per plant and shift
    assert len(list((store / "tables").iterdir())) == 2


def test_the_key_follows_the_plant_and_the_code(store, tmp_path):
    """Another delay, another shift or another source file: another key; the same ones: the same key."""
    plant = load_plant("WB")
    el = plant.elements[0][0]
    other = dataclasses.replace(plant, elements=((dataclasses.replace(el, delay=el.delay + 1e-12),
                                                  *plant.elements[0][1:]), *plant.elements[1:]))
    src = tmp_path / "code.py"
    src.write_text("x = 1\n")
    k = table_store.table_key("t", plant, 0.0, source=src)
    assert k == table_store.table_key("t", load_plant("WB"), 0.0, source=src)
    assert k != table_store.table_key("t", other, 0.0, source=src)
    assert k != table_store.table_key("t", plant, 0.01, source=src)
    src.write_text("x = 2\n")
    assert k != table_store.table_key("t", plant, 0.0, source=src)


def test_an_unreadable_file_is_computed_again_and_replaced(store):
    """A truncated file (a crash of a foreign writer) is not loaded: the tables are recomputed, with
    the same bits, and the file is written again."""
    plant = load_plant("WB")
    first = _fresh(plant, 0.0, 0.0, _gains(plant))
    (path,) = (store / "tables").iterdir()
    path.write_bytes(path.read_bytes()[:1000])
    assert _fresh(plant, 0.0, 0.0, _gains(plant)) == first
    assert table_store.load_tables(path.stem) is not None


def test_tables_of_another_grid_are_not_used(store):
    """A stored file whose grid digest is not the contour's (other code computed it) is ignored."""
    plant = load_plant("WB")
    first = _fresh(plant, 0.0, 0.0, _gains(plant))
    (path,) = (store / "tables").iterdir()
    z = table_store.load_tables(path.stem)
    z["grid"] = np.zeros_like(z["grid"])
    z["minors"] = z["minors"] * 2.0
    assert table_store.save_tables(path.stem, z)
    assert _fresh(plant, 0.0, 0.0, _gains(plant)) == first


def test_an_unwritable_cache_leaves_the_tables_in_memory(tmp_path, monkeypatch):
    """TOOLKIT_CACHE on a file (no folder can be made there): the verdict is computed as before."""
    plant = load_plant("WB")
    want = _fresh(plant, 0.0, 0.0, _gains(plant))
    blocker = tmp_path / "file"
    blocker.write_text("")
    monkeypatch.setenv("TOOLKIT_CACHE", str(blocker))
    monkeypatch.setattr(contour, "STORE_SECONDS", 0.0)
    assert table_store.save_tables("abc", {"x": np.zeros(2)}) is False
    assert table_store.load_tables("abc") is None
    assert _fresh(plant, 0.0, 0.0, _gains(plant)) == want
    assert cache.stats()["kinds"]["stacked contour"] == 1
    cache.clear()


def test_tables_computed_faster_than_the_threshold_stay_in_memory(store, monkeypatch):
    """Below STORE_SECONDS of computing (a robust set's many small model plants) nothing is written."""
    monkeypatch.setattr(contour, "STORE_SECONDS", 1e9)
    plant = load_plant("WB")
    _fresh(plant, 0.0, 0.0, _gains(plant))
    assert not (store / "tables").exists()
