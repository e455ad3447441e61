"""A plain NumPy step loop of the sampled closed loop, with ring-buffer delay lines.

Independent of CasADi and of the block/unrolling machinery: it walks the
samples one by one, keeping each input's one-sided values ``u+-`` in a ring
buffer, and applies the equations of :mod:`toolkit.loop.graph` directly.
Tests compare the compiled graph against it; ``bench`` uses it as the
straightforward baseline. Slow (Python per step); not for optimization.
"""

from __future__ import annotations

import numpy as np

from ..loop.graph import SampledLoop
from ..loop.sampling import MINUS, PLUS, foh_integrals

__all__ = ["simulate_reference"]


def simulate_reference(loop: SampledLoop, gains, r=None, weights=(1.0, 1.0)):
    """Simulate ``loop`` step by step.

    Returns
    -------
    dict
        ``J``, ``itse`` (n,), ``isco`` (n,), and right-limit ``y``, ``u`` of shape ``(n, N+1)``.
    """
    n, h, N, Tf = loop.n, loop.h, loop.N, loop.derivative_filter
    g = np.asarray(gains, dtype=float).reshape(n, 3)
    Kp, Ki, Kd = g[:, 0], g[:, 1], g[:, 2]
    r = np.ones(n) if r is None else np.asarray(r, dtype=float)
    els = loop.elements
    x = {ij: np.zeros(de.order) for ij, de in els.items()}
    size = max(loop.history) + 2
    ring = {PLUS: np.zeros((n, size)), MINUS: np.zeros((n, size))}  # u<sign>_j[k] at k % size

    def u_at(sign, j, k):
        return ring[sign][j, k % size] if k >= 0 else 0.0

    def lin(terms, j, k):
        return sum(c * u_at(sign, j, k - lag) for sign, lag, c in terms)

    if Tf:
        fE, fF1, fF2 = foh_integrals(np.array([[-1 / Tf]]), np.array([[1 / Tf]]), h)
    I, xi, e_prev = np.zeros(n), r.copy(), r.copy()
    itse, isco = np.zeros(n), np.zeros(n)
    Y, U = np.zeros((n, N + 1)), np.zeros((n, N + 1))
    for k in range(N + 1):
        y = {PLUS: np.zeros(n), MINUS: np.zeros(n)}
        ydot = {PLUS: np.zeros(n), MINUS: np.zeros(n)}
        for (i, j), de in els.items():
            for side in (PLUS, MINUS):
                v = lin(de.v_terms[side], j, k)
                y[side][i] += de.C @ x[i, j] + de.D * v
                ydot[side][i] += de.CA @ x[i, j] + de.CB * v + de.D * lin(de.s_terms[side], j, k)
        e = {side: r - y[side] for side in (PLUS, MINUS)}
        I = I + h / 2 * (e_prev + e[MINUS]) if k else np.zeros(n)
        if Tf:
            xi = fE[0, 0] * xi + (fF1[0] - fF2[0] / h) * e_prev + fF2[0] / h * e[MINUS]
            D = {side: Kd * (e[side] - xi) / Tf for side in (PLUS, MINUS)}
        else:
            D = {side: -Kd * ydot[side] for side in (PLUS, MINUS)}
        u = {side: Kp * e[side] + Ki * I + D[side] for side in (PLUS, MINUS)}
        if k == 0:
            u[MINUS] = np.zeros(n)  # at rest before the step
        e_prev = e[PLUS]
        t = k * h
        if k < N:
            itse += h / 2 * t * e[PLUS] ** 2
            isco += h / 2 * u[PLUS] ** 2
        if k >= 1:
            itse += h / 2 * t * e[MINUS] ** 2
            isco += h / 2 * u[MINUS] ** 2
        for side in (PLUS, MINUS):
            ring[side][:, k % size] = u[side]
        for (i, j), de in els.items():
            x[i, j] = de.Phi @ x[i, j] + sum(c * u_at(sign, j, k - lag) for sign, lag, c in de.x_terms)
        Y[:, k], U[:, k] = y[PLUS], u[PLUS]
    J = weights[0] * itse.sum() + weights[1] * isco.sum()
    return {"J": float(J), "itse": itse, "isco": isco, "y": Y, "u": U}
