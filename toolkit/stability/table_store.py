"""Gain-independent tables of the stability guard, kept on disk between processes.

The Nyquist count of :func:`toolkit.stability.is_stable` reads, on every verdict, the plant's
principal minors on the contour and a few arrays derived from the contour's samples
(:func:`~toolkit.stability.contour._stacked_contour`). They depend on the plant only, yet take a
quarter of a second on the larger catalogue plants (TY: 129,078 samples, a 3 x 3 determinant and
the plant's response at each), which every new process (a study's worker, a benchmark) paid on its
first verdict. They are stored next to the compiled libraries (``<cache>/tables/<key>.npz``,
:func:`toolkit.codegen.cache_dir`) and loaded instead.

The key hashes everything the tables' bits depend on: the plant's elements (their numbers as
exact hexadecimal floats), the contour's shift, the source of the module that
computes them, numpy's version, and the CPU (numpy and its LAPACK choose their kernels by CPU). A
file is written to a private name and published by an atomic rename, so a concurrent process
loads all of it or nothing; one that cannot be read is computed again and replaced. Where the cache
cannot be written the tables are computed and kept in memory only.
"""

from __future__ import annotations

import hashlib
import logging
import os
import platform
import tempfile
from pathlib import Path

import numpy as np

from ..codegen import cache_dir, cpu_tag

__all__ = ["table_key", "load_tables", "save_tables"]

_log = logging.getLogger(__name__)
#: Bumped when the stored layout changes.
FORMAT = "guard tables 1"


def _cpu() -> str:
    return cpu_tag(("-march=native",))


def table_key(what: str, plant, *numbers, source: str | Path) -> str:
    """Hex key of the tables ``what`` of ``plant`` with the parameters ``numbers``, computed by the
    code in ``source`` (a file whose bytes are part of the key).

    Parameters
    ----------
    what : str
        Which tables (a name, part of the key).
    plant : Plant
        Its elements' ``gain``, ``num``, ``den`` and ``delay`` enter the key exactly.
    *numbers : float
        Further parameters (exactly, as hexadecimal floats).
    source : path
        The module computing the tables.

    Returns
    -------
    str
        24 hex digits.
    """
    h = hashlib.sha256()
    for part in (FORMAT, what, np.__version__, platform.machine(), _cpu()):
        h.update(part.encode() + b"\0")
    h.update(Path(source).read_bytes())
    h.update(repr(plant.shape).encode())
    for row in plant.elements:
        for el in row:
            h.update(repr((float(el.gain).hex(), [float(x).hex() for x in el.num],
                           [float(x).hex() for x in el.den], float(el.delay).hex())).encode())
    h.update(repr([float(x).hex() for x in numbers]).encode())
    return h.hexdigest()[:24]


def _path(key: str) -> Path:
    return cache_dir() / "tables" / f"{key}.npz"


def load_tables(key: str) -> dict | None:
    """The arrays stored under ``key``, or None (absent or unreadable).

    Parameters
    ----------
    key : str
        :func:`table_key`.

    Returns
    -------
    dict of ndarray or None
    """
    path = _path(key)
    if not path.exists():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            return {name: z[name] for name in z.files}
    except Exception as exc:          # a truncated or foreign file: computed again and replaced
        _log.info("guard tables %s unreadable (%s): recomputing", path.name, exc)
        return None


def save_tables(key: str, arrays: dict) -> bool:
    """Store ``arrays`` under ``key`` (atomically); False where the cache cannot be written.

    Parameters
    ----------
    key : str
        :func:`table_key`.
    arrays : dict of ndarray

    Returns
    -------
    bool
    """
    path = _path(key)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{key}.", suffix=".npz")
        try:
            with os.fdopen(fd, "wb") as fh:
                np.savez(fh, **arrays)
            os.chmod(tmp, 0o644)             # as the compiled libraries beside it (mkstemp makes 0600)
            os.replace(tmp, path)
        except BaseException:
            os.unlink(tmp)
            raise
    except OSError as exc:
        _log.info("guard tables %s not stored (%s)", path.name, exc)
        return False
    return True
