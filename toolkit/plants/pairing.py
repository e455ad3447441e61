"""Input-output pairing of square plants: Niederlinski index and RGA-based pairing advice."""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from .model import Plant, PlantError

__all__ = ["niederlinski", "pairing_advice", "PairingOption", "PairingAdvice", "MAX_PAIRING_SIZE"]

#: Largest plant for which :func:`pairing_advice` enumerates all n! pairings.
MAX_PAIRING_SIZE = 6


def _ni(K: np.ndarray) -> float:
    d = np.prod(np.diag(K))
    return float(np.linalg.det(K) / d) if d != 0 else float("nan")


def niederlinski(plant: Plant, pairing=None) -> float:
    """Niederlinski index ``NI = det G(0) / prod_i G_ii(0)`` of the paired plant.

    Parameters
    ----------
    plant : Plant
        A plant with at least as many inputs as outputs.
    pairing : sequence of int, optional
        ``pairing[i]`` is the input paired with output ``i`` (as in
        :meth:`Plant.paired`; unpaired inputs are dropped); default the diagonal.

    Returns
    -------
    float
        ``NI``. For a stable plant with integral action in every loop, ``NI < 0``
        means the closed loop is unstable for every tuning (Niederlinski 1971;
        Grosdidier, Morari and Holt 1985); ``NI > 0`` is necessary, not sufficient,
        for ``n > 2``.

    Raises
    ------
    PlantError
        Fewer inputs than outputs, a bad pairing, or a loop through a zero
        steady-state gain.
    """
    K = plant.paired(pairing).dcgain()
    ni = _ni(K)
    if np.isnan(ni):
        raise PlantError(f"plant {plant.name!r}: pairing {pairing} pairs a loop through a zero "
                         f"steady-state gain (diagonal {np.diag(K).tolist()})")
    return ni


@dataclass(frozen=True)
class PairingOption:
    """One pairing and its steady-state interaction measures.

    Attributes
    ----------
    pairing : tuple of int
        ``pairing[i]`` is the input of loop ``i`` (output ``i``).
    rga : tuple of float
        Relative gains ``lambda_ii`` of the paired plant.
    niederlinski : float
        Niederlinski index (NaN if a loop has a zero steady-state gain).
    score : float
        ``sum_i |ln |lambda_ii||``; smaller is less interaction (0 is none).
    """

    pairing: tuple
    rga: tuple
    niederlinski: float
    score: float

    @property
    def feasible(self) -> bool:
        """All ``lambda_ii > 0`` and ``NI > 0``."""
        return all(x > 0 for x in self.rga) and self.niederlinski > 0


@dataclass(frozen=True)
class PairingAdvice:
    """All pairings of a plant, best first, and the recommended one.

    Attributes
    ----------
    plant : str
        Plant name.
    options : tuple of PairingOption
        Every pairing, feasible ones first, each group by increasing score.
    recommended : PairingOption or None
        The first feasible option, or None if no pairing is feasible.
    """

    plant: str
    options: tuple
    recommended: PairingOption | None

    def explain(self) -> str:
        """One paragraph on how the recommendation was made."""
        n = len(self.options[0].pairing)
        feasible = sum(o.feasible for o in self.options)
        head = (f"For {self.plant} all {len(self.options)} pairings of the {n} outputs with the "
                f"{n} inputs were compared at steady state. A pairing is acceptable when every "
                f"paired relative gain lambda_ii is positive (a negative one makes the loop's "
                f"sign flip when the other loops open or close) and the Niederlinski index "
                f"NI = det G(0) / prod G_ii(0) is positive (NI < 0 makes integral control "
                f"unstable for any tuning); among those the one with the smallest "
                f"sum |ln lambda_ii| interacts least (closing the other loops scales loop i's "
                f"gain by 1/lambda_ii, so 0.5 and 2 are equally far from 1). {feasible} of "
                f"{len(self.options)} "
                f"pairings are acceptable. ")
        r = self.recommended
        if r is None:
            return head + ("None is recommended: decentralized integral control of this plant "
                           "needs decoupling or a different choice of variables.")
        loops = ", ".join(f"y{i + 1}-u{j + 1}" for i, j in enumerate(r.pairing))
        diag = " (the diagonal)" if r.pairing == tuple(range(n)) else ""
        return head + (f"Recommended: {loops}{diag}, with lambda_ii = "
                       f"{', '.join(f'{x:.4g}' for x in r.rga)}, NI = {r.niederlinski:.4g} and "
                       f"sum |ln lambda_ii| = {r.score:.4g}. This is a steady-state screen only; "
                       f"check the dynamics (delays, right-half-plane zeros) of the chosen loops.")


def pairing_advice(plant: Plant) -> PairingAdvice:
    """Enumerate every input permutation of a square plant and recommend a pairing.

    For each pairing ``p`` (loop ``i`` = output ``i`` with input ``p[i]``) the
    paired RGA diagonal ``lambda_ii`` and the Niederlinski index are computed.
    The recommendation is the pairing with all ``lambda_ii > 0`` and ``NI > 0``
    whose relative gains are closest to 1 in ratio: it minimizes
    ``sum_i |ln lambda_ii|`` (ties: the earlier permutation in lexicographic
    order, so the diagonal wins a tie). The apparent gain of loop ``i`` changes
    by the factor ``1/lambda_ii`` when the other loops close, so ``lambda = 0.05``
    is much worse than ``lambda = 3.5``, although ``|lambda - 1|`` says otherwise
    (on Alatiqi's A1 that metric would pick a pairing with ``lambda = 0.05``).

    Parameters
    ----------
    plant : Plant
        A square plant, at most ``MAX_PAIRING_SIZE`` x ``MAX_PAIRING_SIZE``,
        with a nonsingular steady-state gain.

    Returns
    -------
    PairingAdvice
    """
    n, m = plant.shape
    if n != m or n > MAX_PAIRING_SIZE:
        raise PlantError(f"plant {plant.name!r}: pairing advice needs a square plant of at most "
                         f"{MAX_PAIRING_SIZE}x{MAX_PAIRING_SIZE}, shape is {n}x{m}")
    lam = plant.rga()  # the paired plant's RGA is this one's, columns permuted
    K = plant.dcgain()
    options = []
    for p in itertools.permutations(range(n)):
        rga = tuple(float(lam[i, j]) for i, j in enumerate(p))
        with np.errstate(divide="ignore"):
            score = float(np.sum(np.abs(np.log(np.abs(rga)))))
        options.append(PairingOption(p, rga, _ni(K[:, list(p)]), score))
    options.sort(key=lambda o: (not o.feasible, o.score))  # stable: ties keep permutation order
    best = options[0] if options[0].feasible else None
    return PairingAdvice(plant.name, tuple(options), best)
