"""One block of the sampled closed loop, built in one place for the nominal and the parametric paths.

:class:`~toolkit.loop.graph.SampledLoop` bakes every element's sampled
coefficients into its block as numbers; :class:`~toolkit.loop.parametric.ParametricLoop`
reads them from SX entries of its parameter vector ``P``. Each describes its
elements as :class:`BlockElement` (coefficients numbers or SX, input reads as
positions in lists of SX) and calls :func:`loop_block`, which owns the rest of
the block: the unpacking of the state, the ``L`` steps (the plant's one-sided
outputs and slopes, the controllers' step :func:`pid_step`, the new inputs,
the element states' update), the cost integrands and the packed next state.
A change to the controller, its cost or its state (a filter, a set-point
weight, actuator limits) is made here, once, for both paths.

The two paths differ only in what their elements hold: the nominal graph keeps
``D``, ``CB`` and each sampled term as :func:`~toolkit.loop.sampling.discretize`
gives them (``y+- = C x + D (sum c u)``, the state updated term by term), the
parametric one the products per input slot (``y+- = C x + sum (D c) u``, the
state updated by one sum), which is what its ``P`` holds; the two round
differently (about 1e-15 relative in ``J``), each as it always has.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import casadi as ca
import numpy as np

from .sampling import MINUS, PLUS, DiscreteElement, foh_integrals

__all__ = ["BlockElement", "Block", "loop_block", "sampled_element", "pid_step"]


@dataclass(frozen=True, eq=False)
class BlockElement:
    """One nonzero plant element as :func:`loop_block` reads it; every coefficient a number or an SX.

    A *term* ``(c, stream, offset)`` is ``c * stream[q + offset]`` at block
    step ``q``: ``stream`` is a list of SX (one of :func:`loop_block`'s
    ``inputs`` lists, which grow by the block's new inputs as it goes, or a
    window of inputs read before the block), ``c`` a number or an SX (a
    vector of ``order`` of them in a state-update term). Terms whose ``c`` is
    the number 0 are skipped, and their stream entry is never read.

    Attributes
    ----------
    key : (int, int)
        ``(output i, input j)``.
    Phi : sequence of sequences
        ``order`` rows of the one-step state transition.
    C, CA : sequence
        Output map and its slope map (``CA`` read only without a derivative filter).
    sums : dict
        Named sums of terms, each computed once per step where an output reads it.
    y, yd : dict
        Per side ``"+"``, ``"-"``: ``(scale, name)`` pairs, ``y = C x + sum scale * sums[name]``
        and ``dy/dt = CA x + sum scale * sums[name]`` in that order (``scale`` None: the sum as it is;
        a zero number: nothing).
    x_each : tuple
        State-update terms added to ``Phi x`` one after the other.
    x_sum : tuple or None
        State-update terms whose sum is added to ``Phi x`` as one, after ``x_each``.
    """

    key: tuple
    Phi: tuple
    C: tuple
    CA: tuple
    sums: dict
    y: dict
    yd: dict
    x_each: tuple = ()
    x_sum: tuple | None = None

    @property
    def order(self) -> int:
        return len(self.Phi)


class Block(NamedTuple):
    """What :func:`loop_block` returns: SX expressions of the block's symbols."""

    s_next: ca.SX
    """The state after the block, laid out as the state it was given."""
    u_new: ca.SX
    """The block's ``L`` new one-sided inputs per ``(input j, sign)``, ``j`` then ``+``, ``-``."""
    y: list
    """Per step the ``n`` right-limit outputs (empty unless ``trajectories``)."""
    u: list
    """Per step the ``n`` right-limit inputs (empty unless ``trajectories``)."""


