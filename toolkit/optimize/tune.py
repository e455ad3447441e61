"""One tuning run: an EA on the compiled cost, then (optionally) an Ipopt polish."""

from __future__ import annotations

import time

import numpy as np

__all__ = ["ALGORITHMS", "tune", "format_tune"]


def _algorithms():
    from .ca import ca
    from .es import es
    from .ga import ga
    return {"ga": ga, "es": es, "ca": ca}


ALGORITHMS = ("ga", "es", "ca")


def tune(plant, algorithm: str, *, seed: int = 0, budget: int | None = None, polish: bool = False,
         step: float | None = None, horizon: float | None = None, problem=None,
         stability: str = "require") -> dict:
    """Tune ``plant`` with ``algorithm`` (``"ga"``, ``"es"`` or ``"ca"``).

    ``stability="require"`` (default) keeps the EA and the polish to closed-loop
    stable gains (:class:`~toolkit.optimize.stable_cost.StableCost`); ``"settle"`` to gains
    whose every mode decays with a time constant of at most the horizon;
    ``"ignore"`` runs on the paper's plain finite-horizon cost.

    Returns
    -------
    dict
        ``gains``, ``J``, ``nfev``, ``seed``, ``budget``, ``wall_time`` (s) and,
        with ``polish``, ``polished_gains``, ``J_polished``, ``status``,
        ``iterations`` (else those are the EA's values and ``status`` is
        ``"not polished"``), ``stable`` (verdict of the final gains),
        ``stability``, plus the paper's Table III mean for paper plants.
    """
    from .common import DEFAULT_BUDGET
    from ..plants.paper import TABLE3
    from ..loop.problem import Problem

    algos = _algorithms()
    if algorithm not in algos:
        raise ValueError(f"unknown algorithm {algorithm!r}; choose one of {', '.join(algos)}")
    budget = DEFAULT_BUDGET if budget is None else int(budget)
    if budget <= 0:
        raise ValueError(f"budget must be a positive number of evaluations, got {budget}")
    from .stable_cost import STABILITY_MODES, guarded_cost
    if stability not in STABILITY_MODES:
        raise ValueError(f"stability must be one of {', '.join(STABILITY_MODES)}, got {stability!r}")
    p = problem if problem is not None else Problem(plant, step=step, horizon=horizon)
    from ..loop.stability import is_stable
    guard = guarded_cost(p, stability)
    decay = 0.0 if guard is None else guard.decay
    fun = p.cost_batch if guard is None else guard
    t0 = time.perf_counter()
    res = algos[algorithm](fun, p.bounds, budget=budget, seed=seed)
    t_ea = time.perf_counter() - t0
    out = {"plant": p.plant.key or p.plant.name, "algorithm": algorithm, "seed": seed, "budget": budget,
           "gains": np.asarray(res.x).tolist(), "J": float(p.cost(res.x)), "nfev": int(res.nfev),
           "message": res.message, "step": p.step, "horizon": p.horizon, "ea_time": t_ea,
           "stability": stability}
    if polish:
        from .polish import polish as _polish
        pr = _polish(p, res.x, require_stable=guard is not None, decay=decay)
        out.update(polished_gains=np.asarray(pr.x).tolist(), J_polished=float(pr.fun), status=pr.status,
                   iterations=int(pr.nit), polish_message=pr.message)
    else:
        out.update(polished_gains=out["gains"], J_polished=out["J"], status="not polished", iterations=0)
    out["stable"] = bool(is_stable(p, out["polished_gains"]))
    out["settled"] = bool(out["stable"] and is_stable(p, out["polished_gains"], 1.0 / p.horizon))
    out["wall_time"] = time.perf_counter() - t0
    key = out["plant"]
    if key in TABLE3:
        out["paper_mean"] = TABLE3[key][algorithm][0]
        out["paper_ca_mean"] = TABLE3[key]["ca"][0]
    return out


def format_tune(r: dict) -> str:
    def fmt(g):
        return ", ".join(f"{v:.6g}" for v in g)

    lines = [f"{r['plant']} {r['algorithm'].upper()} (seed {r['seed']}, budget {r['budget']}): "
             f"J = {r['J']:.8g} after {r['nfev']} evaluations",
             f"  gains:          {fmt(r['gains'])}"]
    if r["status"] != "not polished":
        lines += [f"  polished gains: {fmt(r['polished_gains'])}",
                  f"  polished J = {r['J_polished']:.8g}  (Ipopt: {r['status']}, {r['iterations']} iterations)"]
    if "paper_mean" in r:
        other = f", CA {r['paper_ca_mean']:.8g}" if r["algorithm"] != "ca" else ""
        lines.append(f"  paper Table III mean: {r['algorithm'].upper()} {r['paper_mean']:.8g}{other}; ours {100 * (r['J'] / r['paper_mean'] - 1):+.3f}% (EA), "
                     f"{100 * (r['J_polished'] / r['paper_ca_mean'] - 1):+.3f}% (final vs CA mean)")
    if "stable" in r:
        settle = "" if not r["stable"] else (", settles within the horizon" if r.get("settled")
                                              else ", slowest mode slower than the horizon")
        lines.append(f"  closed loop: {'stable' if r['stable'] else 'UNSTABLE'}{settle}"
                     + (" (stability not required: plain cost)" if r.get("stability") == "ignore" else ""))
    lines.append(f"  wall time {r['wall_time']:.2f} s")
    return "\n".join(lines)
