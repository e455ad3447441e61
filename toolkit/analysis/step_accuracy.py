"""Accuracy of the sample step: the cost at ``h``, ``h/2``, ``h/4`` and its Richardson limit."""

from __future__ import annotations

import math

__all__ = ["convergence_rows"]


def convergence_rows(plant, gains, step=None, horizon=None) -> dict:
    """J at h, h/2, h/4 and the Richardson-extrapolated limit, on CasADi's VM.

    Parameters
    ----------
    plant : str, path or Plant
        Anything :class:`toolkit.Problem` takes.
    gains : array_like, shape (3n,)
    step : float, optional
        ``h`` (default: the plant's default step).
    horizon : float, optional
        Default: the plant's horizon.

    Returns
    -------
    dict
        ``plant``, ``step`` (h), ``J`` (the three costs), ``order`` (observed order
        of convergence, nan when the differences change sign), ``J_limit`` and
        ``rel_error_at_step`` (``J(h) / J_limit - 1``).
    """
    from ..loop.problem import Problem
    base = Problem(plant, step=step, horizon=horizon, backend="vm")
    h = base.step
    Js = [base.cost(gains)] + [Problem(plant, step=h / m, horizon=horizon, backend="vm").cost(gains)
                               for m in (2, 4)]
    d1, d2 = Js[0] - Js[1], Js[1] - Js[2]
    order = math.log2(d1 / d2) if d1 * d2 > 0 else float("nan")
    p_eff = order if math.isfinite(order) and order > 0.5 else 2.0
    limit = Js[2] + (Js[2] - Js[1]) / (2 ** p_eff - 1)
    return {"plant": base.plant.key or base.plant.name, "step": h, "J": Js, "order": order,
            "J_limit": limit, "rel_error_at_step": Js[0] / limit - 1}