def loop_block(s, layout: dict, elements, inputs: list, g, r, w, L: int, h: float, Tf: float,
               trajectories: bool = False) -> Block:
    """The arithmetic of one block of ``L`` steps of the closed loop.

    Parameters
    ----------
    s : SX
        The block's state, laid out by ``layout`` (:attr:`SampledLoop.state_layout`:
        ``el<i>_<j>`` per element, then ``I``, ``eprev``, ``xi``, ``itse``, ``isco``).
    layout : dict of str to slice
        That layout.
    elements : sequence of BlockElement
        The plant's nonzero elements, in the order their outputs are summed.
    inputs : list of dict
        Per plant input ``j`` and sign, the list of SX the elements' terms read
        as ``u<sign>_j`` before the block; extended in place, step by step,
        with the block's new inputs.
    g, r, w : SX
        Gains ``(Kp1, Ki1, Kd1, ...)``, set-points (``n``), and the block's
        weight column (``5 L``, :attr:`SampledLoop.weights`).
    L : int
        Steps in the block.
    h, Tf : float
        Step and derivative filter time constant (0: ideal derivative), plant time unit.
    trajectories : bool
        Also return each step's right-limit outputs and inputs.

    Returns
    -------
    Block
    """
    n = len(inputs)

    def part(key):
        return [s[k] for k in range(layout[key].start, layout[key].stop)]

    x = {el.key: part(f"el{el.key[0]}_{el.key[1]}") for el in elements}
    start = [{sign: len(inputs[j][sign]) for sign in (PLUS, MINUS)} for j in range(n)]
    I, ep, xi, itse, isco = (part(k) for k in ("I", "eprev", "xi", "itse", "isco"))
    pid = pid_step(n, L, h, Tf, g, r, w)
    ys, us = [], []
    for q in range(L):
        y = {PLUS: [0] * n, MINUS: [0] * n}
        yd = {PLUS: [0] * n, MINUS: [0] * n}
        for el in elements:
            i, xe, sums = el.key[0], x[el.key], {}

            def scaled(scale, name):
                if scale is not None and not isinstance(scale, ca.SX) and scale == 0.0:
                    return 0
                if name not in sums:
                    sums[name] = _lin(el.sums[name], q)
                return sums[name] if scale is None else _scale(scale, sums[name])

            cx = _dot(el.C, xe)
            cax = _dot(el.CA, xe) if not Tf else 0
            for side in (PLUS, MINUS):
                acc = _add(y[side][i], cx)
                for scale, name in el.y[side]:
                    acc = _add(acc, scaled(scale, name))
                y[side][i] = acc
                if not Tf:
                    acc = _add(yd[side][i], cax)
                    for scale, name in el.yd[side]:
                        acc = _add(acc, scaled(scale, name))
                    yd[side][i] = acc
        ums, ups = pid(q, y, yd, I, ep, xi, itse, isco)
        for j in range(n):
            inputs[j][MINUS].append(ums[j])
            inputs[j][PLUS].append(ups[j])
        for el in elements:
            xo, o = x[el.key], el.order
            xn = [_dot(el.Phi[a], xo) for a in range(o)]
            for c, stream, off in el.x_each:
                u_ref = stream[q + off]
                xn = [_add(xn[a], _scale(c[a], u_ref)) for a in range(o)]
            if el.x_sum is not None:
                xn = [_add(xn[a], _lin([(c[a], stream, off) for c, stream, off in el.x_sum], q)) for a in range(o)]
            x[el.key] = xn
        if trajectories:
            ys.append(ca.vertcat(*y[PLUS]))
            us.append(ca.vertcat(*ups))

    parts = []
    for key in layout:
        if key.startswith("el"):
            i, j = map(int, key[2:].split("_"))
            parts += x[i, j]
    parts += I + ep + xi + itse + isco
    new = [v for j in range(n) for sign in (PLUS, MINUS) for v in inputs[j][sign][start[j][sign]:]]
    return Block(ca.vertcat(*parts), ca.vertcat(*new), ys, us)


def sampled_element(key: tuple, de: DiscreteElement, inputs: dict, H: int) -> BlockElement:
    """A sampled element (:func:`~toolkit.loop.sampling.discretize`) as :func:`loop_block` reads it.

    The outputs keep ``D`` and ``CB`` apart from the input terms
    (``y+- = C x + D v+-``, ``dy/dt+- = CA x + CB v+- + D s+-``) and the
    state takes its terms one by one: the nominal graph's arithmetic.

    Parameters
    ----------
    key : (int, int)
        ``(output i, input j)``.
    de : DiscreteElement
        The sampled element; its coefficients (``Phi``, ``C``, ``CA``, ``D``,
        ``CB``, the terms' ``c``) numbers, as :func:`~toolkit.loop.sampling.discretize`
        gives them, or SX (the same arithmetic on symbols: the same values).
    inputs : dict
        Input ``j``'s lists of one-sided inputs (sign to list), as passed to :func:`loop_block`.
    H : int
        How many inputs those lists hold before the block (at least ``de``'s lookback).

    Returns
    -------
    BlockElement
    """
    def terms(ts):
        return tuple((c, inputs[sign], H - lag) for sign, lag, c in ts)

    sums, y, yd = {}, {}, {}
    for side in (PLUS, MINUS):
        sums["v" + side], sums["s" + side] = terms(de.v_terms[side]), terms(de.s_terms[side])
        y[side] = ((de.D, "v" + side),)
        yd[side] = ((de.CB, "v" + side), (de.D, "s" + side))
    return BlockElement(key, tuple(tuple(row) for row in de.Phi), tuple(de.C), tuple(de.CA), sums, y, yd,
                        x_each=terms(de.x_terms))


