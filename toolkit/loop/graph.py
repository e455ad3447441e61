"""The sampled decentralized-PID closed loop as a CasADi graph.

Formulation
-----------
The step-by-step simulation is unrolled, in SX, over a *block* of ``L`` steps;
a chain of block calls covers the ``N + 1`` samples. The block state carries,
per plant input ``j``, only the last ``H_j`` one-sided inputs ``u+-`` (``H_j``
= the largest lag any element on that input reads), the element states, the
PID states and the cost accumulators. Inside a block a delayed input is a
plain symbolic reference, into that history or to an input computed earlier
in the same block, so a step costs the same arithmetic whatever the delays;
the history is copied once per block, ``2 H_j / L`` copies per step. ``L``
near ``max H_j`` (capped, to keep gcc fast) makes that a few copies per step
and keeps the generated C small enough to compile quickly.

Controller (per loop ``i``; one-sided values at node ``t = k h``, see
:mod:`toolkit.loop.sampling`)::

    e+-  = r - y+-
    I[k] = I[k-1] + h/2 (e+[k-1] + e-[k])                 trapezoidal integral, I[0] = 0
    D+-  = -Kd dy/dt+-                                    ideal derivative (Tf = 0), or
    D+-  = Kd (e+- - xi[k]) / Tf,  xi' = (e - xi) / Tf    filtered, xi exact for linear e
    u+-  = Kp e+- + Ki I[k] + D+-

with the loop at rest before the step (``u-[0] = 0``) and ``e(0-) = e(0)``
for the derivative (no kick). Between nodes ``u`` is the line from ``u+[k]``
to ``u-[k+1]``.

Cost (per loop), trapezoidal over each step with one-sided end values::

    ITSE = int_0^T t e^2 dt,   ISCO = int_0^T u^2 dt

The block's arithmetic (these steps, for the nominal graph and for
:mod:`toolkit.loop.parametric`'s alike) is built in one place,
:func:`toolkit.loop.block.loop_block`; this module lays out its state, history and weights
and chains its calls.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np

from ..codegen import UnsupportedGraph
from .block import loop_block, pid_step, sampled_element  # noqa: F401 (pid_step: its old home)
from .sampling import MINUS, PLUS, DiscreteElement, discretize
from ..plants.model import Plant

__all__ = ["SampledLoop"]

#: Largest block (steps unrolled into one SX function).
MAX_BLOCK = 100
#: Smallest block: below this the per-block call overhead dominates.
MIN_BLOCK = 25


@dataclass(frozen=True)
class SampledLoop:
    """A decentralized PID loop around a (paired, square) plant, sampled at ``h``.

    Parameters
    ----------
    plant : Plant
        Square plant whose input ``i`` is driven by loop ``i`` (see
        :meth:`Plant.paired`).
    h : float
        Sample step, in the plant's time unit.
    horizon : float
        Cost horizon ``T``, same unit; ``N = round(T/h)`` steps.
    derivative_filter : float
        Derivative filter time constant ``Tf`` (0: unfiltered).
    block : int or None
        Steps per block; default chosen from the delays.
    """

    plant: Plant
    h: float
    horizon: float
    derivative_filter: float = 0.0
    block: int | None = None

    def __post_init__(self):
        n, m = self.plant.shape
        if n != m:
            raise ValueError(f"closed loop needs a square (paired) plant, got {n}x{m}")
        if not (math.isfinite(self.h) and self.h > 0):
            raise ValueError(f"step must be positive, got {self.h}")
        if not (math.isfinite(self.horizon) and self.horizon > 0):
            raise ValueError(f"horizon must be positive, got {self.horizon}")
        if self.horizon < self.h:
            raise ValueError(f"horizon {self.horizon} is shorter than the step {self.h}")
        if not (math.isfinite(self.derivative_filter) and self.derivative_filter >= 0):
            raise ValueError(f"derivative filter must be >= 0, got {self.derivative_filter}")

    # ------------------------------------------------------------------ layout
    @property
    def n(self) -> int:
        """Number of loops."""
        return self.plant.shape[0]

    @property
    def N(self) -> int:
        """Number of steps; samples run over ``k = 0..N``."""
        return max(1, int(round(self.horizon / self.h)))

    @cached_property
    def elements(self) -> dict[tuple[int, int], DiscreteElement]:
        """Sampled nonzero elements keyed by ``(output, input)``."""
        out = {}
        for i in range(self.n):
            for j in range(self.n):
                el = self.plant[i, j]
                if not el.is_zero:
                    out[i, j] = discretize(el, self.h)
        return out

    @cached_property
    def history(self) -> tuple[int, ...]:
        """``H_j``: past inputs kept per plant input."""
        H = [1] * self.n
        for (_, j), de in self.elements.items():
            H[j] = max(H[j], de.lookback)
        return tuple(H)

    @cached_property
    def L(self) -> int:
        """Steps per block."""
        if self.block is not None:
            return max(1, min(int(self.block), self.N + 1))
        want = min(max(max(self.history), MIN_BLOCK), MAX_BLOCK)
        # Even out the blocks so the padded tail is small.
        nb = math.ceil((self.N + 1) / want)
        return math.ceil((self.N + 1) / nb)

    @property
    def n_blocks(self) -> int:
        return math.ceil((self.N + 1) / self.L)

    @cached_property
    def hist_layout(self) -> dict[tuple[int, str], slice]:
        """Slices ``(input j, sign)`` of the history vector (oldest first) and of a block's new inputs.

        The history holds ``u<sign>_j[k-H_j], ..., u<sign>_j[k-1]``; a block's
        new-input vector holds ``L`` values per ``(j, sign)`` in the same order.
        """
        lay, pos = {}, 0
        for j, H in enumerate(self.history):
            for sign in (PLUS, MINUS):
                lay[j, sign] = slice(pos, pos + H)
                pos += H
        return lay

    @property
    def n_hist(self) -> int:
        return sum(self.history) * 2

    @cached_property
    def state_layout(self) -> dict[str, slice]:
        """Slices of the (small) block state vector: element, PID and cost states."""
        lay, pos = {}, 0
        for (i, j), de in self.elements.items():
            lay[f"el{i}_{j}"] = slice(pos, pos + de.order)
            pos += de.order
        for name in ("I", "eprev", "xi", "itse", "isco"):
            lay[name] = slice(pos, pos + self.n)
            pos += self.n
        lay["_size"] = slice(0, pos)
        return lay

    @property
    def n_state(self) -> int:
        return self.state_layout["_size"].stop

    def initial_state(self, r):
        """Fold state at ``t = 0`` for set-points ``r`` (numeric or symbolic)."""
        lay = self.state_layout
        parts = []
        for key, sl in lay.items():
            if key == "_size":
                continue
            size = sl.stop - sl.start
            if key == "I":
                parts.append(-self.h * r)  # e = r "before" 0, so I[0] = 0 after the first trapezoid
            elif key in ("eprev", "xi"):
                parts.append(r)  # e(0-) = e(0) = r: no derivative kick
            else:
                parts.append(ca.DM.zeros(size))
        return ca.vertcat(*parts)

    @cached_property
    def weights(self) -> np.ndarray:
        """``(5L, n_blocks)`` per-sample weights, row groups of ``L``.

        ITSE weight of ``e+`` and of ``e-``, ISCO weight of ``u+`` and of ``u-``
        (half a step each side of a node, times ``t`` for ITSE), and the rest
        mask (``u-[0] = 0``).
        """
        N, h, L = self.N, self.h, self.L
        k = np.arange(self.n_blocks * L)
        t = k * h
        right = np.where(k < N, h / 2, 0.0)
        left = np.where((k >= 1) & (k <= N), h / 2, 0.0)
        rows = [right * t, left * t, right, left, (k >= 1).astype(float)]
        return np.vstack([r.reshape(-1, L).T for r in rows])

    # ------------------------------------------------------------------ graph
    def block_function(self, trajectories: bool = False) -> ca.Function:
        """SX function ``(s, hist, gains, r, w) -> (s_next, u_new[, y, u])`` for one block.

        ``hist`` is laid out by :attr:`hist_layout`; ``u_new`` holds the block's
        ``L`` new one-sided inputs per ``(j, sign)``; ``gains`` is
        ``(Kp1, Ki1, Kd1, Kp2, ...)``; ``w`` one column of :attr:`weights`;
        ``y`` and ``u`` are ``(n, L)`` right-limit samples. The history is not
        passed through: shifting it is left to the MX level (one memcpy-like
        copy), which keeps the SX code, and gcc's time, to the arithmetic.
        """
        n, L = self.n, self.L
        s = ca.SX.sym("s", self.n_state)
        hist = ca.SX.sym("hist", self.n_hist)
        g = ca.SX.sym("gains", 3 * n)
        r = ca.SX.sym("r", n)
        w = ca.SX.sym("w", 5 * L)
        hl = self.hist_layout
        # inputs[j][sign][H_j + q - lag] is u<sign>_j[k - lag] at block step q
        inputs = [{sign: [hist[k] for k in range(hl[j, sign].start, hl[j, sign].stop)] for sign in (PLUS, MINUS)}
                  for j in range(n)]
        elements = [sampled_element(key, de, inputs[key[1]], self.history[key[1]])
                    for key, de in self.elements.items()]
        blk = loop_block(s, self.state_layout, elements, inputs, g, r, w, L, self.h, self.derivative_filter,
                         trajectories)
        outs, names = [blk.s_next, blk.u_new], ["s_next", "u_new"]
        if trajectories:
            outs += [ca.horzcat(*blk.y), ca.horzcat(*blk.u)]
            names += ["y", "u"]
        return ca.Function("block_traj" if trajectories else "block", [s, hist, g, r, w], outs,
                           ["s", "hist", "gains", "r", "w"], names, {"cse": True})

    @cached_property
    def _block(self) -> ca.Function:
        # One instance shared by the cost and gradient graphs, so that code
        # generation emits it (and gcc compiles it) once.
        return self.block_function()

    def block_of(self, length: int) -> ca.Function:
        """The SX block of ``length`` steps in this loop's layout, as the compiled kernels read it.

        The kernels of :mod:`toolkit.codegen` run short blocks of the chain's layout; this builds
        them from this loop's own sampled elements (not sampled again), and gives the shared
        block for the loop's own length.

        Parameters
        ----------
        length : int
            Steps per block.

        Returns
        -------
        casadi.Function
            :meth:`block_function` of a loop of ``length`` steps per block.

        Raises
        ------
        toolkit.codegen.UnsupportedGraph
            Where such a block has another history or state layout.
        """
        if length == self.L:
            return self._block
        sub = SampledLoop(self.plant, self.h, self.horizon, self.derivative_filter, block=length)
        sub.__dict__["elements"] = self.elements  # the same sampled elements, not discretized again
        if sub.L != length or sub.hist_layout != self.hist_layout or sub.n_state != self.n_state:
            raise UnsupportedGraph(f"a block of {length} steps has another layout")
        return sub.block_function()

    def cost_function(self, name: str = "cost", block: ca.Function | None = None) -> ca.Function:
        """MX function ``(gains, r, wJ) -> (J, itse, isco)``; ``wJ = (w1, w2)``.

        ``block`` is the function chained (default :meth:`block_function`'s, as
        SX); another implementation of it with the same signature and values,
        such as :class:`toolkit.codegen.external.BlockLibrary`'s, gives the same graph.
        """
        n = self.n
        g = ca.MX.sym("gains", 3 * n)
        r = ca.MX.sym("r", n)
        wJ = ca.MX.sym("wJ", 2)
        sN = self._chain(self._block if block is None else block, g, r)
        lay = self.state_layout
        itse = sN[lay["itse"]]
        isco = sN[lay["isco"]]
        J = wJ[0] * ca.sum1(itse) + wJ[1] * ca.sum1(isco)
        return ca.Function(name, [g, r, wJ], [J, itse, isco], ["gains", "r", "wJ"], ["J", "itse", "isco"])

    def _chain(self, block: ca.Function, g, r, trajectories: bool = False):
        # An explicit chain of block calls rather than Function.fold: fold's nested
        # tower makes reverse mode recompute the forward pass at every level, which
        # roughly doubled the gradient's cost; the flat chain stores each block's
        # state and recomputes nothing.
        s = self.initial_state(r)
        hist = ca.MX(ca.DM.zeros(self.n_hist))
        W, L, hl = self.weights, self.L, self.hist_layout
        ys, us = [], []
        for b in range(self.n_blocks):
            out = block(s, hist, g, r, ca.DM(W[:, b]))
            s, new = out[0], out[1]
            if trajectories:
                ys.append(out[2])
                us.append(out[3])
            segs = []
            for m, ((j, sign), sl) in enumerate(hl.items()):
                H = sl.stop - sl.start
                fresh = new[m * L:(m + 1) * L]
                segs.append(fresh[L - H:] if L >= H else ca.vertcat(hist[sl.start + L:sl.stop], fresh))
            hist = ca.vertcat(*segs)
        return (s, ca.horzcat(*ys), ca.horzcat(*us)) if trajectories else s

    def gradient_function(self, name: str = "cost_grad") -> ca.Function:
        """MX function ``(gains, r, wJ) -> (J, dJ/dgains)`` by reverse-mode AD."""
        f = self.cost_function("cost_inner")
        g = ca.MX.sym("gains", 3 * self.n)
        r = ca.MX.sym("r", self.n)
        wJ = ca.MX.sym("wJ", 2)
        J = f(g, r, wJ)[0]
        return ca.Function(name, [g, r, wJ], [J, ca.gradient(J, g)], ["gains", "r", "wJ"], ["J", "grad"])

    def trajectory_function(self) -> ca.Function:
        """MX function ``(gains, r) -> (y, u, itse, isco)``, ``y, u`` of shape ``(n, N+1)``."""
        g = ca.MX.sym("gains", 3 * self.n)
        r = ca.MX.sym("r", self.n)
        sN, Y, U = self._chain(self.block_function(trajectories=True), g, r, trajectories=True)
        lay = self.state_layout
        return ca.Function("trajectory", [g, r],
                           [Y[:, :self.N + 1], U[:, :self.N + 1], sN[lay["itse"]], sN[lay["isco"]]],
                           ["gains", "r"], ["y", "u", "itse", "isco"])
