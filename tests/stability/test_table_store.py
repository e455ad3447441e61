"""The stability guard's tables on disk: the same bits as computed, keyed on what they depend on."""

import dataclasses

import numpy as np
import pytest

from toolkit.stability import contour, nyquist, tables
from toolkit.stability import table_store
from toolkit.plants.registry import load_plant


@pytest.fixture
def cache(tmp_path, monkeypatch):
    """A private cache folder, every table stored however fast it was computed, and no in-memory
    stacked contours of an earlier test."""
    monkeypatch.setenv("TOOLKIT_CACHE", str(tmp_path))
    monkeypatch.setattr(contour, "STORE_SECONDS", 0.0)
    contour._STACK_CACHE.clear()
    tables._BY_ID.clear()
    yield tmp_path
    contour._STACK_CACHE.clear()
    tables._BY_ID.clear()


def _fresh_stack(plant, Tf, shift):
    contour._STACK_CACHE.clear()
    tables._BY_ID.clear()
    return contour._stacked_contour(plant, Tf, shift)


def _arrays(stack):
    t, s, d, recip, minors, bounds, blocks, _ = stack
    out = [t, s, minors, bounds, *recip[:5], recip[5][1], np.array([recip[5][0], recip[5][2]]), *blocks]
    return out + ([] if d is None else [d])


def _same(a, b):
    return len(a) == len(b) and all(x.dtype == y.dtype and x.shape == y.shape and
                                    np.ascontiguousarray(x).tobytes() == np.ascontiguousarray(y).tobytes()
                                    for x, y in zip(a, b))


def _no_compute(*args, **kwargs):
    raise AssertionError("the tables were computed, not loaded")


@pytest.mark.parametrize("key", ["OR", "OLMR"])
def test_stored_tables_are_the_computed_bits(cache, key, monkeypatch):
    """Computed (and stored), then loaded in a fresh state: every array of the stacked contour is the
    same bytes, for the plain and the shifted contour and with a derivative filter, and so is a count."""
    plant = load_plant(key)
    g = np.tile([0.5, 0.02, 0.1], plant.shape[0]) * np.sign(np.repeat([plant[i, i].gain
                                                                         for i in range(plant.shape[0])], 3))
    for Tf, shift in ((0.0, 0.0), (0.1, 0.0), (0.0, 1.0 / plant.horizon)):
        tables._memo(plant)                       # (the plant's memo is rebuilt below too)
        first = _fresh_stack(plant, Tf, shift)
        w_first = nyquist._winding(plant, g, Tf, shift)
        files = sorted(p.name for p in (cache / "tables").iterdir())
        with monkeypatch.context() as m:
            m.setattr(contour, "_principal_minors", _no_compute)
            m.setattr(contour, "_contour", _no_compute)
            again = _fresh_stack(plant, Tf, shift)
        assert again is not first and _same(_arrays(first), _arrays(again)), (key, Tf, shift)
        assert repr(nyquist._winding(plant, g, Tf, shift)) == repr(w_first)
        assert sorted(p.name for p in (cache / "tables").iterdir()) == files
    # the minors do not depend on the filter: one file per plant and shift
    assert len(list((cache / "tables").iterdir())) == 2


def test_the_key_follows_the_plant_and_the_code(cache, tmp_path):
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


def test_an_unreadable_file_is_computed_again_and_replaced(cache):
    """A truncated file (a crash of a foreign writer) is not loaded: the tables are recomputed, with
    the same bits, and the file is written again."""
    plant = load_plant("WB")
    first = _fresh_stack(plant, 0.0, 0.0)
    (path,) = (cache / "tables").iterdir()
    path.write_bytes(path.read_bytes()[:1000])
    again = _fresh_stack(plant, 0.0, 0.0)
    assert _same(_arrays(first), _arrays(again))
    assert table_store.load_tables(path.stem) is not None


def test_tables_of_another_grid_are_not_used(cache):
    """A stored file whose grid digest is not the contour's (other code computed it) is ignored."""
    plant = load_plant("WB")
    first = _fresh_stack(plant, 0.0, 0.0)
    key = contour._tables_key(plant, 0.0)
    z = table_store.load_tables(key)
    z["grid"] = np.zeros_like(z["grid"])
    z["minors"] = z["minors"] * 2.0
    assert table_store.save_tables(key, z)
    assert _same(_arrays(first), _arrays(_fresh_stack(plant, 0.0, 0.0)))


def test_an_unwritable_cache_leaves_the_tables_in_memory(tmp_path, monkeypatch):
    """TOOLKIT_CACHE on a file (no folder can be made there): the verdict is computed as before."""
    blocker = tmp_path / "file"
    blocker.write_text("")
    monkeypatch.setenv("TOOLKIT_CACHE", str(blocker))
    plant = load_plant("WB")
    assert table_store.save_tables("abc", {"x": np.zeros(2)}) is False
    assert table_store.load_tables("abc") is None
    stack = _fresh_stack(plant, 0.0, 0.0)
    assert stack[4].shape[1] == stack[5][-1]
    contour._STACK_CACHE.clear()
    tables._BY_ID.clear()


def test_tables_computed_faster_than_the_threshold_stay_in_memory(cache, monkeypatch):
    """Below STORE_SECONDS of computing (a robust set's many small model plants) nothing is written."""
    monkeypatch.setattr(contour, "STORE_SECONDS", 1e9)
    _fresh_stack(load_plant("WB"), 0.0, 0.0)
    assert not (cache / "tables").exists()


def test_a_robust_sets_models_keep_their_tables_in_memory(monkeypatch):
    """More model plants than the old per-count caches held (33 in the robust study): asking each in
    turn, again and again, builds each one's stacked contour once."""
    import toolkit
    ms = toolkit.ModelSet.box("WB", 0.05, sample="lhs", n=20, seed=0)
    plants = [load_plant("WB"), *ms.plants]
    assert len({id(p) for p in plants}) > 17
    contour._STACK_CACHE.clear()
    built = []
    real = contour._assemble_stack
    monkeypatch.setattr(contour, "_assemble_stack", lambda *a: built.append(1) or real(*a))
    for _ in range(3):
        for p in plants:
            contour._stacked_contour(p, 0.0, 0.0)
    assert len(built) == len(plants)


def test_the_stack_cache_drops_the_least_recently_used_beyond_its_bytes(monkeypatch):
    """STACK_CACHE_BYTES bounds the memory: beyond it the oldest stacked contours go first."""
    plants = [load_plant(k) for k in ("WB", "VL", "WW")]
    contour._STACK_CACHE.clear()
    sizes = []
    for p in plants:
        sizes.append(contour._stack_entry(p, 0.0, 0.0)[1])
    assert len(contour._STACK_CACHE) == 3
    monkeypatch.setattr(contour, "STACK_CACHE_BYTES", sizes[1] + sizes[2])
    contour._stacked_contour(plants[1], 0.0, 0.0)             # VL now the most recent
    contour._stacked_contour(load_plant("OR"), 0.0, 0.0)
    kept = {k[0] for k in contour._STACK_CACHE}
    tokens = [tables._memo(p)["token"] for p in plants]
    assert tokens[0] not in kept and tokens[1] in kept
    assert sum(e[1] for e in contour._STACK_CACHE.values()) <= contour.STACK_CACHE_BYTES
    contour._STACK_CACHE.clear()
