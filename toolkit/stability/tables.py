"""The stability stage's per-plant caches: what the verdicts compute once per plant and reuse.

A :class:`~toolkit.Plant` is a frozen dataclass whose hash walks all its elements; the verdicts
look their plant's tables up several times per call, so they are kept per plant *object*
(:func:`_memo`, looked up by identity).
"""

from __future__ import annotations

import itertools

#: Plants whose gain-independent values are kept (:func:`_memo`, and the caches keyed on plants): more
#: than the models a robust problem asks in turn (the robust study's 33).
MEMO_PLANTS = 256

_BY_ID: dict = {}

_TOKENS = itertools.count()


def _memo(plant) -> dict:
    """A dict kept per plant *object* (looked up by identity) for the gain-independent values the
    verdict reads on every call: a :class:`~toolkit.Plant` is a frozen dataclass whose hash walks
    all its elements, several times per verdict through the caches keyed on it. Its ``"token"`` is
    unique to the object for the life of the process (it stands for the plant in cache keys)."""
    hit = _BY_ID.get(id(plant))
    if hit is None or hit[0] is not plant:
        if len(_BY_ID) > MEMO_PLANTS:
            _BY_ID.clear()
        hit = (plant, {"token": next(_TOKENS)})
        _BY_ID[id(plant)] = hit
    return hit[1]


def _keep(cache: dict, key, value, limit: int):
    """Put ``value`` in one of this module's caches, emptied first when it holds more than ``limit``
    entries (the verdicts ask for the values of a few plants at a time); returns ``value``."""
    if len(cache) > limit:
        cache.clear()
    cache[key] = value
    return value
