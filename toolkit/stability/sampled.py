"""The sampled loop's stability: the spectral radius of its one-step map.

The sampled loop of :mod:`toolkit.loop.graph` is linear in its state. Its one-step map (one step
of :class:`~toolkit.loop.graph.SampledLoop` with ``block=1``, followed by the shift of the input
history) is differentiated by CasADi and the largest ``|eigenvalue|`` of that Jacobian is the
spectral radius: the sampled loop is stable iff it is ``< 1``.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from ..loop.graph import SampledLoop
from .tables import cache

__all__ = ["DENSE_LIMIT", "STABILITY_TOL", "one_step_function", "sampled_closed_loop_matrix",
           "sampled_spectral_radius"]

#: Closed-loop matrices up to this size go to ``numpy.linalg.eigvals``; larger ones to
#: ``scipy.sparse.linalg.eigs`` (largest magnitude).
DENSE_LIMIT = 4000

#: The sampled loop counts as stable when its spectral radius is ``< 1 - STABILITY_TOL``.
STABILITY_TOL = 1e-10


def _loop_of(problem_or_loop) -> SampledLoop:
    """The one-step (``block=1``) copy of a Problem's or a SampledLoop's loop."""
    loop = problem_or_loop if isinstance(problem_or_loop, SampledLoop) else problem_or_loop.loop
    return SampledLoop(loop.plant, loop.h, loop.horizon, loop.derivative_filter, block=1)



def one_step_function(loop: SampledLoop) -> ca.Function:
    """SX function ``(z, gains, r, w) -> z_next`` of one sampled step, ``z = [s; hist]``.

    ``loop`` must have ``block=1`` (``loop.L == 1``). ``s`` is the full block
    state of :attr:`SampledLoop.state_layout` (cost accumulators included),
    ``hist`` the input history of :attr:`SampledLoop.hist_layout`; the new
    history is the old one shifted by one step with the new ``u+-`` appended,
    exactly as :meth:`SampledLoop._chain` does between blocks.
    """
    if loop.L != 1:
        raise ValueError(f"one_step_function needs a block=1 loop, got L={loop.L}")
    blk = loop.block_function()
    ns, nh = loop.n_state, loop.n_hist
    z = ca.SX.sym("z", ns + nh)
    g = ca.SX.sym("gains", 3 * loop.n)
    r = ca.SX.sym("r", loop.n)
    w = ca.SX.sym("w", 5)
    s, hist = z[:ns], z[ns:]
    s_next, u_new = blk(s, hist, g, r, w)
    segs = [s_next]
    for m, (_, sl) in enumerate(loop.hist_layout.items()):
        segs.append(ca.vertcat(hist[sl.start + 1:sl.stop], u_new[m]))
    return ca.Function("one_step", [z, g, r, w], [ca.vertcat(*segs)], ["z", "gains", "r", "w"], ["z_next"])


def _jacobian_function(loop: SampledLoop) -> ca.Function:
    """``gains -> d z_next / d z`` of :func:`one_step_function` (cached per plant, step and filter)."""
    def build():
        F = one_step_function(loop)
        z = ca.SX.sym("z", F.size1_in(0))
        g = ca.SX.sym("gains", F.size1_in(1))
        zn = F(z, g, ca.DM.zeros(loop.n), ca.DM([0, 0, 0, 0, 1]))
        return ca.Function("one_step_jac", [g], [ca.jacobian(zn, z)])
    return cache.get(loop.plant, "one-step jacobian", (loop.h, loop.derivative_filter), build)


def _dynamic_indices(loop: SampledLoop, gains) -> np.ndarray:
    """Indices of ``z`` that are closed-loop dynamics.

    Left out: the cost accumulators ``itse``/``isco`` (outputs, not
    dynamics); ``xi`` when ``Tf = 0`` (never updated: an exact eigenvalue 1);
    ``I_i`` of a loop with ``Ki_i = 0`` (an integrator the controller never
    reads: unobservable, eigenvalue exactly 1).
    """
    lay = loop.state_layout
    drop = set()
    for key in ("itse", "isco"):
        drop.update(range(lay[key].start, lay[key].stop))
    if loop.derivative_filter == 0.0:
        drop.update(range(lay["xi"].start, lay["xi"].stop))
    g = np.asarray(gains, dtype=float)
    for i in range(loop.n):
        if g[3 * i + 1] == 0.0:
            drop.add(lay["I"].start + i)
    return np.array([k for k in range(loop.n_state + loop.n_hist) if k not in drop], dtype=int)


def sampled_closed_loop_matrix(problem_or_loop, gains):
    """Transition matrix ``A`` of the sampled closed loop, ``z[k+1] = A z[k] + b r``.

    Parameters
    ----------
    problem_or_loop : Problem or SampledLoop
        The loop (plant, step, derivative filter) to linearize; its block
        length does not matter (the one-step map is rebuilt with ``block=1``).
    gains : array_like, shape (3n,)

    Returns
    -------
    A : scipy.sparse.csc_matrix
        Over the dynamic part of ``z = [s; hist]`` (see :func:`_dynamic_indices`):
        element states, ``I``, ``eprev``, ``xi`` (filtered derivative only) and
        the delay-line history ``u+-``.
    index : ndarray of int
        Positions of those rows/columns in ``z``.
    """
    loop = _loop_of(problem_or_loop)
    g = np.asarray(gains, dtype=float).ravel()
    if g.size != 3 * loop.n:
        raise ValueError(f"expected {3 * loop.n} gains, got {g.size}")
    J = _jacobian_function(loop)(g).sparse().tocsc()
    idx = _dynamic_indices(loop, g)
    return J[idx][:, idx], idx


def sampled_spectral_radius(problem_or_loop, gains) -> float:
    """Spectral radius of the sampled closed loop's one-step map.

    Parameters
    ----------
    problem_or_loop : Problem or SampledLoop
        The plant, step ``h`` and derivative filter.
    gains : array_like, shape (3n,)
        Decentralized PID gains.

    Returns
    -------
    float
        The largest eigenvalue magnitude; ``< 1 - STABILITY_TOL`` means stable;
        ``inf`` for non-finite gains.

    Notes
    -----
    The loop (same plant, step ``h`` and derivative filter as the problem) is
    linear in ``z = [element states, I, eprev, (xi), input history u+-]``; its
    one-step Jacobian (CasADi, exact) is the transition matrix. Its size is a
    few hundred for the paper's plants at their default steps (WB 412, VL 442,
    WW 213, OR 132; the 3 x 3 OLMR 814), so the eigenvalues are computed densely
    (``numpy.linalg.eigvals``, LAPACK ``geev`` with balancing); above
    :data:`DENSE_LIMIT` the largest-magnitude eigenvalue comes from
    ``scipy.sparse.linalg.eigs``.

    The sampled loop is stable iff the value is ``< 1`` (we use
    ``< 1 - STABILITY_TOL``). The integrators put slow closed-loop modes just
    inside the unit circle (``exp(-h/T_slow)``), never on it, when the loop is
    stable. The history shift is nilpotent, so its long Jordan chains make
    ``geev`` return a ring of spurious eigenvalues of radius about
    ``eps**(1/H)`` (~0.8): harmless here, but the radius is meaningful only
    above that ring.
    Returns ``inf`` for non-finite gains.
    """
    g = np.asarray(gains, dtype=float).ravel()
    if not np.all(np.isfinite(g)):
        return math.inf
    A, _ = sampled_closed_loop_matrix(problem_or_loop, g)
    if A.shape[0] == 0:
        return 0.0
    if A.shape[0] <= DENSE_LIMIT:
        ev = np.linalg.eigvals(A.toarray())
    else:
        from scipy.sparse.linalg import eigs
        ev = eigs(A, k=6, which="LM", return_eigenvectors=False, maxiter=20000, tol=1e-12)
    return float(np.max(np.abs(ev)))
