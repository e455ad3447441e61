"""Sets of plant models around a nominal one: what a robust controller is tuned and validated on.

A :class:`ModelSet` holds the nominal plant and perturbed copies of it, built
in one of three ways:

- :meth:`ModelSet.box` ``(sample="corners")``: the corners of a box of
  multiplicative perturbations (all of them, or ``n`` distinct ones drawn at
  random);
- :meth:`ModelSet.box` ``(sample="lhs")``: a seeded Latin-hypercube sample of
  that box;
- :meth:`ModelSet.from_plants`: an explicit list (models identified at several
  operating points, plant files).

Perturbations
-------------
Each nonzero element ``(i, j)`` of the plant has up to three parameters,
each multiplied by its own factor ``1 + size_kind * xi``, ``xi`` in
``[-1, 1]``:

``"gain"``
    the element's gain (its steady-state gain scales with it);
``"delay"``
    its dead time (only elements with a nonzero delay have one: a delay-free
    path stays delay-free);
``"lag"``
    every time constant of the element at once (lags and leads: ``G(s)`` becomes
    ``G(f s)`` without the delay, so the steady-state gain is unchanged; only
    elements with dynamics have one).

Excluded models
---------------
A decentralized controller with integral action in every loop that
stabilizes the nominal plant leaves ``F(sigma) = det(I + G C)(sigma)`` with the
sign of ``det G(0) det K_I`` near ``sigma = 0+`` and ``+1`` at ``+inf`` on the
real axis. A model whose ``det G(0)`` (of the nominal pairing) has the other
sign than the nominal's therefore has a real right-half-plane closed-loop
pole whatever the controller; so has one whose Niederlinski index changed
sign (Niederlinski's condition for the pairing). Such models are *not
stabilizable* by any controller that also stabilizes the nominal plant: they
are left out of the set (``excluded``, with the reason), and counted.
"""

from __future__ import annotations

import itertools
import math
import numbers
from dataclasses import dataclass

import numpy as np

from .model import Element, Plant, PlantError
from .registry import load_plant

__all__ = ["ModelSet", "Excluded", "PERTURB_KINDS", "SAMPLES", "MAX_CORNERS", "MAX_MODELS", "box_parameters",
           "perturbed", "lhs", "random_corners", "parameter_key", "drawn_index"]

#: What a box may perturb (module notes, "Perturbations").
PERTURB_KINDS = ("gain", "delay", "lag")
#: How :meth:`ModelSet.box` draws models from the box.
SAMPLES = ("corners", "lhs")
#: Most corners :meth:`ModelSet.box` enumerates; beyond it ask for ``n`` corners at random.
MAX_CORNERS = 4096
#: Most models in a set (every model is one cost evaluation per candidate).
MAX_MODELS = 10_000


@dataclass(frozen=True)
class Excluded:
    """A model left out of a set: the plant, its perturbation factors (or None) and why."""

    plant: Plant
    factors: dict | None
    reason: str


def _sign(v: float) -> int:
    return 0 if v == 0 or not math.isfinite(v) else (1 if v > 0 else -1)


def _steady_state_signs(plant: Plant, pairing) -> tuple[int, int]:
    """``(sign det G(0), sign NI)`` of the paired plant (0 where undefined)."""
    K = plant.paired(pairing).dcgain()
    det = float(np.linalg.det(K))
    d = float(np.prod(np.diag(K)))
    return _sign(det), (_sign(det / d) if d != 0 else 0)


