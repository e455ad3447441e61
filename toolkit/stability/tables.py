"""The stability stage's one cache: every table the verdicts compute once per plant and reuse.

The verdicts of :mod:`toolkit.stability` read, on every call, values that depend on the plant and
not on the gains: ``G`` and its principal minors on the Nyquist contour, the real-axis screen's
samples, the plant's high-frequency structure, the sampled loop's one-step Jacobian, and a few
smaller tables (the neutral test's powers, its verdicts cached on the derivative gains). They are
all kept in :data:`cache`, one :class:`TableCache`: bounded in bytes and in entries, least recently
used dropped first, one lock. ``toolkit.stability.cache.clear()`` empties it and
``toolkit.stability.cache.stats()`` says what it holds.

A :class:`~toolkit.Plant` is a frozen dataclass whose hash walks all its elements; a verdict looks
its plant's tables up several times, so the cache knows a plant by its *object* (a token per
object, unique for the life of the process), not by its value: two equal plants built apart have
tables of their own, with the same bits.
"""

from __future__ import annotations

import itertools
import sys
import threading
from collections import OrderedDict

import numpy as np

__all__ = ["TableCache", "cache", "CACHE_BYTES", "CACHE_ENTRIES"]

#: Bytes of tables kept (:attr:`TableCache.max_bytes`): a robust problem asks for the verdicts of tens of
#: model plants in turn (33 in the robust study), each with tables of its own (about 1 MB on the paper's
#: plants, 25 MB on TY for the stacked contour alone).
CACHE_BYTES = 256 * 2 ** 20
#: Entries kept (:attr:`TableCache.max_entries`): the neutral test's verdicts are small and many (one
#: per vector of derivative gains), and each costs more than its bytes say.
CACHE_ENTRIES = 16384


def _nbytes(value) -> int:
    """Bytes of ``value``: its arrays' data (in tuples, lists and dicts too), a CasADi function by its
    instructions, anything else by ``sys.getsizeof``."""
    if isinstance(value, np.ndarray):
        return int(value.nbytes)
    if isinstance(value, (tuple, list)):
        return sys.getsizeof(value) + sum(_nbytes(v) for v in value)
    if isinstance(value, dict):
        return sys.getsizeof(value) + sum(_nbytes(v) for v in value.values())
    n_instructions = getattr(value, "n_instructions", None)
    if callable(n_instructions):
        try:
            return 32 * int(n_instructions())       # an SX function: a few words per instruction
        except Exception:
            pass
    return sys.getsizeof(value)


