"""The Nyquist contour and its gain-independent tables: the pieces, ``G`` and its principal minors
on them, stacked end to end for one pass of the verdict (:func:`_stacked_contour`, stored on disk by
:mod:`toolkit.stability.table_store`), and the controller's rows on the samples.

Below :mod:`toolkit.stability.nyquist`, which counts the winding on these tables.
"""

from __future__ import annotations

import math
import time

import numpy as np

from ..plants.model import Plant
from .frequency import frequency_grid, plant_response
from .tables import cache

__all__ = ["CONTOUR_BLOCK", "STORE_SECONDS"]


def _contour(plant: Plant, w_min, w_max, shift: float = 0.0, keep: bool = True) -> list:
    """The pieces of the Nyquist contour (see :func:`nyquist_stable`), with ``G`` on them.

    Each piece is ``(name, t -> s, t0, G(s(t0)))``: the positive imaginary
    axis ``s = j w`` on :func:`frequency_grid`, the half circle ``eps e^{j t}``,
    the top edge ``t + j R`` and the right edge ``R + j (R - t)``; with
    ``shift > 0`` (:func:`nyquist_decay`) the line ``-shift + j w``, the top
    edge from ``-shift`` and the right edge. The plant's
    response there does not depend on the gains, so it is computed once per
    plant and grid (cached; ``keep=False`` computes it without keeping it, for a caller that keeps
    what it derives) and only ``C(s)`` is evaluated per verdict.
    """
    key = (w_min, w_max, shift)

    def build():
        return [(name, to_s, t0, plant_response(plant, to_s(t0)))
                for name, to_s, t0 in _contour_pieces(plant, w_min, w_max, shift)]
    if keep:
        return cache.get(plant, "contour", key, build)
    out = cache.peek(plant, "contour", key)
    return build() if out is None else out


def _contour_pieces(plant: Plant, w_min, w_max, shift: float = 0.0) -> list:
    """The pieces of :func:`_contour` without ``G``: ``(name, t -> s, t0)`` each."""
    if shift:
        # the shifted contour of nyquist_decay: no indentation (s = 0 lies inside)
        w = np.concatenate([[0.0], frequency_grid(plant, w_min, w_max)])
        R = float(w[-1])
        pieces = [("line", lambda t, a=shift: -a + 1j * t, w),
                  ("top", lambda t, R=R: t + 1j * R,
                   np.concatenate([np.linspace(-shift, 0.0, 50)[:-1], [0.0], np.geomspace(w[1], R, 1500)]))]
    else:
        w = frequency_grid(plant, w_min, w_max)
        eps, R = float(w[0]), float(w[-1])
        pieces = [("axis", lambda t: 1j * t, w),
                  ("half circle", lambda t, eps=eps: eps * np.exp(1j * t),
                   np.linspace(-math.pi / 2, math.pi / 2, 721)),
                  ("top", lambda t, R=R: t + 1j * R, np.concatenate([[0.0], np.geomspace(eps, R, 1500)]))]
    pieces.append(("right", lambda t, R=R: R + 1j * (R - t), np.linspace(0.0, R, 2001)))
    return pieces


def _principal_minors(plant: Plant, w_min, w_max, shift: float, Tf: float = 0.0, contour=None) -> list:
    """Per contour piece (:func:`_contour`): ``(minors, s, d)`` with ``minors[k - 1] = det(G_SS)``
    for every nonempty subset ``S`` of the loops (bit ``i`` of ``k`` set: loop ``i`` in ``S``),
    shape ``(2**n - 1, len(t0))``, the piece's ``s`` and ``d = Tf s + 1``; gain-independent,
    cached with the contour. One contiguous row per minor: the verdict's sums run along rows. Given
    ``contour`` (:func:`_contour` of the same arguments), computed from it and not kept."""
    if contour is None:
        return cache.get(plant, "minors", (w_min, w_max, shift, float(Tf)),
                         lambda: _principal_minors(plant, w_min, w_max, shift, Tf,
                                                   _contour(plant, w_min, w_max, shift)))
    n = plant.shape[0]
    out = []
    for _, to_s, t0, G0 in contour:
        m = np.empty((2 ** n - 1, t0.size), dtype=complex)
        for mask in range(1, 2 ** n):
            idx = np.array([i for i in range(n) if mask >> i & 1])
            if idx.size == 1:
                m[mask - 1] = G0[:, idx[0], idx[0]]
                continue
            sub = G0[:, idx[:, None], idx]      # one gather (G_SS per sample), not two copies
            with np.errstate(invalid="ignore", over="ignore"):
                m[mask - 1] = np.linalg.det(sub)
        sv = np.atleast_1d(np.asarray(to_s(t0), dtype=complex))
        # With Tf = 0, d = 1 + 0j and numpy's x / d (Smith's rule: (x.re + x.im * 0) * 1, ...)
        # returns x itself, signed zeros included, whenever x = Kd s has Kd != 0 and no
        # sample has a real part of -0 (the contour's never do): d = None then skips it.
        plain = Tf == 0.0 and not np.any((sv.real == 0.0) & np.signbit(sv.real))
        out.append((m, sv, None if plain else float(Tf) * sv + 1.0))
    return out