def pid_step(n: int, L: int, h: float, Tf: float, g, r, w):
    """The controllers' step inside :func:`loop_block`.

    Parameters
    ----------
    n, L : int
        Loops, and steps per block.
    h, Tf : float
        Step and derivative filter time constant (0: ideal derivative).
    g, r, w : SX
        The block's gains ``(Kp1, Ki1, Kd1, ...)``, set-points and weight column
        (:attr:`SampledLoop.weights`).

    Returns
    -------
    callable
        ``step(q, y, yd, I, ep, xi, itse, isco) -> (u-, u+)`` for block step ``q``:
        ``y``, ``yd`` map a side to the ``n`` one-sided outputs and output slopes,
        the state lists are updated in place, and the new one-sided inputs come
        back as two lists of ``n``.
    """
    Kp, Ki, Kd = ([g[3 * i + c] for i in range(n)] for c in range(3))
    if Tf:
        fE, fF1, fF2 = foh_integrals(np.array([[-1 / Tf]]), np.array([[1 / Tf]]), h)
        fa, fb = float(fF1[0] - fF2[0] / h), float(fF2[0] / h)

    def step(q, y, yd, I, ep, xi, itse, isco):
        ums, ups = [], []
        for i in range(n):
            em, epl = _sub(r[i], y[MINUS][i]), _sub(r[i], y[PLUS][i])
            I[i] = _add(I[i], _mul(h / 2, _add(ep[i], em)))
            if Tf:
                xi[i] = _add(_add(_mul(float(fE[0, 0]), xi[i]), _mul(fa, ep[i])), _mul(fb, em))
                Dm, Dp = _mul(Kd[i], _div(_sub(em, xi[i]), Tf)), _mul(Kd[i], _div(_sub(epl, xi[i]), Tf))
            else:
                Dm, Dp = _mul(-Kd[i], yd[MINUS][i]), _mul(-Kd[i], yd[PLUS][i])
            um = _mul(w[4 * L + q], _add(_add(_mul(Kp[i], em), _mul(Ki[i], I[i])), Dm))
            upl = _add(_add(_mul(Kp[i], epl), _mul(Ki[i], I[i])), Dp)
            ep[i] = epl
            itse[i] = _add(_add(itse[i], _mul(w[q], _sq(epl))), _mul(w[L + q], _sq(em)))
            isco[i] = _add(_add(isco[i], _mul(w[2 * L + q], _sq(upl))), _mul(w[3 * L + q], _sq(um)))
            ums.append(um)
            ups.append(upl)
        return ums, ups
    return step


# The block's arithmetic builds tens of thousands of SX scalars. CasADi's Python operators reach the
# same SX::binary through an overloaded wrapper that tries many argument types, several times slower
# than calling it directly: these make the nodes the operators make (``ca.SX(v)`` is the conversion
# the operators apply to a Python number; the simplifications are SX::binary's own), so the graph and
# its generated code are unchanged. Two Python numbers stay Python arithmetic, as with the operators.
def _binary(op, fallback):
    def f(a, b):
        sa, sb = isinstance(a, ca.SX), isinstance(b, ca.SX)
        if not (sa or sb):
            return fallback(a, b)
        return ca.SX.binary(op, a if sa else ca.SX(a), b if sb else ca.SX(b))
    return f


_add = _binary(ca.OP_ADD, lambda a, b: a + b)
_sub = _binary(ca.OP_SUB, lambda a, b: a - b)
_mul = _binary(ca.OP_MUL, lambda a, b: a * b)
_div = _binary(ca.OP_DIV, lambda a, b: a / b)


def _sq(x):
    return x ** 2 if not isinstance(x, ca.SX) else ca.SX.binary(ca.OP_POW, x, ca.SX(2))


def _coef(c):
    """``c`` as the block multiplies by it (an SX as it is, a number as a float), or None for the number 0."""
    if isinstance(c, ca.SX):
        return c
    return float(c) if c != 0.0 else None


def _dot(coefs, xs):
    """``sum c x`` left to right over the nonzero ``c``; 0 when there is none."""
    acc = 0
    for c, xv in zip(coefs, xs):
        c = _coef(c)
        if c is not None:
            acc = _add(acc, _mul(c, xv))
    return acc


def _lin(terms, q: int):
    """``sum c * stream[q + offset]`` over the terms with a nonzero ``c``, left to right."""
    acc = 0
    for c, stream, off in terms:
        c = _coef(c)
        if c is not None:
            acc = _add(acc, _mul(c, stream[q + off]))
    return acc


def _scale(c, v):
    c = _coef(c)
    return _mul(c, v) if c is not None else 0
