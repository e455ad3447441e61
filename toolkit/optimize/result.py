"""The result object returned by the evolutionary optimizers (scipy style)."""

from __future__ import annotations

import numpy as np

__all__ = ["OptimizeResult"]


class OptimizeResult(dict):
    """Result of an optimizer run: a ``dict`` whose keys are also attributes.

    Modelled on :class:`scipy.optimize.OptimizeResult`. The evolutionary
    optimizers of this package (:func:`toolkit.ga`, :func:`toolkit.es`,
    :func:`toolkit.ca`) fill at least these fields:

    Attributes
    ----------
    x : ndarray, shape (d,)
        Best vector found.
    fun : float
        Its cost (``inf`` when no finite cost was ever seen).
    nfev : int
        Number of individual cost evaluations used (``<= budget``).
    nit : int
        Number of generations after the initial population.
    message : str
        Why the run stopped.
    success : bool
        True when the run stopped normally (budget exhausted or target
        reached) and found a finite cost.
    seed : int or None
        Integer seed that reproduces the run (the fresh entropy when
        ``seed=None`` was given), or None when a Generator was passed.
    history : ndarray, shape (nit + 1, 2)
        One row per generation, the initial population being row 0:
        ``(evaluations used so far, best cost so far)``.
    algorithm : str
        ``"ga"``, ``"es"`` or ``"ca"``.
    options : dict
        The settings actually used (defaults filled in).

    Algorithms add their own fields (e.g. ``sigma_history`` for the ES,
    ``belief`` for the cultural algorithm).
    """

    def __getattr__(self, name):
        try:
            return self[name]
        except KeyError as e:
            raise AttributeError(name) from e

    __setattr__ = dict.__setitem__
    __delattr__ = dict.__delitem__

    def __dir__(self):
        return list(self.keys())

    def __repr__(self):
        if not self:
            return self.__class__.__name__ + "()"
        width = max(map(len, self.keys())) + 1
        with np.printoptions(threshold=20, edgeitems=3, precision=6):
            lines = []
            for k, v in self.items():
                text = repr(v).replace("\n", "\n" + " " * (width + 2))
                lines.append(f"{k.rjust(width)}: {text}")
        return "\n".join(lines)