#: Samples per block of a contour piece for :func:`_needed_samples`.
CONTOUR_BLOCK = 32


def _stacked_contour(plant: Plant, Tf: float, shift: float) -> tuple:
    """The contour's pieces (:func:`_contour`, :func:`_principal_minors`) end to end, for one pass
    of the verdict over all of them: ``(t, s, d, recip, minors, bounds, blocks, to_s)`` (gain-independent,
    cached; ``to_s`` the pieces' maps ``t -> s``).

    ``t``, ``s`` and ``minors`` are the pieces' samples, ``s`` and minors concatenated; ``d`` is
    ``Tf s + 1`` on every sample, or None when every piece may skip the division by it
    (:func:`_principal_minors`: with ``Tf = 0`` dividing by ``0 s + 1`` returns the same bits there
    as not dividing); ``recip`` the :func:`_reciprocal_parts` of ``s``; ``bounds`` the pieces' first
    sample indices and the total. ``blocks`` cuts each piece in blocks of :data:`CONTOUR_BLOCK`
    samples: ``(gsum, smin, q, size, interior)``, ``gsum[i, b]`` the sum over ``j`` of the largest
    ``|g_ij|`` on block ``b``, ``smin[b]`` the smallest ``|s|`` and ``q[b]`` the largest
    ``|s / (Tf s + 1)|`` there, ``size[b]`` its sample count and ``interior`` whether a sample is
    neither the first nor the last of its block (a skipped block keeps those two).
    """
    return _stack_entry(plant, Tf, shift)[0]


def _stack_entry(plant: Plant, Tf: float, shift: float) -> list:
    """``[stacked contour, contour-pass arguments or False before they are asked]`` of ``plant``, kept in
    :data:`toolkit.stability.tables.cache` (built on a miss); the arguments are views of the stack's arrays."""
    return cache.get(plant, "stacked contour", (float(Tf), shift), _new_stack_entry, plant, float(Tf), shift)


def _new_stack_entry(plant: Plant, Tf: float, shift: float) -> list:
    return [_build_stack(plant, Tf, shift), False]


def _build_stack(plant: Plant, Tf: float, shift: float) -> tuple:
    """:func:`_stacked_contour` built: its tables from the disk where stored, else computed."""
    pieces = _contour_pieces(plant, None, None, shift)
    stored = _stored_tables(plant, shift, pieces)
    if stored is None:
        t_build = time.perf_counter()
        # the plant's response and its principal minors on the contour: the costly part, stored; not
        # kept beside the stack (a robust set's many plants would keep twice their memory)
        contour = _contour(plant, None, None, shift, keep=False)
        minors = np.concatenate([m for m, _, _ in _principal_minors(plant, None, None, shift, Tf, contour)],
                                axis=1)
        gsum = []
        for _, _, t0, G0 in contour:
            start = np.arange(0, t0.size, CONTOUR_BLOCK)
            with np.errstate(invalid="ignore", over="ignore"):
                absG = np.abs(G0)
                gmax = np.maximum.reduceat(np.where(np.isfinite(absG), absG, np.inf), start, axis=0)
                gsum.append(np.sum(gmax, axis=2))
        gsum = np.ascontiguousarray(np.concatenate(gsum).T)
        if time.perf_counter() - t_build >= STORE_SECONDS:
            _store_tables(plant, shift, pieces, minors, gsum)
    else:
        minors, gsum = stored
    return _assemble_stack(pieces, minors, gsum, float(Tf))


