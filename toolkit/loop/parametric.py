"""One compiled cost over a set of plant models: the plant's numbers are inputs, not constants.

:class:`~toolkit.loop.graph.SampledLoop` bakes every element's coefficients, and
its delays as integer lags into the input history, into the generated C, so K
perturbed models cost K compiles. :class:`ParametricLoop` builds the same
sampled loop with those numbers in a parameter vector ``P`` (one column per
model), so one library serves every set of the same :attr:`~ParametricLoop.structure`.

Formulation
-----------
An element whose lags ``d`` (its delay in whole steps, :func:`~toolkit.loop.sampling.split_delay`)
are long over the whole set is *gathered*: at node ``k`` it reads four delayed
one-sided inputs, its *slots*::

    a = u+[k-d-1],  b = u+[k-d],  c = u-[k-d],  dd = u-[k-d+1]      (d in P)

(the terms of :func:`~toolkit.loop.sampling.discretize`, whatever ``eps``). Any
other element (a delay under :data:`GATHER_MIN` steps, under one step, or
crossing between) is *tapped*: it reads, at constant lags as the nominal graph
does, every ``(sign, lag)`` some model of the set uses. Per element, ``P``
holds ``d`` (gathered), ``Phi``, the slot or tap coefficients of the state
update, ``C``, ``CA`` and the coefficients of ``y+-`` (``D v+-``) and of
``dy/dt+-`` (``CB v+- + D s+-``). A coefficient that is zero in every model of
the set is left out of ``P`` and of the arithmetic (the zero pattern is part
of the structure), so a set of models on the step grid costs about the
nominal graph's arithmetic per step.

The block length ``L`` is at most the smallest ``d - 1`` of any gathered
element over the set, so that inside a block every gathered read predates the
block. The cost's MX chain writes every input, block by block and in place,
into one buffer that is never shifted, and per block gathers each gathered
element's ``2 (L + 1)`` delayed inputs from it with indices computed from the
lags in ``P`` (an MX index, which CasADi generates as C and differentiates)
and the tapped elements' recent inputs at constant indices. The gradient keeps
only a window of the last ``W_j`` inputs (see :meth:`ParametricLoop._chain`).

The block itself is the nominal graph's builder, :func:`~toolkit.loop.block.loop_block`,
fed the elements' coefficients as entries of ``P``.
"""

from __future__ import annotations

import math
import numbers
import os
import threading
from dataclasses import dataclass
from typing import Sequence

import casadi as ca
import numpy as np

from ..codegen import ParametricKernel, UnsupportedGraph, compile_functions
from .graph import MAX_BLOCK, MIN_BLOCK, SampledLoop
from .sampling import MINUS, PLUS
from .block import BlockElement, loop_block

__all__ = ["ParametricLoop", "ParametricCost"]

#: An element is *gathered* (its delayed inputs read by index at the lag in P) when the
#: shortest of its lags over the set, less one, is at least this and at least the block
#: length; else it is *tapped*.
GATHER_MIN = 12


def _terms(de):
    """Every ``(sign, lag)`` that ``de``'s state update and outputs read."""
    out = {(sign, lag) for sign, lag, _ in de.x_terms}
    for side in (PLUS, MINUS):
        out |= {(sign, lag) for sign, lag, _ in de.v_terms[side]}
        out |= {(sign, lag) for sign, lag, _ in de.s_terms[side]}
    return out


def _gather_slots(de) -> dict:
    """The four slots of a gathered element, relative to its lag ``d``."""
    d = de.d
    return {(PLUS, d + 1): 0, (PLUS, d): 1, (MINUS, d): 2, (MINUS, d - 1): 3}


def _arrays(de, Tf: float, slots: dict, ns: int) -> dict[str, np.ndarray]:
    """Every coefficient of ``de`` the parametric block reads, by name (flat arrays over ``ns`` slots)."""
    o = de.order
    X = np.zeros((ns, o))
    for sign, lag, c in de.x_terms:
        X[slots[sign, lag]] += c

    def comb(terms):
        v = np.zeros(ns)
        for sign, lag, c in terms:
            v[slots[sign, lag]] += c
        return v

    out = {"Phi": np.asarray(de.Phi, dtype=float).ravel(), "X": X.ravel(),
           "C": np.asarray(de.C, dtype=float).ravel()}
    for side in (PLUS, MINUS):
        out["Y" + side] = de.D * comb(de.v_terms[side])
    if not Tf:
        out["CA"] = np.asarray(de.CA, dtype=float).ravel()
        for side in (PLUS, MINUS):
            out["YD" + side] = de.CB * comb(de.v_terms[side]) + de.D * comb(de.s_terms[side])
    return out


