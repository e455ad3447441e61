"""Exact sampling of delayed SISO elements driven by piecewise-linear inputs.

Why piecewise linear, with jumps
--------------------------------
With an ideal derivative, the continuous-time PID output ``u(t)`` jumps
whenever a delayed input step reaches a plant output (``de/dt = -dy/dt``
jumps), and those jumps happen at sums of delays. A zero-order hold makes the
sampled loop first-order accurate in the step ``h``. Here ``u`` is instead
represented, on every step ``[k h, (k+1) h)``, by the straight line from its
right limit ``u+[k]`` to the left limit ``u-[k+1]`` of the next node. When
``h`` divides the delays all jumps fall on nodes, the representation is
second-order accurate, and each element is integrated *exactly* for it.

Delay rule
----------
Write ``delay = d*h + eps`` with integer ``d`` and ``0 <= eps < h``.

* ``d >= 1``: exact for any ``eps``. Over one step the delayed input crosses
  at most one node of ``u``; the new state is a linear combination of
  ``u+[k-d-1], u-[k-d], u+[k-d], u-[k-d+1]`` (segments ``k-d-1`` and ``k-d``).
  With ``eps > 0`` the jumps of ``u`` echo off the grid and the loop is first
  order in ``h`` again; choose ``h`` dividing the delays (the default does).
* ``d == 0`` (delay shorter than a step): the element is driven by the held
  value ``u+`` (exact zero-order hold with fractional delay) and its output
  and derivative see the previous step's input, which avoids an algebraic
  loop; this part is first order in ``h``.

The quantities the controller reads at node ``k`` are the one-sided input
values ``v+-`` and slopes ``s+-`` of the delayed input, giving
``y+- = C x + D v+-`` and ``dy/dt+- = C A x + C B v+- + D s+-``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

from ..plants.model import Element

__all__ = ["DiscreteElement", "discretize", "split_delay", "foh_integrals"]

# A delay within this relative distance of a whole number of steps counts as whole,
# so that 1.0/0.01 does not become 99 steps plus a fraction of 1 - 1e-14.
_WHOLE_TOL = 1e-9

PLUS, MINUS = "+", "-"


@dataclass(frozen=True)
class DiscreteElement:
    """Sampled element. A *term* ``(sign, lag, c)`` stands for ``c * u<sign>[k - lag]``.

    Attributes
    ----------
    Phi : (n, n) array
        State transition over one step.
    x_terms : list of (str, int, (n,) array)
        ``x[k+1] = Phi x[k] + sum c * u<sign>[k - lag]``.
    v_terms, s_terms : dict sign -> list of (str, int, float)
        Delayed input value and slope seen at node ``k`` from the right (``+``)
        and the left (``-``).
    C, CA : (n,) arrays; D, CB : float
        Output and derivative maps.
    d, eps : int, float
        Delay split ``d*h + eps``.
    """

    Phi: np.ndarray
    x_terms: tuple
    v_terms: dict
    s_terms: dict
    C: np.ndarray
    CA: np.ndarray
    D: float
    CB: float
    d: int
    eps: float

    @property
    def order(self) -> int:
        return self.Phi.shape[0]

    @property
    def lookback(self) -> int:
        """Largest ``lag`` any term reads (so ``u[k-lookback]`` must be kept)."""
        lags = [t[1] for t in self.x_terms]
        for side in (PLUS, MINUS):
            lags += [t[1] for t in self.v_terms[side]] + [t[1] for t in self.s_terms[side]]
        return max(lags + [1])


def split_delay(delay: float, h: float) -> tuple[int, float]:
    """``(d, eps)`` with ``delay = d*h + eps`` and ``0 <= eps < h``."""
    d = math.floor(delay / h + _WHOLE_TOL)
    eps = max(delay - d * h, 0.0)
    if eps < _WHOLE_TOL * h:
        eps = 0.0
    return int(d), eps


def foh_integrals(A: np.ndarray, B: np.ndarray, t: float):
    """``(E, F1, F2)`` for ``x(t) = E x(0) + F1 p + F2 q`` under input ``p + q*s``.

    ``E = expm(A t)``, ``F1 = int_0^t expm(A s) ds B``,
    ``F2 = int_0^t expm(A (t-s)) B s ds``; one Van Loan block exponential.
    """
    n = A.shape[0]
    M = np.zeros((n + 2, n + 2))
    M[:n, :n] = A
    M[:n, n] = B[:, 0]
    M[n, n + 1] = 1.0
    X = expm(M * t)
    return X[:n, :n], X[:n, n], X[:n, n + 1]


def discretize(el: Element, h: float) -> DiscreteElement:
    """Sampled model of ``el`` at step ``h`` (plant time unit); see the module docstring."""
    A, B, C, D = el.realization()
    C, D = C[0], float(D[0, 0])
    d, eps = split_delay(el.delay, h)
    n = A.shape[0]
    CA = C @ A if n else np.zeros(0)
    CB = float(C @ B[:, 0]) if n else 0.0
    Phi = expm(A * h) if n else np.zeros((0, 0))
    if d == 0:
        x_terms = []
        if n:
            E2, G0, _ = foh_integrals(A, B, h - eps)
            _, Ge, _ = foh_integrals(A, B, eps)
            x_terms = [(PLUS, 1, E2 @ Ge), (PLUS, 0, G0)]
        v = [(PLUS, 1, 1.0)]
        return DiscreteElement(Phi, tuple(_nz(x_terms)), {PLUS: v, MINUS: v}, {PLUS: [], MINUS: []},
                               C, CA, D, CB, d, eps)
    x_terms = []
    if n:
        E2, F1b, F2b = foh_integrals(A, B, h - eps)
        x_terms += [(PLUS, d, F1b - F2b / h), (MINUS, d - 1, F2b / h)]
        if eps > 0:
            _, F1a, F2a = foh_integrals(A, B, eps)
            a0 = (h - eps) / h
            x_terms += [(PLUS, d + 1, E2 @ (F1a * (1 - a0) - F2a / h)),
                        (MINUS, d, E2 @ (F1a * a0 + F2a / h))]
    if eps > 0:
        a0 = (h - eps) / h
        v = [(PLUS, d + 1, 1 - a0), (MINUS, d, a0)]
        s = [(MINUS, d, 1 / h), (PLUS, d + 1, -1 / h)]
        v_terms, s_terms = {PLUS: v, MINUS: v}, {PLUS: s, MINUS: s}
    else:
        v_terms = {PLUS: [(PLUS, d, 1.0)], MINUS: [(MINUS, d, 1.0)]}
        s_terms = {PLUS: [(MINUS, d - 1, 1 / h), (PLUS, d, -1 / h)],
                   MINUS: [(MINUS, d, 1 / h), (PLUS, d + 1, -1 / h)]}
    return DiscreteElement(Phi, tuple(_nz(x_terms)), v_terms, s_terms, C, CA, D, CB, d, eps)


def _nz(terms):
    return [(s, lag, c) for s, lag, c in terms if np.any(c != 0.0)]