def _assemble_stack(pieces, minors, gsum, Tf: float) -> tuple:
    """:func:`_stacked_contour` from the contour's pieces (:func:`_contour_pieces`), the minors
    end to end and the blocks' ``gsum``: the rest is cheap arithmetic on the samples, the same
    operations as :func:`_principal_minors` (``s``, ``d``) and as the blocks were first computed."""
    svs, plain = [], True
    for _, to_s, t0 in pieces:
        sv = np.atleast_1d(np.asarray(to_s(t0), dtype=complex))
        plain = plain and Tf == 0.0 and not np.any((sv.real == 0.0) & np.signbit(sv.real))
        svs.append(sv)
    sizes = [sv.size for sv in svs]
    bounds = np.concatenate([[0], np.cumsum(sizes)])
    s = np.concatenate(svs)
    d = None if plain else float(Tf) * s + 1.0
    smin, q, size, interior = [], [], [], []
    for sv in svs:
        start = np.arange(0, sv.size, CONTOUR_BLOCK)
        with np.errstate(invalid="ignore", over="ignore"):
            smin.append(np.minimum.reduceat(np.abs(sv), start))
            q.append(np.maximum.reduceat(np.abs(sv / (Tf * sv + 1.0)), start))
        size.append(np.diff(np.append(start, sv.size)))
        local = np.repeat(np.arange(start.size), size[-1])
        pos = np.arange(sv.size) - start[local]
        interior.append((pos >= 1) & (pos <= size[-1][local] - 2))
    blocks = (gsum, np.concatenate(smin), np.concatenate(q), np.concatenate(size), np.concatenate(interior))
    return (np.concatenate([t0 for _, _, t0 in pieces]), s, d, _reciprocal_parts(s), minors, bounds, blocks,
            [to_s for _, to_s, _ in pieces])


#: The contour's tables are stored on disk (:mod:`toolkit.stability.table_store`) only where computing them
#: took at least this long (the larger catalogue plants): loading a file costs a few milliseconds, and a
#: robust study's many model plants, each with tables of its own, would fill the cache for nothing.
STORE_SECONDS = 0.05


def _tables_key(plant: Plant, shift: float) -> str:
    """The tables' key: the plant and the contour's shift (the minors and ``gsum`` do not depend on ``Tf``)."""
    from .table_store import table_key
    return table_key("contour minors", plant, shift, source=__file__)


def _grid_digest(pieces) -> np.ndarray:
    """A digest of the pieces' samples (their bytes): stored tables must be of the same grid."""
    import hashlib
    h = hashlib.sha256()
    for _, _, t0 in pieces:
        h.update(np.ascontiguousarray(t0, dtype=float).tobytes())
    return np.frombuffer(h.digest(), dtype=np.uint8)


