"""One call for the stability and robustness figures of a tuned controller."""

from __future__ import annotations

import numpy as np
from scipy.optimize import OptimizeResult

__all__ = ["Analysis", "analyze", "WORST_CASE_REL"]

#: Relative size of the worst-case perturbation of every plant gain and delay (+-20 %).
WORST_CASE_REL = 0.2

_MARGIN_KEYS = ("gain_margin", "gain_margin_db", "phase_margin_deg", "w_phase_crossover", "w_gain_crossover")


class Analysis(OptimizeResult):
    """Stability and robustness figures of one controller on one problem.

    A ``dict`` whose keys are also attributes (like
    :class:`scipy.optimize.OptimizeResult`), so that it serializes as it is.

    Attributes
    ----------
    plant : str
        The plant's catalogue key (or its name).
    gains : list of float
        The ``3n`` gains analyzed.
    J : float
        Nominal cost.
    stable : bool
        Closed-loop verdict (the sampled spectral radius, checked by the Nyquist
        criterion with exact delays).
    spectral_radius : float
        Sampled closed loop's spectral radius.
    nyquist_stable, agree : bool
        The Nyquist verdict, and whether it agrees with the spectral radius.
    Lcm_db, Lcm_w : float
        Luyben's biggest log modulus (dB) and its frequency (rad per plant time unit).
    margins : list of dict
        Per loop, the others closed: ``gain_margin``, ``gain_margin_db``,
        ``phase_margin_deg``, ``w_phase_crossover``, ``w_gain_crossover``.
    J_worst_20pct : float
        Worst J over the perturbed plants (every gain and delay off by +-20 %), unstable
        ones included (their finite-horizon J measures divergence).
    J_worst_stable_20pct : float
        Worst J over the stable perturbed plants only (``nan`` if none is stable).
    worst_case_mode : str
    worst_case_corners, worst_case_unstable : int
        Corners evaluated, and how many of them gave an unstable loop.
    """


def _plain_float(v):
    try:
        return float(v)
    except (TypeError, ValueError):
        return v


def analyze(problem, gains, worst_case: str = "sample", n: int = 32, seed: int = 0) -> Analysis:
    """Stability verdict and robustness figures of decentralized PID ``gains`` on ``problem``.

    Parameters
    ----------
    problem : Problem
        The plant, horizon, step and weights.
    gains : array_like, shape (3n,)
        ``(Kp1, Ki1, Kd1, ..., Kpn, Kin, Kdn)``.
    worst_case : {"sample", "corners", None}
        ``"sample"``: ``n`` corners of the +-20 % box of every gain and delay,
        drawn with ``seed``; ``"corners"``: every corner; None: no worst case
        (its fields are ``nan`` and 0; e.g. when a held-out sample,
        :func:`toolkit.analysis.robust_validation.validate_robust`, replaces it).
    n : int
        Sampled corners (``worst_case="sample"``).
    seed : int
        Seed of the corner sample.

    Returns
    -------
    Analysis
        See :class:`Analysis`.
    """
    from ..stability import closed_loop_stable
    from .robustness import loop_margins, luyben_lcm, worst_case_cost
    g = problem.check_gains(gains)
    st = closed_loop_stable(problem, g)
    Tf = problem.loop.derivative_filter
    plant = problem.loop.plant
    Lcm, w_peak = luyben_lcm(plant, g, Tf)
    margins = loop_margins(plant, g, Tf)
    if worst_case is None:
        wc = {"worst_J": float("nan"), "worst_J_stable": float("nan"), "J": (), "n_unstable": 0}
    else:
        wc = worst_case_cost(problem, g, rel=WORST_CASE_REL, mode=worst_case, n=n, seed=seed)
    return Analysis(
        plant=problem.plant.key or problem.plant.name, gains=g.tolist(), J=problem.cost(g),
        stable=bool(st["stable"]), spectral_radius=float(st["spectral_radius"]),
        nyquist_stable=bool(st["nyquist"]["stable"]), agree=bool(st["agree"]),
        Lcm_db=float(Lcm), Lcm_w=float(w_peak),
        margins=[{k: _plain_float(m.get(k)) for k in _MARGIN_KEYS if k in m} for m in margins],
        J_worst_20pct=float(wc["worst_J"]), J_worst_stable_20pct=float(wc["worst_J_stable"]),
        worst_case_mode=worst_case,
        worst_case_corners=int(np.size(wc["J"])), worst_case_unstable=int(wc["n_unstable"]))