def _check_sizes(size, perturb) -> dict:
    """``{kind: relative size}`` for the perturbed kinds, or a one-line ValueError."""
    if isinstance(perturb, str):
        perturb = [p.strip() for p in perturb.split(",") if p.strip()]
    kinds = list(dict.fromkeys(perturb))
    if not kinds:
        raise ValueError(f"perturb must name at least one of {', '.join(PERTURB_KINDS)}")
    bad = [k for k in kinds if k not in PERTURB_KINDS]
    if bad:
        raise ValueError(f"unknown perturbation {bad[0]!r}; choose from {', '.join(PERTURB_KINDS)}")
    if isinstance(size, dict):
        missing = [k for k in kinds if k not in size]
        if missing:
            raise ValueError(f"size gives no relative size for {missing[0]!r}")
        sizes = {k: size[k] for k in kinds}
    else:
        sizes = {k: size for k in kinds}
    for k, v in sizes.items():
        if isinstance(v, bool) or not isinstance(v, numbers.Real) or not math.isfinite(v) or not 0 < v < 1:
            raise ValueError(f"relative size of {k!r} must be a number in (0, 1), got {v!r}")
        sizes[k] = float(v)
    return sizes


def box_parameters(plant: Plant, kinds) -> list[tuple[int, int, str]]:
    """The perturbable ``(i, j, kind)`` of ``plant`` (plant indices, before pairing), in a fixed order."""
    out = []
    for i, row in enumerate(plant.elements):
        for j, el in enumerate(row):
            if el.is_zero:
                continue
            for kind in PERTURB_KINDS:
                if kind not in kinds:
                    continue
                if kind == "delay" and el.delay == 0:
                    continue
                if kind == "lag" and len(el.den) == 1 and len(el.num) == 1:
                    continue
                out.append((i, j, kind))
    return out


def parameter_key(par: tuple[int, int, str]) -> str:
    """``(i, j, kind)`` as the records write it: ``"i,j,kind"`` with 1-based plant indices."""
    i, j, kind = par
    return f"{i + 1},{j + 1},{kind}"


def _time_scaled(poly, f: float) -> tuple:
    """Coefficients of ``p(f s)`` (descending powers)."""
    p = np.asarray(poly, dtype=float)
    k = np.arange(p.size - 1, -1, -1)
    return tuple((p * f ** k).tolist())


def perturbed(plant: Plant, factors: dict, name: str | None = None) -> Plant:
    """``plant`` with each ``factors[(i, j, kind)]`` applied (module notes, "Perturbations").

    Parameters
    ----------
    plant : Plant
        The nominal plant.
    factors : dict
        ``(i, j, "gain" | "delay" | "lag") -> factor`` (positive); missing entries are 1.
    name : str, optional
        Name of the result (default the plant's name with ``" (perturbed)"``).

    Returns
    -------
    Plant
        Same shape, names, horizon and time unit; no catalogue key.
    """
    rows = []
    for i, row in enumerate(plant.elements):
        new = []
        for j, el in enumerate(row):
            fg, fd, fl = (float(factors.get((i, j, k), 1.0)) for k in PERTURB_KINDS)
            if fg == fd == fl == 1.0 or el.is_zero:
                new.append(el)
                continue
            num, den = (el.num, el.den) if fl == 1.0 else (_time_scaled(el.num, fl), _time_scaled(el.den, fl))
            new.append(Element(el.gain * fg, num, den, el.delay * fd))
        rows.append(tuple(new))
    return Plant(tuple(rows), name=name or plant.name + " (perturbed)", horizon=plant.horizon,
                 time_unit=plant.time_unit, key="", reference=plant.reference,
                 inputs=plant.inputs, outputs=plant.outputs)


def _count(n, what: str, low: int = 1) -> int:
    if isinstance(n, bool) or not isinstance(n, numbers.Integral) or not low <= n <= MAX_MODELS:
        raise ValueError(f"{what} must be an integer in {low}..{MAX_MODELS}, got {n!r}")
    return int(n)


def _seed(seed) -> int:
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    return int(seed)


def lhs(rng: np.random.Generator, n: int, d: int) -> np.ndarray:
    """A Latin-hypercube sample of ``n`` points in ``[-1, 1]^d``: one point in each of ``n`` strata per axis."""
    u = np.empty((n, d))
    for c in range(d):
        u[:, c] = (rng.permutation(n) + rng.random(n)) / n
    return 2.0 * u - 1.0


