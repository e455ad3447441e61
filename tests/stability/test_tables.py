"""The stability stage's one cache (toolkit.stability.tables): bounded, least recently used first,
thread-safe, and invisible in the verdicts."""

import threading

import numpy as np

import toolkit
from toolkit.plants.registry import load_plant
from toolkit.stability import TableCache, cache, is_stable, nyquist_stable, winding_count


class _Owner:
    """A stand-in for a plant: the cache knows owners by identity only."""


def test_contour_cache_does_not_change_the_verdict(problems, paper_gains):
    """The plant's response on the contour is cached per plant: a second call, and a call after
    clearing the cache, give the same count to the last bit."""
    plant, g = problems["OR"].loop.plant, paper_gains["OR"]["ga"]
    a = nyquist_stable(plant, g)
    cache.clear()
    b = nyquist_stable(plant, g)
    c = nyquist_stable(plant, g)
    assert a["winding"] == b["winding"] == c["winding"] and np.array_equal(a["w"], c["w"])


def test_least_recently_used_goes_first_beyond_the_bytes():
    """Beyond max_bytes the entry asked longest ago is dropped (an owner with it, when it was its last);
    the entry just added stays however large."""
    tc = TableCache(max_bytes=250)
    a, b, c = _Owner(), _Owner(), _Owner()
    tc.get(a, "t", (), np.zeros, 10)                   # 80 bytes each
    tc.get(b, "t", (), np.zeros, 10)
    tc.get(a, "t", (), np.zeros, 10)                   # a is now the most recent
    tc.get(c, "t", (), np.zeros, 10)
    tc.get(c, "u", (), np.zeros, 10)                   # 320 > 250: b goes
    st = tc.stats()
    assert tc.peek(b, "t", ()) is None and tc.peek(a, "t", ()) is not None
    assert st["entries"] == 3 and st["bytes"] == 240 and st["plants"] == 2
    big = tc.get(a, "big", (), np.zeros, 1000)
    assert tc.peek(a, "big", ()) is big and tc.stats()["entries"] == 1


def test_the_entry_bound_and_the_counters():
    """max_entries bounds the count the same way; hits and misses count lookups; clear() empties the
    cache and starts the counters again."""
    tc = TableCache(max_entries=3)
    o = _Owner()
    built = []
    for k in range(5):
        tc.get(o, "t", k, lambda k=k: built.append(k) or k)
    assert tc.get(o, "t", 4, None) == 4 and tc.get(o, "t", 3, None) == 3
    st = tc.stats()
    assert built == [0, 1, 2, 3, 4] and st["entries"] == 3 and st["hits"] == 2 and st["misses"] == 5
    assert st["kinds"] == {"t": 3} and st["max_entries"] == 3
    assert tc.get(o, "t", 0, lambda: "again") == "again"         # 0 was dropped: built anew
    tc.clear()
    assert tc.stats()["entries"] == tc.stats()["hits"] == tc.stats()["misses"] == tc.stats()["bytes"] == 0


def test_owners_are_known_by_identity():
    """Two equal plants built apart have tables of their own (a plant's hash walks all its elements),
    with the same bits."""
    tc = TableCache()
    p, q = load_plant("WB"), load_plant("WB")
    assert p == q and p is not q
    tc.get(p, "t", (), object)
    tc.get(q, "t", (), object)
    assert tc.stats()["plants"] == 2 and tc.peek(p, "t", ()) is not tc.peek(q, "t", ())
    g = np.array([0.8, 0.05, 0.3, -0.2, -0.01, -0.1])
    cache.clear()
    assert repr(winding_count(p, g)) == repr(winding_count(q, g)) and cache.stats()["plants"] == 2


def test_threads_share_one_value_and_the_books_balance():
    """Threads asking for the same entries get the same objects; entries and bytes add up."""
    tc = TableCache(max_bytes=10 ** 9)
    owners = [_Owner() for _ in range(4)]
    got = [[] for _ in range(8)]

    def work(i):
        for r in range(200):
            for k, o in enumerate(owners):
                got[i].append(tc.get(o, "t", r % 7, np.full, 16, float(k)))

    threads = [threading.Thread(target=work, args=(i,)) for i in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for other in got[1:]:
        assert all(x is y for x, y in zip(got[0], other))
    st = tc.stats()
    assert st["entries"] == 28 and st["bytes"] == 28 * 128 and st["plants"] == 4
    assert st["misses"] >= 28


def test_a_tiny_bound_changes_no_verdict(monkeypatch, paper_gains):
    """With room for one table only every verdict rebuilds what it needs: the same verdicts and counts."""
    cases = [(toolkit.Problem(k, backend="vm"), np.asarray(paper_gains[k]["ca"], dtype=float) * s)
             for k in ("WB", "VL") for s in (1.0, -1.0, 3.0)]
    want = [(is_stable(p, g), repr(winding_count(p.loop.plant, g))) for p, g in cases]
    monkeypatch.setattr(cache, "max_bytes", 1)
    cache.clear()
    assert [(is_stable(p, g), repr(winding_count(p.loop.plant, g))) for p, g in cases] == want
    assert cache.stats()["entries"] == 1
    monkeypatch.undo()
    cache.clear()


def test_a_robust_sets_models_keep_their_tables_in_memory():
    """More model plants than the old per-count caches held (33 in the robust study): asking each in
    turn, again and again, builds each one's stacked contour once."""
    ms = toolkit.ModelSet.box("WB", 0.05, sample="lhs", n=20, seed=0)
    plants = [load_plant("WB"), *ms.plants]
    assert len({id(p) for p in plants}) > 17
    g = np.array([0.8, 0.05, 0.3, -0.2, -0.01, -0.1])
    cache.clear()
    for p in plants:
        winding_count(p, g)
    first = cache.stats()
    for _ in range(2):
        for p in plants:
            winding_count(p, g)
    again = cache.stats()
    assert first["kinds"]["stacked contour"] == len(plants) and again["misses"] == first["misses"]
    assert again["hits"] > first["hits"]