@dataclass(frozen=True)
class _ElementLayout:
    key: tuple[int, int]
    order: int
    gathered: bool
    d_pos: int | None                     # position of the lag d in P (gathered elements)
    taps: tuple                           # the (sign, lag) read, constant lags (tapped elements)
    arrays: tuple                         # (name, size, positions: tuple of (index in array, index in P))


class ParametricLoop:
    """The sampled closed loop of a set of plant models, with every plant number an input.

    Parameters
    ----------
    loops : sequence of SampledLoop
        One per model, all with the same ``n``, step ``h``, horizon and
        derivative filter, and the same nonzero elements of the same orders.
        Gains, delays (on or off the step grid, under a step or not) and time
        constants may differ.
    block : int, optional
        Steps per block; default the largest that keeps the delayed reads of
        every element whose lags are all at least :data:`GATHER_MIN` steps
        before its block (at most :data:`~toolkit.loop.graph.MAX_BLOCK`).

    Raises
    ------
    ValueError
        The loops differ in structure (one line naming the first mismatch).

    Notes
    -----
    :attr:`params` holds one row per model; the functions take one model's
    row as their ``P`` input. Two sets with equal :attr:`structure` generate
    the same C, so :func:`~toolkit.codegen.compile.compile_functions` compiles it
    once and finds it in its disk cache afterwards.

    An element whose lags over the set, less one, are all at least the block
    length (and :data:`GATHER_MIN`) is *gathered*: it reads four slots at its
    lag ``d`` (in ``P``) from the inputs before the block. Any other element is
    *tapped*: it reads every ``(sign, lag)`` that some model of the set uses
    at constant lags, with a coefficient in ``P`` for each (zero where a model
    does not use it), as the nominal graph does; its arithmetic grows with the
    spread of its lags over the set.
    """

    def __init__(self, loops: Sequence[SampledLoop], block: int | None = None):
        loops = tuple(loops)
        if not loops:
            raise ValueError("a parametric loop needs at least one model")
        for k, lp in enumerate(loops):
            if not isinstance(lp, SampledLoop):
                raise ValueError(f"model {k} is not a SampledLoop: {type(lp).__name__}")
        self.loops = loops
        first = loops[0]
        for k, lp in enumerate(loops[1:], 1):
            for what, a, b in (("loops", lp.n, first.n), ("step", lp.h, first.h),
                               ("horizon", lp.horizon, first.horizon),
                               ("derivative filter", lp.derivative_filter, first.derivative_filter)):
                if a != b:
                    raise ValueError(f"model {k} differs from model 0 in its {what} ({a:g} vs {b:g})")
            if set(lp.elements) != set(first.elements):
                diff = sorted(set(lp.elements) ^ set(first.elements))[0]
                raise ValueError(f"element ({diff[0] + 1},{diff[1] + 1}) is zero in one of models 0 and {k} "
                                 "but not in the other")
        self.n, self.h, self.horizon = first.n, first.h, first.horizon
        self.derivative_filter = first.derivative_filter
        self.N = first.N
        keys = list(first.elements)
        for key in keys:
            des = [lp.elements[key] for lp in loops]
            for k, de in enumerate(des):
                if de.order != des[0].order:
                    raise ValueError(f"element ({key[0] + 1},{key[1] + 1}) has order {de.order} in model {k} "
                                     f"but {des[0].order} in model 0")
        if block is not None and (isinstance(block, bool) or not isinstance(block, numbers.Integral)
                                  or block < 1):
            raise ValueError(f"block must be a positive int, got {block!r}")
        dmin = {key: min(lp.elements[key].d for lp in loops) for key in keys}
        # ---- block length: as long as the gatherable elements allow
        if block is not None:
            L = min(int(block), self.N + 1)
        else:
            reach = max([max(lp.elements[key].lookback for lp in loops) for key in keys] + [1])
            want = min(max(reach, MIN_BLOCK), MAX_BLOCK)
            want = min([want] + [dm - 1 for dm in dmin.values() if dm - 1 >= GATHER_MIN])
            nb = math.ceil((self.N + 1) / want)
            L = math.ceil((self.N + 1) / nb)
        self.L = L
        # ---- layout of P: per element its lag (gathered), then each coefficient nonzero in some model
        Tf = self.derivative_filter
        layouts, per_model, pos = [], [], 0
        for key in keys:
            des = [lp.elements[key] for lp in loops]
            gathered = dmin[key] - 1 >= max(L, GATHER_MIN)
            if gathered:
                taps = ()
                arrs = [_arrays(de, Tf, _gather_slots(de), 4) for de in des]
                d_pos, pos = pos, pos + 1
            else:
                taps = tuple(sorted(set().union(*(_terms(de) for de in des)), key=lambda t: (t[1], t[0])))
                index = {t: i for i, t in enumerate(taps)}
                arrs = [_arrays(de, Tf, index, len(taps)) for de in des]
                d_pos = None
                now = [i for i, (_, lag) in enumerate(taps) if lag == 0]
                for name in ("Y+", "Y-", "YD+", "YD-"):
                    if name in arrs[0] and any(a[name][i] != 0.0 for a in arrs for i in now):
                        raise ValueError(f"element ({key[0] + 1},{key[1] + 1}): its output's slope reads the "
                                         f"input of the same step (a biproper element delayed by one step of "
                                         f"{self.h:g}); use a shorter step")
            per_model.append(arrs)
            arrays = []
            for name, a0 in arrs[0].items():
                stack = np.array([a[name] for a in arrs]).reshape(len(loops), a0.size)
                nz = np.flatnonzero(np.any(stack != 0.0, axis=0))
                arrays.append((name, a0.size, tuple((int(i), pos + t) for t, i in enumerate(nz))))
                pos += nz.size
            layouts.append(_ElementLayout(key, des[0].order, gathered, d_pos, taps, tuple(arrays)))
        self._layout = tuple(layouts)
        self.n_params = pos
        P = np.zeros((len(loops), pos))
        for e, lay in enumerate(layouts):
            for k, lp in enumerate(loops):
                if lay.gathered:
                    P[k, lay.d_pos] = lp.elements[lay.key].d
                for name, _, where in lay.arrays:
                    vals = per_model[e][k][name]
                    for i, p in where:
                        P[k, p] = vals[i]
        self._params = P
        # ---- the inputs kept per plant input: the gathered elements' d + 1, the tapped ones' largest lag
        tapped = [0] * self.n
        W = [1] * self.n
        for lay in layouts:
            j = lay.key[1]
            if lay.gathered:
                W[j] = max(W[j], max(lp.elements[lay.key].d for lp in loops) + 1)
            else:
                tapped[j] = max([tapped[j]] + [lag for _, lag in lay.taps])
        self.tapped = tuple(tapped)
        self.window = tuple(max(w, t) for w, t in zip(W, tapped))
        # The frame: the nominal loop's state layout, initial state and per-sample weights at this L.
        self._frame = SampledLoop(first.plant, self.h, self.horizon, self.derivative_filter, block=L)
        self.n_blocks = self._frame.n_blocks

    # ------------------------------------------------------------------ layout
    @property
    def K(self) -> int:
        """Number of models."""
        return len(self.loops)

    @property
    def params(self) -> np.ndarray:
        """``(K, p)`` parameter vectors, one row per model (a copy)."""
        return self._params.copy()

    @property
    def structure(self) -> tuple:
        """What the generated code depends on: equal structure, same library, whatever the numbers."""
        return ("parametric-loop", self.n, float(self.h), self.N, float(self.derivative_filter), self.L,
                self.window, self.tapped, tuple((lay.key, lay.order, lay.gathered, lay.d_pos, lay.taps, lay.arrays)
                                                for lay in self._layout))

    @property
    def n_gains(self) -> int:
        return 3 * self.n

    @property
    def frame(self) -> SampledLoop:
        """The nominal model's loop at this block length: state layout, initial state, per-sample weights."""
        return self._frame

    @property
    def lag_positions(self) -> tuple[int, ...]:
        """Positions in ``P`` of the gathered elements' lags ``d``, in the order of :meth:`delayed_reads`."""
        return tuple(lay.d_pos for lay in self._layout if lay.gathered)

    def delayed_reads(self, length: int | None = None) -> list[tuple[int, str, int, int | None]]:
        """What each entry of :meth:`block_function`'s ``dl`` input is, for a block of ``length`` steps.

        Returns
        -------
        list of (int, str, int, int or None)
            ``(j, sign, offset, e)`` per entry: ``u<sign>_j[k0 + offset - d_e]``
            with ``d_e`` the lag at ``P[lag_positions[e]]`` (a gathered
            element), or ``u<sign>_j[k0 + offset]`` when ``e`` is None (a tapped
            read); ``k0`` is the block's first step.
        """
        L = self.L if length is None else int(length)
        out, e = [], 0
        for lay in self._layout:
            if lay.gathered:
                j = lay.key[1]
                out += [(j, PLUS, q - 1, e) for q in range(L + 1)]
                out += [(j, MINUS, q, e) for q in range(L + 1)]
                e += 1
        out += [(j, sign, t - H, None) for j, H in enumerate(self.tapped) for sign in (PLUS, MINUS) for t in range(H)]
        return out

    def _offsets(self, length: int) -> dict[tuple[int, str], int]:
        """Start of each ``(input j, sign)`` segment of an input store of ``W_j + length`` values per segment."""
        off, pos = {}, 0
        for j, Wj in enumerate(self.window):
            for sign in (PLUS, MINUS):
                off[j, sign] = pos
                pos += Wj + length
        return off

    def _gather_index(self, P, off):
        """MX index of block 0's delayed reads (layout of :meth:`block_function`'s ``dl``) in an input store.

        In the store laid out by ``off`` (:meth:`_offsets`), ``u<sign>_j[k]`` of
        block 0 sits at ``off[j, sign] + W_j + k``.
        """
        L, W = self.L, self.window
        parts = []
        q = ca.DM(np.arange(L + 1, dtype=float))
        for lay in self._layout:
            if not lay.gathered:
                continue
            j = lay.key[1]
            d = P[lay.d_pos]
            parts.append(q + float(off[j, PLUS] + W[j] - 1) - d)   # u+[-d - 1 + q']
            parts.append(q + float(off[j, MINUS] + W[j]) - d)      # u-[-d + q']
        # the tapped elements' history: u<sign>_j[-H_j .. -1]
        tail = [float(off[j, sign] + W[j] - H + t) for j, H in enumerate(self.tapped) for sign in (PLUS, MINUS)
                for t in range(H)]
        return ca.vertcat(*parts, ca.DM(tail)) if tail else ca.vertcat(*parts)

    # ------------------------------------------------------------------ graph
    def block_function(self, length: int | None = None) -> ca.Function:
        """SX function ``(s, dl, P, gains, r, w) -> (s_next, u_new)`` for one block of ``L`` steps.

        ``dl`` holds, per gathered element, its ``L + 1`` inputs ``u+[k0-d-1+q]``
        and ``L + 1`` inputs ``u-[k0-d+q]``, then per input ``j`` the last
        ``H_j`` (:attr:`tapped`) inputs ``u+_j`` and ``u-_j`` before the block;
        the rest as :meth:`SampledLoop.block_function`. ``length`` (default
        :attr:`L`, at most it) gives a block of that many steps with the same
        per-step operations: the gathered reads still predate the block.
        """
        n, h, Tf = self.n, self.h, self.derivative_filter
        L = self.L if length is None else int(length)
        if not 1 <= L <= self.L:
            raise ValueError(f"a block of the parametric loop has 1 to {self.L} steps, got {length!r}")
        frame = self._frame
        n_dl = sum(2 * (L + 1) for lay in self._layout if lay.gathered) + 2 * sum(self.tapped)
        s = ca.SX.sym("s", frame.n_state)
        dl = ca.SX.sym("dl", n_dl)
        P = ca.SX.sym("P", self.n_params)
        g = ca.SX.sym("gains", 3 * n)
        r = ca.SX.sym("r", n)
        w = ca.SX.sym("w", 5 * L)

        # inputs[j][sign][H_j + q - lag] is u<sign>_j[k - lag] at block step q (the tapped elements' reads)
        H, pos_t = self.tapped, sum(2 * (L + 1) for lay in self._layout if lay.gathered)
        inputs = []
        for j in range(n):
            inputs.append({})
            for sign in (PLUS, MINUS):
                inputs[j][sign] = [dl[pos_t + t] for t in range(H[j])]
                pos_t += H[j]
        elements, pos = [], 0
        for lay in self._layout:
            if lay.gathered:  # its four slots at step q: u+[k-d-1], u+[k-d], u-[k-d], u-[k-d+1]
                Up, Um = [dl[pos + t] for t in range(L + 1)], [dl[pos + L + 1 + t] for t in range(L + 1)]
                pos += 2 * (L + 1)
                reads = ((Up, 0), (Up, 1), (Um, 0), (Um, 1))
            else:
                j = lay.key[1]
                reads = tuple((inputs[j][sign], H[j] - lag) for sign, lag in lay.taps)
            elements.append(_block_element(lay, P, reads, Tf))
        blk = loop_block(s, frame.state_layout, elements, inputs, g, r, w, L, h, Tf)
        return ca.Function("pblock", [s, dl, P, g, r, w], [blk.s_next, blk.u_new],
                           ["s", "dl", "P", "gains", "r", "w"], ["s_next", "u_new"], {"cse": True})

    def _window_step(self, block, s, hist, idx, P, g, r, wcol):
        """One block on the window store: read at ``idx``, then shift the window by ``L``."""
        L, W = self.L, self.window
        s, new = block(s, hist[idx], P, g, r, wcol)
        off = self._offsets(0)
        segs = []
        for m, (j, sign) in enumerate(off):
            o, fresh = off[j, sign], new[m * L:(m + 1) * L]
            segs.append(fresh[L - W[j]:] if L >= W[j] else ca.vertcat(hist[o + L:o + W[j]], fresh))
        return s, ca.vertcat(*segs)

    def _group_function(self, block, S: int) -> ca.Function:
        """MX function ``(s, hist, P, gains, r, w[5L x S]) -> (s, hist)``: ``S`` blocks on the window store."""
        frame = self._frame
        s = ca.MX.sym("s", frame.n_state)
        hist = ca.MX.sym("hist", 2 * sum(self.window))
        P = ca.MX.sym("P", self.n_params)
        g = ca.MX.sym("gains", 3 * self.n)
        r = ca.MX.sym("r", self.n)
        w = ca.MX.sym("w", 5 * self.L, S)
        s0, h0 = s, hist
        idx = self._gather_index(P, self._offsets(0))
        for i in range(S):
            s, hist = self._window_step(block, s, hist, idx, P, g, r, w[:, i])
        return ca.Function("pgroup", [s0, h0, P, g, r, w], [s, hist], ["s", "hist", "P", "gains", "r", "w"],
                           ["s_next", "hist_next"])

    def _chain(self, g, P, r, store: str = "buffer", block: ca.Function | None = None):
        """The final block state, on one of three stores of the past inputs; the same reads, the same J bit for bit.

        * ``"buffer"`` (the cost): one buffer of every input, written in place block
          by block and never shifted; block ``b`` gathers at the base index plus ``b L``.
        * ``"window"``: the last ``W_j`` inputs only, shifted by ``L`` per block.
        * ``"groups"`` (the gradient): the window, with the blocks in a chain of
          calls of one function of ``S ~ sqrt(blocks)`` blocks (then the leftover
          blocks one by one). Reverse mode through the buffer would zero and add a
          buffer-sized adjoint per block, and through a flat chain of hundreds of
          blocks it emits one C function that gcc takes minutes over; the groups
          keep each generated function short, for one extra forward pass of a
          group inside its adjoint.

        ``block`` replaces :meth:`block_function` (a function of its signature and values: the
        polish's compiled External, :class:`toolkit.codegen.external.BlockLibrary`).
        """
        if store not in ("buffer", "window", "groups"):
            raise ValueError(f"store must be 'buffer', 'window' or 'groups', got {store!r}")
        block = self.block_function() if block is None else block
        frame = self._frame
        s = frame.initial_state(r)
        L, W, nb = self.L, self.window, self.n_blocks
        Wt = frame.weights
        if store == "buffer":
            off = self._offsets(nb * L)
            buf = ca.MX(ca.DM.zeros(sum(2 * (Wj + nb * L) for Wj in W)))
            idx = self._gather_index(P, off)
            for b in range(nb):
                s, new = block(s, buf[idx + float(b * L)] if b else buf[idx], P, g, r, ca.DM(Wt[:, b]))
                buf = ca.MX(buf)
                buf[[off[j, sign] + W[j] + b * L + q for (j, sign) in off for q in range(L)]] = new
            return s
        hist = ca.MX(ca.DM.zeros(2 * sum(W)))
        idx = self._gather_index(P, self._offsets(0))
        b = 0
        if store == "groups":
            S = max(1, math.isqrt(nb))
            group = self._group_function(block, S)
            for _ in range(nb // S):
                s, hist = group(s, hist, P, g, r, ca.DM(Wt[:, b:b + S]))
                b += S
        for b in range(b, nb):
            s, hist = self._window_step(block, s, hist, idx, P, g, r, ca.DM(Wt[:, b]))
        return s

    def cost_function(self, name: str = "pcost", store: str = "buffer", block: ca.Function | None = None
                      ) -> ca.Function:
        """MX function ``(gains[3n], P[p], r[n], wJ[2]) -> (J, itse[n], isco[n])`` for one model's ``P``.

        ``store`` chooses how the past inputs are kept (see :meth:`_chain`; the same numbers);
        ``block``, another function of :meth:`block_function`'s signature and values in its place.
        """
        n = self.n
        g = ca.MX.sym("gains", 3 * n)
        P = ca.MX.sym("P", self.n_params)
        r = ca.MX.sym("r", n)
        wJ = ca.MX.sym("wJ", 2)
        sN = self._chain(g, P, r, store, block)
        lay = self._frame.state_layout
        itse, isco = sN[lay["itse"]], sN[lay["isco"]]
        J = wJ[0] * ca.sum1(itse) + wJ[1] * ca.sum1(isco)
        return ca.Function(name, [g, P, r, wJ], [J, itse, isco], ["gains", "P", "r", "wJ"],
                           ["J", "itse", "isco"])

    def gradient_function(self, name: str = "pcost_grad", store: str = "groups") -> ca.Function:
        """MX function ``(gains, P, r, wJ) -> (J, itse, isco, dJ/dgains)``, the gradient by reverse-mode AD.

        ``store`` as for :meth:`cost_function`.
        """
        f = self.cost_function("pcost_inner", store=store)
        g = ca.MX.sym("gains", 3 * self.n)
        P = ca.MX.sym("P", self.n_params)
        r = ca.MX.sym("r", self.n)
        wJ = ca.MX.sym("wJ", 2)
        J, itse, isco = f(g, P, r, wJ)
        return ca.Function(name, [g, P, r, wJ], [J, itse, isco, ca.gradient(J, g)], ["gains", "P", "r", "wJ"],
                           ["J", "itse", "isco", "grad"])


#: Loaded libraries by (structure, which, backend): a second set of one structure reuses them in-process.
_LIBRARIES: dict = {}
_LIB_LOCK = threading.Lock()


class ParametricCost:
    """The cost of a set of models, evaluated with one compiled library for the whole set.

    The costs run in the set's SIMD kernel (:class:`~toolkit.codegen.parametric_kernel.ParametricKernel`,
    CasADi's bits), else (the ``"vm"`` backend, an SX operation the kernel does not
    emit, no C compiler) in CasADi's cost mapped over the (candidate, model)
    pairs; the gradients in CasADi's compiled reverse mode.

    Parameters
    ----------
    loop : ParametricLoop or sequence of SampledLoop
        The set (a sequence is passed to :class:`ParametricLoop`).
    weights : (float, float)
        ``(w1, w2)`` of ``J``, the same for every model.
    setpoints : sequence of float, optional
        Step sizes per loop, the same for every model; default all ones.
    backend : {"auto", "compiled", "vm"}
        As for :class:`~toolkit.loop.problem.Problem`.
    workers : int, optional
        Threads for the evaluations; default the number of CPUs.

    Attributes
    ----------
    how : str or None
        How the functions run once built: ``"compiled"``, ``"cached"``, ``"vm"``
        (``"a+b"`` when the cost and the gradient differ), None before first use.
    """

    def __init__(self, loop, weights=(1.0, 1.0), setpoints=None, backend: str = "auto",
                 workers: int | None = None):
        self.loop = loop if isinstance(loop, ParametricLoop) else ParametricLoop(loop)
        w = np.asarray(weights, dtype=float)
        if w.shape != (2,) or not np.all(np.isfinite(w)) or np.any(w < 0):
            raise ValueError(f"weights must be two non-negative numbers (w1, w2), got {weights!r}")
        n = self.loop.n
        r = np.ones(n) if setpoints is None else np.asarray(setpoints, dtype=float)
        if r.shape != (n,) or not np.all(np.isfinite(r)):
            raise ValueError(f"setpoints must be {n} finite numbers, got {setpoints!r}")
        if backend not in ("auto", "compiled", "vm"):
            raise ValueError(f"backend must be 'auto', 'compiled' or 'vm', got {backend!r}")
        if workers is not None and (isinstance(workers, bool) or not isinstance(workers, numbers.Integral)
                                    or workers < 1):
            raise ValueError(f"workers must be a positive int (or None: every CPU), got {workers!r}")
        self.weights, self.setpoints, self.backend = w, r, backend
        self.workers = int(workers) if workers else (os.cpu_count() or 1)
        self.how = None
        self._maps = {}
        self._lock = threading.Lock()
        self._kern = None       # the SIMD kernel of the costs; False: none (vm backend, unsupported, no compiler)
        self._vm_only = False   # no compiler: the CasADi functions run on the VM without trying again

    @property
    def K(self) -> int:
        """Number of models."""
        return self.loop.K

    @property
    def n_gains(self) -> int:
        return self.loop.n_gains

    def function(self, which: str = "cost") -> ca.Function:
        """The single-model function (``"cost"`` or ``"grad"``), compiled once per structure and process.

        Parameters
        ----------
        which : {"cost", "grad"}
            :meth:`ParametricLoop.cost_function` or :meth:`ParametricLoop.gradient_function`.

        Returns
        -------
        casadi.Function
            Compiled (from the disk cache when there) unless the backend is ``"vm"``.
        """
        if which not in ("cost", "grad"):
            raise ValueError(f"which must be 'cost' or 'grad', got {which!r}")
        backend = "vm" if self._vm_only else self.backend
        key = (self.loop.structure, which, backend)
        with _LIB_LOCK:
            hit = _LIBRARIES.get(key)
            if hit is None:
                lp = self.loop
                f = lp.cost_function() if which == "cost" else lp.gradient_function()
                how = "vm"
                if backend != "vm":
                    (f,), how = compile_functions([f])
                    if self.backend == "compiled" and how == "vm":
                        raise RuntimeError("backend='compiled' but no C compiler could be used")
                hit = _LIBRARIES[key] = (f, how)
                self._record(how)
            elif self.how is None:
                self._record("cached" if hit[1] != "vm" else "vm")
        return hit[0]

    def kernel(self) -> ParametricKernel | None:
        """The set's SIMD cost kernel (:mod:`toolkit.codegen.parametric_kernel`), or None where CasADi's cost runs.

        None on the ``"vm"`` backend, for a block with an SX operation the
        kernel does not emit, and without a working C compiler (then the
        CasADi functions run on the VM; ``backend="compiled"`` raises instead).
        """
        with self._lock:
            if self._kern is None:
                self._kern = False
                if self.backend != "vm":
                    try:
                        self._kern = ParametricKernel(self.loop)
                        self._record(self._kern.how)
                    except UnsupportedGraph:
                        pass
                    except RuntimeError:  # no compiler or a failed compile: warned by build_library
                        self._vm_only = True  # the gradient would fail (and warn) the same way
                        if self.backend == "compiled":
                            raise RuntimeError("backend='compiled' but no C compiler could be used") from None
            return self._kern or None

    def _record(self, how):
        self.how = how if self.how in (None, how) else f"{self.how}+{how}"

    def _mapped(self, which: str, count: int, workers: int | None = None):
        f = self.function(which)
        nt = max(1, min(workers or self.workers, count))
        with self._lock:
            fm = self._maps.get((which, count, nt))
            if fm is None:
                fm = f.map(count, "thread", nt) if nt > 1 else f.map(count)
                self._maps[which, count, nt] = fm
        return fm

    def _check(self, G) -> np.ndarray:
        G = np.asarray(G, dtype=float)
        if G.ndim == 1:
            G = G[None, :]
        if G.ndim != 2 or G.shape[1] != self.n_gains:
            raise ValueError(f"expected an (m, {self.n_gains}) array of gains, got shape {G.shape}")
        return G

    def costs(self, G, workers: int | None = None) -> np.ndarray:
        """``J`` of every row of ``G`` on every model: shape ``(m, K)``, in one call (see :meth:`kernel`).

        Parameters
        ----------
        G : array_like, shape (m, 3n) or (3n,)
            Gain vectors ``(Kp1, Ki1, Kd1, ...)``.
        workers : int, optional
            Threads for this call (default the evaluator's).

        Returns
        -------
        ndarray, shape (m, K)
            ``J``; non-finite values (and rows with a non-finite gain) are ``inf``.
        """
        G = self._check(G)
        m, K = G.shape[0], self.K
        if m == 0:
            return np.zeros((0, K))
        bad = ~np.all(np.isfinite(G), axis=1)
        Gs = np.where(bad[:, None], 0.0, G)
        k = self.kernel()
        if k is not None:
            J = k(Gs, self.loop.params, self.setpoints, self.weights, workers=workers or self.workers)
        else:
            fm = self._mapped("cost", m * K, workers)
            # column c = i*K + k: population member i on model k
            J = np.array(fm(np.repeat(Gs, K, axis=0).T, np.tile(self.loop.params, (m, 1)).T,
                            self.setpoints, self.weights)[0]).reshape(m, K)
        return np.where(np.isfinite(J) & ~bad[:, None], J, np.inf)

    def costs_and_gradients(self, x, workers: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``J`` and ``dJ/dgains`` of one gain vector on every model, by reverse-mode AD, in one mapped call.

        Parameters
        ----------
        x : array_like, shape (3n,)
            Gains.
        workers : int, optional
            Threads for this call (default the evaluator's).

        Returns
        -------
        (ndarray (K,), ndarray (K, 3n))
            Per model ``J`` and its gradient; where either is not finite, ``inf`` and zeros.
        """
        g = self._check(x)
        if g.shape[0] != 1 or not np.all(np.isfinite(g)):
            raise ValueError(f"expected {self.n_gains} finite gains, got {np.asarray(x).tolist()!r}")
        K = self.K
        fm = self._mapped("grad", K, workers)
        out = fm(np.repeat(g, K, axis=0).T, self.loop.params.T, self.setpoints, self.weights)
        J = np.array(out[0]).ravel()
        dJ = np.array(out[3]).T
        ok = np.isfinite(J) & np.all(np.isfinite(dJ), axis=1)
        return np.where(ok, J, np.inf), np.where(ok[:, None], dJ, 0.0)


def _block_element(lay: _ElementLayout, P, reads: tuple, Tf: float) -> BlockElement:
    """An element's coefficients, SX entries of ``P`` (the number 0 where every model has 0), for the block.

    ``reads`` gives per slot (gathered) or tap (tapped) the ``(stream, offset)``
    it reads. The outputs and the state take one sum over the slots, with the
    products ``D c`` and ``CB c + D c'`` that :func:`_arrays` puts in ``P``.
    A lag-0 tap's output coefficients are 0 (checked), so the outputs never read
    the step's own input before it exists.
    """
    c = {}
    for name, size, where in lay.arrays:
        a = [0] * size
        for i, p in where:
            a[i] = P[p]
        c[name] = a
    o = lay.order

    def terms(coefs):
        return tuple((k, stream, off) for k, (stream, off) in zip(coefs, reads))

    sums = {name: terms(c[name]) for name in ("Y+", "Y-", "YD+", "YD-") if name in c}
    X = c["X"]
    x_sum = tuple((tuple(X[t * o + a] for a in range(o)), stream, off) for t, (stream, off) in enumerate(reads))
    return BlockElement(lay.key, tuple(tuple(c["Phi"][a * o:(a + 1) * o]) for a in range(o)), tuple(c["C"]),
                        tuple(c.get("CA", ())), sums,
                        y={side: ((None, "Y" + side),) for side in (PLUS, MINUS)},
                        yd={side: ((None, "YD" + side),) for side in (PLUS, MINUS)} if not Tf else {},
                        x_sum=x_sum)