def _corners(rng, p: int, n: int | None) -> np.ndarray:
    total = 2 ** p
    if n is None or n >= total:
        if total > MAX_CORNERS:
            raise ValueError(f"{total} corners for {p} parameters is more than MAX_CORNERS = {MAX_CORNERS}; "
                             f"ask for n corners at random (corners:N) or a Latin-hypercube sample (lhs:N)")
        return np.array(list(itertools.product((-1.0, 1.0), repeat=p))).reshape(-1, p)
    return random_corners(rng, p, n)


def random_corners(rng: np.random.Generator, p: int, n: int) -> np.ndarray:
    """``n`` distinct corners of ``[-1, 1]^p`` (``n < 2**p``), each sign a fair coin of ``rng``, shape ``(n, p)``."""
    seen, rows = set(), []
    while len(rows) < n:
        s = tuple(int(v) for v in rng.choice((-1, 1), size=p))
        if s not in seen:
            seen.add(s)
            rows.append(s)
    return np.array(rows, dtype=float).reshape(n, p)


class ModelSet:
    """The nominal plant and a set of models around it (module notes).

    Build one with :meth:`box` (corners or a Latin-hypercube sample of
    multiplicative perturbations) or :meth:`from_plants` (an explicit list);
    the constructor takes the same arguments as :meth:`from_plants`.

    Parameters
    ----------
    nominal : Plant or str
        The nominal plant (anything :func:`toolkit.load_plant` takes).
    plants : sequence of Plant or str
        The other models, same shape as ``nominal``.
    pairing : sequence of int, optional
        The loops' pairing (as :class:`toolkit.Problem`'s); models whose
        ``det G(0)`` or Niederlinski index of this pairing has another sign than
        the nominal's are excluded.

    Attributes
    ----------
    nominal : Plant
        Always ``plants[0]``.
    plants : tuple of Plant
        The models tuned on: the nominal first, then the kept models in order.
    factors : tuple of (dict or None)
        Per kept model, its perturbation ``(i, j, kind) -> factor`` (``{}`` for the
        nominal, None for a model given explicitly).
    excluded : tuple of Excluded
        The models left out, each with the reason (module notes, "Excluded models").
    kind : {"corners", "lhs", "list"}
        How the set was built.
    sizes : dict
        ``{kind: relative size}`` of a box (empty for a list).
    seed : int or None
        The seed of a sampled box.
    added : tuple of dict
        Models added from other draws by :meth:`extended` (empty otherwise): per model its
        ``index`` here, ``source`` (the draw's kind and seed), ``drawn_index`` (1-based, in
        that draw) and ``label``.
    seeds : tuple of int
        Every seed whose draw shaped the set: its own (if any) and those of the draws
        :meth:`extended` took models from or checked it against (a validation sample must use
        none of them, :func:`toolkit.validate_robust`).
    """

    def __init__(self, nominal, plants=(), *, pairing=None):
        nominal = load_plant(nominal)
        models = [load_plant(p) for p in plants]
        self._build(nominal, models, [None] * len(models), pairing=pairing, kind="list", sizes={}, seed=None)

    # ------------------------------------------------------------------ construction
    def _build(self, nominal, models, factors, *, pairing, kind, sizes, seed, requested=None):
        self.pairing = None if pairing is None else tuple(int(p) for p in pairing)
        nominal.paired(self.pairing)  # a bad pairing fails here, in one line
        ref = _steady_state_signs(nominal, self.pairing)
        kept, kept_f, out = [nominal], [{}], []
        for m, (plant, fac) in enumerate(zip(models, factors)):
            if plant.shape != nominal.shape:
                raise PlantError(f"model {m + 1} ({plant.name!r}) is {plant.shape[0]}x{plant.shape[1]}, "
                                 f"the nominal plant {nominal.shape[0]}x{nominal.shape[1]}")
            det, ni = _steady_state_signs(plant, self.pairing)
            if det != ref[0]:
                out.append(Excluded(plant, fac, "det G(0) changes sign"))
            elif ni != ref[1]:
                out.append(Excluded(plant, fac, "Niederlinski index changes sign"))
            else:
                kept.append(plant)
                kept_f.append(fac)
        self.nominal = nominal
        self.plants = tuple(kept)
        self.factors = tuple(kept_f)
        self.excluded = tuple(out)
        self.kind = kind
        self.sizes = dict(sizes)
        self.seed = seed
        self.requested = len(models) if requested is None else requested
        self.added = ()
        self.seeds = () if seed is None else (int(seed),)

    @classmethod
    def from_plants(cls, nominal, plants, *, pairing=None) -> "ModelSet":
        """A set of explicitly given models (the nominal one is added first).

        Parameters
        ----------
        nominal : Plant or str
            The nominal plant.
        plants : sequence of Plant or str
            The other models (catalogue names, plant files or :class:`Plant`), same shape.
        pairing : sequence of int, optional
            The loops' pairing.

        Returns
        -------
        ModelSet
        """
        return cls(nominal, plants, pairing=pairing)

    @classmethod
    def box(cls, nominal, size=0.2, perturb=("gain", "delay"), *, sample: str = "corners",
            n: int | None = None, seed: int = 0, pairing=None) -> "ModelSet":
        """Models from the box of multiplicative perturbations around ``nominal``.

        Parameters
        ----------
        nominal : Plant or str
            The nominal plant.
        size : float or dict
            Relative size ``r`` in (0, 1): every perturbed parameter ranges over
            ``[1 - r, 1 + r]`` times its nominal value; a dict gives one per kind.
        perturb : sequence of str or str
            Which of :data:`PERTURB_KINDS` to perturb (``"gain,delay"`` works too).
        sample : {"corners", "lhs"}
            ``"corners"``: every corner of the box (refused beyond
            :data:`MAX_CORNERS`), or ``n`` distinct corners at random;
            ``"lhs"``: a Latin-hypercube sample of ``n`` points of the box.
        n : int, optional
            Number of models drawn (required for ``"lhs"``; ``None`` for all corners).
        seed : int
            Seed of ``numpy.random.default_rng`` for the draw: same seed, same set.
        pairing : sequence of int, optional
            The loops' pairing.

        Returns
        -------
        ModelSet
            Its :attr:`plants` are the nominal plant and the stabilizable drawn
            models; :attr:`excluded` the others.

        Raises
        ------
        ValueError
            Unknown kind or sample, a size outside (0, 1), a bad ``n`` or ``seed``,
            too many corners, or a plant with nothing to perturb.
        """
        nominal = load_plant(nominal)
        sizes = _check_sizes(size, perturb)
        if sample not in SAMPLES:
            raise ValueError(f"sample must be one of {', '.join(SAMPLES)}, got {sample!r}")
        seed = _seed(seed)
        if n is not None:
            n = _count(n, "n")
        elif sample == "lhs":
            raise ValueError("a Latin-hypercube sample needs its size n")
        params = box_parameters(nominal, sizes)
        if not params:
            raise ValueError(f"plant {nominal.name!r} has no {'/'.join(sizes)} parameter to perturb")
        rng = np.random.default_rng(seed)
        xi = _corners(rng, len(params), n) if sample == "corners" else lhs(rng, n, len(params))
        factors = [{par: 1.0 + sizes[par[2]] * float(v) for par, v in zip(params, row)} for row in xi]
        label = nominal.key or nominal.name
        models = [perturbed(nominal, f, name=f"{label} model {m + 1}") for m, f in enumerate(factors)]
        out = cls.__new__(cls)
        out._build(nominal, models, factors, pairing=pairing, kind=sample, sizes=sizes,
                   seed=seed if (sample == "lhs" or n is not None) else None)
        out.parameters = params
        return out

    def extended(self, other: "ModelSet", indices=()) -> "ModelSet":
        """This set with models ``indices`` of ``other`` appended (the refinement of a tuning set).

        Parameters
        ----------
        other : ModelSet
            A set around the same nominal plant and pairing (e.g. a search sample of the same
            box); its models were already screened for stabilizability.
        indices : sequence of int
            Model indices in ``other`` (1 .. ``len(other) - 1``; 0, its nominal, is already
            here), in the order they are appended. Empty: the same models, with ``other``'s
            seed recorded in :attr:`seeds` (a draw the set was checked against).

        Returns
        -------
        ModelSet
            Same ``kind``, ``sizes``, ``seed``, ``excluded`` and ``requested`` as this set (the
            original draw), the added models last with their factors; :attr:`added` and
            :attr:`seeds` extended.

        Raises
        ------
        ValueError
            Another nominal plant or pairing, or an index outside ``1 .. len(other) - 1``.
        """
        if other.nominal != self.nominal or other.pairing != self.pairing:
            raise ValueError("extended: the other set is around another nominal plant or pairing")
        picks = [int(k) for k in indices]
        bad = [k for k in picks if not 1 <= k < len(other)]
        if bad:
            raise ValueError(f"extended: model index {bad[0]} is outside 1..{len(other) - 1}")
        out = ModelSet.__new__(ModelSet)
        out.__dict__.update(self.__dict__)
        out.plants = self.plants + tuple(other.plants[k] for k in picks)
        out.factors = self.factors + tuple(other.factors[k] for k in picks)
        source = {"kind": other.kind, "seed": other.seed}
        out.added = self.added + tuple(
            {"index": len(self) + m, "source": dict(source), "drawn_index": drawn_index(other.plants[k].name, k),
             "label": other.model_label(k)} for m, k in enumerate(picks))
        out.seeds = self.seeds + tuple(s for s in other.seeds if s not in self.seeds)
        if not self.parameters:
            out.parameters = other.parameters
        return out

    # ------------------------------------------------------------------ access
    parameters: list = []

    def __len__(self) -> int:
        return len(self.plants)

    def __iter__(self):
        return iter(self.plants)

    def __getitem__(self, k: int) -> Plant:
        return self.plants[k]

    def __repr__(self):
        how = self.kind if self.kind == "list" else (
            f"{self.kind} of +-{'/'.join(f'{100 * v:g}%' for v in self.sizes.values())} "
            f"{','.join(self.sizes)}")
        return (f"ModelSet({self.nominal.key or self.nominal.name!r}, {len(self)} models, {how}, "
                f"{len(self.excluded)} excluded)")

    def describe(self) -> dict:
        """What a study record stores about the set (JSON-ready).

        Returns
        -------
        dict
            ``kind``, ``sizes``, ``seed``, ``drawn`` (models drawn or given),
            ``size`` (models kept, the nominal included), ``excluded`` (count),
            ``excluded_reasons`` (reason -> count), ``parameters`` (``"i,j,kind"``,
            1-based plant indices; empty for a list); after :meth:`extended` also ``added``
            (:attr:`added`) and ``seeds`` (:attr:`seeds`).
        """
        reasons = {}
        for e in self.excluded:
            reasons[e.reason] = reasons.get(e.reason, 0) + 1
        d = {"kind": self.kind, "sizes": dict(self.sizes), "seed": self.seed, "drawn": int(self.requested),
                "size": len(self), "excluded": len(self.excluded), "excluded_reasons": reasons,
                "parameters": [parameter_key(par) for par in self.parameters]}
        if self.added or len(self.seeds) > (self.seed is not None):
            d.update(added=[dict(a) for a in self.added], seeds=list(self.seeds))
        return d

    def model_label(self, k: int) -> str:
        """A short description of model ``k``: ``"nominal"``, its largest factors, or its name."""
        if k == 0:
            return "nominal"
        f = self.factors[k]
        if not f:
            return self.plants[k].name
        parts = [f"{kind}({i + 1},{j + 1}) x{v:.3g}" for (i, j, kind), v in
                 sorted(f.items(), key=lambda kv: -abs(kv[1] - 1.0))[:3]]
        return ", ".join(parts)


def drawn_index(name: str, default: int) -> int:
    """1-based index of a drawn model in its draw: :meth:`ModelSet.box` names it ``"<plant> model <m>"``."""
    tail = name.rsplit(" ", 1)[-1]
    return int(tail) if tail.isdigit() else default