class TableCache:
    """Tables computed once per plant, kept under one policy: least recently used dropped first.

    Parameters
    ----------
    max_bytes : int
        Bound on the bytes of the kept tables (as :func:`_nbytes` counts them); beyond it the least
        recently used entries go first. The entry just added is always kept, however large.
    max_entries : int
        Bound on the number of entries, enforced the same way.

    Attributes
    ----------
    max_bytes, max_entries : int
        The bounds (may be changed; they apply from the next addition).

    Notes
    -----
    An entry is ``(owner, kind, key) -> value``: ``owner`` a plant object (or None for a table that
    depends on no plant), ``kind`` a name (``"stacked contour"``, ``"contour"``, ``"minors"``,
    ``"real-axis samples"``, ``"real-axis ends"``, ``"element groups"``, ``"high-frequency
    structure"``, ``"one-step jacobian"``, ``"neutral verdict"``, ``"exponents"``, ``"powers"``,
    ``"real segment"``, ``"determinant segment"``) and ``key`` the parameters. Values are built
    outside the lock (a stacked contour takes a quarter of a second on TY; building it may look up
    other tables); when two threads build the same entry, both get the one added first. Adding and
    dropping take the lock; a hit does not (see :meth:`get`), so the hit count of :meth:`stats` may
    miss a few hits that threads raced for; every other figure is exact. A plant is
    forgotten when its last entry is dropped. Every value is a pure function of its owner and key,
    so what is kept changes no result, only the time to reach it.
    """

    def __init__(self, max_bytes: int = CACHE_BYTES, max_entries: int = CACHE_ENTRIES):
        self.max_bytes = int(max_bytes)
        self.max_entries = int(max_entries)
        self._lock = threading.Lock()
        self._tokens = itertools.count()
        self._clear()

    def _clear(self) -> None:
        self._plants: dict = {}             # id(plant) -> (plant, token); the plant kept alive
        self._held: dict = {}               # token -> [entries, id(plant)]
        self._entries: OrderedDict = OrderedDict()   # (token, kind, key) -> (value, nbytes)
        self._bytes = 0
        self._hits = 0
        self._misses = 0

    def _register(self, owner):
        """The token of a plant the cache does not know yet (or of None: None)."""
        if owner is None:
            return None
        with self._lock:
            hit = self._plants.get(id(owner))
            if hit is None or hit[0] is not owner:
                hit = (owner, next(self._tokens))
                self._plants[id(owner)] = hit
                self._held[hit[1]] = [0, id(owner)]
            return hit[1]

    def get(self, owner, kind: str, key, build, *args):
        """The value of ``(owner, kind, key)``, built by ``build(*args)`` and kept on a miss.

        Parameters
        ----------
        owner : Plant or None
            Known by identity.
        kind : str
            Which table.
        key : hashable
            Its parameters.
        build : callable
            ``build(*args) -> value``, called outside the lock.
        *args
            Passed to ``build`` (so that a hit creates no closure).

        Returns
        -------
        object
            The kept value (the one another thread added first, if it did).
        """
        # the hot path of every verdict (several lookups per verdict): a hit takes no lock. Each of
        # dict.get, OrderedDict.get and move_to_end is one atomic step under the interpreter lock, so a
        # hit sees an entry whole, and one that another thread drops between the two is still a good value.
        known = self._plants.get(id(owner))
        token = known[1] if known is not None and known[0] is owner else self._register(owner)
        k = (token, kind, key)
        hit = self._entries.get(k)
        if hit is not None:
            try:
                self._entries.move_to_end(k)
            except KeyError:
                pass
            self._hits += 1
            return hit[0]
        with self._lock:
            self._misses += 1
        value = build(*args)
        size = _nbytes(value)
        with self._lock:
            hit = self._entries.get(k)
            if hit is not None:
                self._entries.move_to_end(k)
                return hit[0]
            if token is not None and token not in self._held:     # cleared meanwhile: register again
                self._plants[id(owner)] = (owner, token)
                self._held[token] = [0, id(owner)]
            self._entries[k] = (value, size)
            self._bytes += size
            if token is not None:
                self._held[token][0] += 1
            while (self._bytes > self.max_bytes or len(self._entries) > self.max_entries) and len(self._entries) > 1:
                self._drop_oldest()
        return value

    def peek(self, owner, kind: str, key):
        """The kept value of ``(owner, kind, key)`` or None, without building or counting it.

        Parameters
        ----------
        owner : Plant or None
        kind : str
        key : hashable

        Returns
        -------
        object or None
        """
        if owner is not None:
            known = self._plants.get(id(owner))
            if known is None or known[0] is not owner:
                return None
        k = (None if owner is None else known[1], kind, key)
        with self._lock:
            hit = self._entries.get(k)
            return None if hit is None else hit[0]

    def _drop_oldest(self) -> None:
        (token, _, _), (_, size) = self._entries.popitem(last=False)
        self._bytes -= size
        if token is not None:
            held = self._held[token]
            held[0] -= 1
            if held[0] == 0:
                del self._held[token]
                del self._plants[held[1]]

    def clear(self) -> None:
        """Drop every table and forget every plant; the counters start again from zero.

        Returns
        -------
        None
        """
        with self._lock:
            self._clear()

    def stats(self) -> dict:
        """What the cache holds and how it served.

        Returns
        -------
        dict
            ``hits``, ``misses`` (lookups since the last :meth:`clear`), ``entries``, ``bytes``,
            ``plants`` (plants with an entry), ``max_bytes``, ``max_entries`` and ``kinds``
            (``{kind: entries}``).
        """
        with self._lock:
            kinds: dict = {}
            for _, kind, _ in self._entries:
                kinds[kind] = kinds.get(kind, 0) + 1
            return {"hits": self._hits, "misses": self._misses, "entries": len(self._entries),
                    "bytes": int(self._bytes), "plants": len(self._held), "max_bytes": self.max_bytes,
                    "max_entries": self.max_entries, "kinds": kinds}


#: The stability stage's tables, for every verdict in the process.
cache = TableCache()