def _stored_tables(plant: Plant, shift: float, pieces) -> tuple | None:
    """``(minors, gsum)`` of :func:`_stacked_contour` from the disk (:mod:`toolkit.stability.table_store`),
    or None (absent, unreadable, or of another grid)."""
    from .table_store import load_tables
    z = load_tables(_tables_key(plant, shift))
    if z is None or not {"minors", "gsum", "grid"} <= set(z):
        return None
    n = plant.shape[0]
    total = sum(t0.size for _, _, t0 in pieces)
    blocks = sum(-(-t0.size // CONTOUR_BLOCK) for _, _, t0 in pieces)
    if (z["minors"].shape != (2 ** n - 1, total) or z["gsum"].shape != (n, blocks)
            or not np.array_equal(z["grid"], _grid_digest(pieces))):
        return None
    return np.ascontiguousarray(z["minors"]), np.ascontiguousarray(z["gsum"])


def _store_tables(plant: Plant, shift: float, pieces, minors, gsum) -> None:
    from .table_store import save_tables
    save_tables(_tables_key(plant, shift), {"minors": minors, "gsum": gsum, "grid": _grid_digest(pieces)})


def _reciprocal_parts(s) -> tuple:
    """``(a1, b1, a2, b2, scl, axis)`` with ``x / s == (x a1 + b1) scl + 1j (b2 - x a2) scl`` bit for bit
    for every real ``x`` (``s != 0``): numpy's complex division of ``x + 0j`` by ``s`` (Smith's rule,
    ``rat = Im s / Re s``, ``scl = 1 / (Re s + Im s rat)`` when ``|Re s| >= |Im s|``, the mirror image
    otherwise) with the gain-independent operations done once. ``x 1 = x`` and ``x + 0 * rat``,
    ``0 - x rat``, ... are the operations numpy does, in its order.

    ``axis = (m, w, scl_min)``: the first ``m`` samples lie on the positive imaginary axis
    (``s = +0 + j w``, ``w > 0`` finite), where ``rat = +0``, ``a1 = +0``, ``b1 = 0``, ``a2 = 1``,
    ``b2 = +0`` and ``scl = 1 / w`` (``scl_min`` its least value), for :func:`_controller_rows`."""
    sr, si = s.real, s.imag
    first = np.abs(sr) >= np.abs(si)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        rat = np.where(first, si / sr, sr / si)
        scl = 1.0 / np.where(first, sr + si * rat, si + sr * rat)
        zero = 0.0 * rat                            # +-0, or NaN where rat is not finite
    on = (sr == 0.0) & ~np.signbit(sr) & (si > 0.0) & np.isfinite(si)
    m = int(on.size if on.all() else np.argmin(on))
    axis = (m, np.ascontiguousarray(si[:m]), float(scl[:m].min()) if m else 1.0)
    return (np.where(first, 1.0, rat), np.where(first, zero, 0.0), np.where(first, rat, 1.0),
            np.where(first, 0.0, zero), scl, axis)


def _controller_rows(g, s, d, recip) -> np.ndarray:
    """:func:`controller_response` as rows, shape ``(n, len(s))``, with ``d = Tf s + 1`` given (None:
    ``Tf = 0`` on samples where dividing by it is exact, :func:`_principal_minors`) and ``recip`` the
    :func:`_reciprocal_parts` of ``s``: the same operations in the same order, so the same bits, on
    contiguous rows, with ``Ki / s`` in real arithmetic (a complex division costs several real
    operations per sample).

    On the leading samples on the imaginary axis (``recip``'s ``axis``, most of a Nyquist contour)
    those operations reduce, bit for bit, to ``Re c = Kp + 0`` and ``Im c = (-Ki) / w + 0`` (then
    ``+ Kd w`` with ``d`` None): ``Ki a1 + b1 = +-0 + 0 = +0``, ``+0 scl + Kp = Kp + 0``,
    ``(+0 - Ki) scl = (-Ki) scl`` (``+0`` for ``Ki = +-0``, which the ``+ 0`` makes of ``-0``); the
    complex product ``(Kd + 0j)(+0 + j w)`` is ``(+-0, Kd w)`` and adds ``+-0`` to a real part that
    is never ``-0``; with ``Kd = +-0`` the term ``Kd s / (0 s + 1)`` is ``(+0, +0)`` and changes
    nothing. The ``+ 0`` of the imaginary part is left out where ``(-Ki) scl`` cannot be zero."""
    k = np.asarray(g, dtype=float).reshape(-1, 3)
    a1, b1, a2, b2, scl = recip[:5]
    m, w, scl_min = recip[5] if len(recip) > 5 else (0, None, 1.0)
    out = np.empty((k.shape[0], s.size), dtype=complex)
    tmp = np.empty(s.size)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        for i, (Kp, Ki, Kd) in enumerate(k.tolist()):
            row = out[i]
            if m:
                row.real[:m] = Kp + 0.0
                if Ki == 0.0:
                    row.imag[:m] = 0.0
                else:
                    np.multiply(-Ki, scl[:m], out=row.imag[:m])
                    if not abs(Ki) * scl_min > 1e-290:     # a product may underflow to -0
                        row.imag[:m] += 0.0
            if m < s.size:
                # Kp + Ki / s: numpy adds Kp + 0j, so the imaginary part is 0 + Im(Ki / s)
                t = tmp[m:]
                np.multiply(Ki, a1[m:], out=t)
                t += b1[m:]
                t *= scl[m:]
                np.add(t, Kp, out=row.real[m:])
                np.multiply(Ki, a2[m:], out=t)
                np.subtract(b2[m:], t, out=t)
                t *= scl[m:]
                np.add(t, 0.0, out=row.imag[m:])
            if d is None and Kd != 0.0 and math.isfinite(Kd):
                if m:
                    np.multiply(w, Kd, out=tmp[:m])
                    row.imag[:m] += tmp[:m]
                if m < s.size:
                    row[m:] += Kd * s[m:]
            elif d is None:
                if m < s.size:
                    row[m:] += Kd * s[m:] / (0.0 * s[m:] + 1.0)
            else:
                row += Kd * s / d
    return out


def _det_from_minors(minors: np.ndarray, c: np.ndarray) -> np.ndarray:
    """``det(I + G diag(c)) = 1 + sum_S det(G_SS) prod_{i in S} c_i`` on a contour piece
    (``minors`` and ``c`` as rows, :func:`_principal_minors` and :func:`_controller_rows`)."""
    n = c.shape[0]
    prods = [None] * (2 ** n)
    F = np.ones(c.shape[1], dtype=complex)
    term = np.empty_like(F)
    with np.errstate(invalid="ignore", over="ignore"):
        for mask in range(1, 2 ** n):
            low = (mask & -mask).bit_length() - 1
            rest = mask & (mask - 1)
            prods[mask] = c[low] if rest == 0 else prods[rest] * c[low]
            F += np.multiply(minors[mask - 1], prods[mask], out=term)
    return F


def _contour_args(plant: Plant, Tf: float, shift: float):
    """The compiled pass's arguments for the stacked contour (kept with it), None without the library."""
    entry = _stack_entry(plant, Tf, shift)
    if entry[1] is False:
        from .contour_kernel import kernel, kernel_args
        _, s, d, recip, minors, bounds, _, _ = entry[0]
        entry[1] = kernel_args(s, d, recip, minors, bounds) if kernel() is not None else None
    return entry[1]
