"""The cost of a set of models as one SIMD kernel: the parametric block's SX instructions, per model.

:class:`~toolkit.loop.parametric.ParametricCost` maps CasADi's C of one
model's cost over the (candidate, model) pairs. This module emits C of its
own from the same SX block (:meth:`ParametricLoop.block_function
<toolkit.loop.parametric.ParametricLoop.block_function>`, read instruction by
instruction by :func:`toolkit.codegen.kernel.emit_block`), as
:mod:`toolkit.codegen.kernel` does for one model, with the same three changes that
change no arithmetic:

* the lanes of a vector are candidates of **one** model: that model's ``P``
  is broadcast to every lane once, and its gathered elements' lags are
  run-time integers, so each lane reads its delayed inputs at the same
  offset and a read is one vector load (lanes over (candidate, model) pairs
  would need a gather per read, lags differing from lane to lane);
* the block is short (:data:`~toolkit.codegen.kernel.KERNEL_BLOCK` steps, at
  most the parametric loop's own block, so every gathered read still predates
  its block) and called in a loop;
* each input's two one-sided delay lines are linear buffers appended to in
  place, read at the constant offsets of the tapped elements and at ``offset
  - d`` for the gathered ones; a full buffer moves its last ``W_j`` samples
  back to its start.

The general block reads every coefficient some model of the set has. A
model whose delays are off the step grid has zeros where an on-grid one has
not (and the reverse), and equal coefficients where the on-grid one has
different ones (its output slope is the same from either side), so the kernel
also carries up to :data:`MAX_VARIANTS` blocks specialized to the set's
commonest patterns of zero and equal coefficients
(:func:`coefficient_patterns`); each model runs in the first that fits it.

Every operation is the SX instruction's IEEE operation in the same order,
compiled with ``-ffp-contract=off``, and the loop runs the CasADi chain's
padded number of steps, so every model's ``J`` is the same bits as
:class:`ParametricCost`'s CasADi cost (a specialized block leaves out only
products with a zero coefficient and repeats of one product: the same finite
bits, see :func:`_specialized`, and a blown-up response non-finite in both). A work
unit is one model and one vector of candidates; threads take contiguous
units as they free up (a counter in the kernel).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from .kernel import (KERNEL_BLOCK, PRELUDE, KernelLibrary, UnsupportedGraph, block_weights, buffer_layout,
                     call_block, check_emittable, emit_block, in_threads, size_functions, total_cost)

__all__ = ["ParametricKernel", "UnsupportedGraph", "parametric_kernel_source"]


#: At most this many specialized variants of the block (beside the general one), for the commonest patterns.
MAX_VARIANTS = 2


def coefficient_patterns(loop, params, limit: int = MAX_VARIANTS) -> list[tuple[tuple, tuple]]:
    """The commonest patterns of zero and of equal coefficients among the rows of ``params``.

    A row's pattern is the positions of its zero coefficients, and each
    nonzero coefficient equal to an earlier one with that earlier position
    (the lags are left out: the arithmetic does not read them). A Latin-hypercube
    set, for instance, has two: the nominal model (delays on the step grid) and
    the others, whose delays are off the grid, whose gathered elements do not
    read the on-grid slot and whose output slopes from either side are equal.

    Returns
    -------
    list of (tuple of int, tuple of (int, int))
        Up to ``limit`` patterns, commonest first (ties: the first model's), each
        ``(zeros, same)`` with ``same`` the ``(position, earlier equal position)``
        pairs; a pattern with neither is left out (the general block is that).
    """
    skip = set(loop.lag_positions)
    coef = [i for i in range(loop.n_params) if i not in skip]
    found: dict = {}
    for k, row in enumerate(np.asarray(params, dtype=float)):
        first, same = {}, []
        for i in coef:
            v = float(row[i])
            if v == 0.0:
                continue
            if v in first:
                same.append((i, first[v]))
            else:
                first[v] = i
        key = (tuple(i for i in coef if row[i] == 0.0), tuple(same))
        if key[0] or key[1]:
            found.setdefault(key, []).append(k)
    return sorted(found, key=lambda key: (-len(found[key]), found[key][0]))[:limit]


def _specialized(f: ca.Function, pattern) -> ca.Function:
    """``f`` with its ``P`` input's zeros and equal entries of ``pattern`` substituted, simplified, CSE'd.

    ``c * x`` with ``c = 0`` drops out of its sum and two products of equal
    coefficients with one input become one: for every finite response the
    same bits as ``f`` (adding a zero product changes at most the sign of a
    zero, which no later operation turns into another finite value), and a
    response that overflows still reaches J through the ISCO and ITSE sums.
    """
    zeros, same = pattern
    ins = f.sx_in()
    P = ins[2]
    rep = [P[i] for i in range(P.numel())]
    for i in zeros:
        rep[i] = ca.SX(0)
    for i, j in same:
        rep[i] = P[j]
    outs = ca.substitute(f.call(ins), [P], [ca.vertcat(*rep)])
    return ca.Function(f.name() + "_v", ins, [ca.densify(o) for o in outs], {"cse": True})


def parametric_kernel_source(loop, block: int = KERNEL_BLOCK, patterns=()) -> tuple[str, dict]:
    """C source of the set's kernel for the :class:`~toolkit.loop.parametric.ParametricLoop` ``loop``, and its layout.

    The source depends only on ``loop.structure`` and ``patterns`` (the
    numbers of the models are the ``P`` rows passed at run time), so every set
    of one structure and the same patterns shares the library.

    Parameters
    ----------
    loop : ParametricLoop
        The set.
    block : int
        Steps per kernel block (at most ``loop.L``).
    patterns : sequence
        Coefficient patterns (:func:`coefficient_patterns`): the kernel gets the
        general block and one specialized block per pattern, and runs each
        model in the variant its ``variants`` entry names (0 the general one).

    Returns
    -------
    (str, dict)
        The source, and ``block``, ``blocks``, ``tail`` (steps per kernel
        block, full blocks, the tail block's steps), ``weights`` (per block,
        the ``5 x length`` per-sample weights) and ``patterns`` (those emitted:
        a pattern whose block the emitter cannot write is dropped).

    Raises
    ------
    UnsupportedGraph
        The block uses an SX operation the emitter does not support.
    """
    frame, n = loop.frame, loop.n
    total = loop.n_blocks * loop.L
    Lk = max(1, min(int(block), loop.L))
    nb, tail, wts = block_weights(frame.weights, loop.L, loop.n_blocks, Lk)
    # delay line m = 2 j + (0 for u+, 1 for u-), the order of the block's u_new; each keeps W_j inputs
    Hm = [loop.window[j] for j in range(n) for _ in range(2)]
    line = {key: m for m, key in enumerate(frame.hist_layout)}   # (j, sign) -> m, in that order
    ns, NS, NG, NP = len(Hm), frame.n_state, 3 * n, loop.n_params
    lags = loop.lag_positions
    S, offs = buffer_layout(Hm, Lk)
    lines = list(PRELUDE)
    blocks = [("block", Lk)] + ([("tail", tail)] if tail else [])
    general = {length: loop.block_function(length) for _, length in blocks}
    kept = []
    for pattern in patterns:
        try:
            fs = {length: _specialized(general[length], pattern) for _, length in blocks}
            for fv in fs.values():
                check_emittable(fv)
        except UnsupportedGraph:
            continue
        kept.append((pattern, fs))
    variants = [general] + [fs for _, fs in kept]
    for (name, length), (v, fs) in ((b, vf) for vf in enumerate(variants) for b in blocks):
        name = f"{name}{v}"
        dl = loop.delayed_reads(length)

        def reads(i, nz, dl=dl):
            if i == 0:
                return f"s[{nz}]"
            if i == 1:
                j, sign, off, e = dl[nz]
                m = line[j, sign]
                return f"h{m}[{off}]" if e is None else f"h{m}[{off} - d{e}]"
            return {2: f"pv[{nz}]", 3: f"g[{nz}]", 4: f"bc(r[{nz}])", 5: f"bc(w[{nz}])"}[i]

        def writes(i, nz, length=length):
            if i == 0:
                return f"so[{nz}]"
            m, q = divmod(nz, length)
            return f"n{m}[{q}]"

        f = fs[length]
        lines.append(f"static void {name}(const V *restrict s, V *restrict so, V *const *hp, const V *restrict g, "
                     "const V *restrict pv, const long *restrict dg, const double *restrict r, "
                     "const double *restrict w) {")
        # h<m> and n<m> both point at the block's first step: reads at negative offsets (every
        # gathered lag exceeds the block), appends at 0 .. length - 1, hence two restrict pointers.
        lines += [f"  const V *restrict h{m} = hp[{m}] + {Hm[m]}; V *restrict n{m} = hp[{m}] + {Hm[m]};"
                  for m in range(ns)]
        lines += [f"  const long d{e} = dg[{e}];" for e in range(len(lags))]
        lines += emit_block(f, reads, writes)
        lines.append("}")

    def call(name, length, wexpr):
        return call_block(f"{name}(s, so, hp, g, pv, dg, r, {wexpr});", length, S, offs, Hm)

    params = ("const V *restrict, V *restrict, V *const *, const V *restrict, const V *restrict, "
              "const long *restrict, const double *restrict, const double *restrict")
    for name, _ in blocks:
        lines.append(f"static void (*const {name}s[])({params}) = "
                     f"{{{', '.join(f'{name}{v}' for v in range(len(variants)))}}};")

    lines += [
        *size_functions(offs),
        "/* m candidates (gains row-major, m x NG) on the K models of P (row-major, K x NP), in K * ceil(m / W)",
        "   work units (unit u: model u / ceil(m / W), one vector of candidates), each taken by the next free",
        "   thread from the counter *next (start it at 0; every thread calls this with its own work buffer);",
        "   var[k] the block variant of model k; s0 the initial state; wts the blocks' weight columns; J (m x K);",
        "   work: toolkit_kernel_work doubles */",
        "int toolkit_kernel(long m, long K, long *next, const int *var, const double *G, const double *Pm, "
        "const double *s0, const double *r, const double *wts, const double *wJ, double *J, double *work) {",
        "  V *buf = (V *) (((unsigned long) work + sizeof(V) - 1) & ~(unsigned long) (sizeof(V) - 1));",
        f"  V sa[{NS}], sb[{NS}], g[{NG}], pv[{max(1, NP)}]; V *hp[{ns}]; long dg[{max(1, len(lags))}];",
        "  long chunks = (m + W - 1) / W, units = K * chunks;",
        "  for (;;) {",
        "    long u = __atomic_fetch_add(next, 1, __ATOMIC_RELAXED);",
        "    if (u >= units) break;",
        "    long k = u / chunks, c0 = (u % chunks) * W;",
        f"    const double *P = Pm + k * {NP};",
        "    void (*const blk)(" + params + ") = blocks[var[k]];",
        *(["    void (*const tl)(" + params + ") = tails[var[k]];"] if tail else []),
        f"    for (int i = 0; i < {NP}; ++i) pv[i] = bc(P[i]);",
        *[f"    dg[{e}] = (long) P[{p}];" for e, p in enumerate(lags)],
        f"    for (int i = 0; i < {NG}; ++i) for (int l = 0; l < W; ++l) "
        f"g[i][l] = G[(c0 + l < m ? c0 + l : m - 1) * {NG} + i];",
        "    V *s = sa, *so = sb;",
        f"    for (int i = 0; i < {NS}; ++i) s[i] = bc(s0[i]);",
        *[f"    memset(buf + {offs[m]}, 0, {Hm[m]} * sizeof(V));" for m in range(ns)],
        "    long p = 0;",
        f"    for (long b = 0; b < {nb}; ++b) {{",
        *call("blk", Lk, f"wts + b * {5 * Lk}"),
        "    }",
        *(["    {", *call("tl", tail, f"wts + {nb * 5 * Lk}"), "    }"] if tail else []),
        "    for (int l = 0; l < W && c0 + l < m; ++l) {",
        *total_cost(frame, "s[{}][l]", "      "),
        "      J[(c0 + l) * K + k] = x;",
        "    }",
        "  }",
        "  return 0;",
        "}",
    ]
    assert nb * Lk + tail == total
    return "\n".join(lines) + "\n", {"block": Lk, "blocks": nb, "tail": tail, "weights": wts,
                                     "patterns": [pattern for pattern, _ in kept]}


class ParametricKernel(KernelLibrary):
    """The compiled kernel of a set: ``J`` of many gain vectors on every model, one library per structure.

    Parameters
    ----------
    loop : ParametricLoop
        The set's parametric loop.
    block : int
        Steps per kernel block (at most ``loop.L``; the result does not depend on it).
    cache : path, optional
        The compile cache (default :func:`toolkit.codegen.compile.cache_dir`).
    compiler : str, optional
        The C compiler (default :func:`toolkit.codegen.compile.find_compiler`).

    Raises
    ------
    UnsupportedGraph
        The block uses an SX operation the kernel does not emit.
    RuntimeError
        No C compiler, or compiling failed (after a :class:`~toolkit.codegen.compile.CompilerWarning`).
    """

    def __init__(self, loop, block: int = KERNEL_BLOCK, *, cache=None, compiler=None):
        self.loop = loop
        src, self.layout = parametric_kernel_source(loop, block, coefficient_patterns(loop, loop.params))
        super().__init__(src, "the set's cost", cache, compiler, n_args=12, longs=(0, 1))

    def variants(self, P) -> np.ndarray:
        """The block variant each row of ``P`` runs in: the first pattern it fits, else 0 (the general block)."""
        P = np.asarray(P, dtype=float)
        var = np.zeros(P.shape[0], dtype=np.intc)
        for v, (zeros, same) in enumerate(self.layout["patterns"], 1):
            fits = np.all(P[:, list(zeros)] == 0.0, axis=1)
            if same:
                a, b = (list(c) for c in zip(*same))
                fits &= np.all(P[:, a] == P[:, b], axis=1)
            var[(var == 0) & fits] = v
        return var

    def __call__(self, G, P, r, wJ, *, workers: int = 1) -> np.ndarray:
        """``J`` of each row of ``G`` on each model of ``P``.

        Parameters
        ----------
        G : array_like, shape (m, 3n)
            Gain vectors (finite).
        P : array_like, shape (K, p)
            Parameter rows, :attr:`ParametricLoop.params` of a set of this structure.
        r : array_like, shape (n,)
            Set-points.
        wJ : array_like, shape (2,)
            ``(w1, w2)``.
        workers : int
            Threads; each takes a contiguous share of the (model, vector of candidates) units.

        Returns
        -------
        ndarray, shape (m, K)
            Raw values: non-finite where a response blew up.
        """
        G = np.ascontiguousarray(G, dtype=float)
        P = np.ascontiguousarray(P, dtype=float)
        m, K = G.shape[0], P.shape[0]
        if G.ndim != 2 or G.shape[1] != 3 * self.loop.n or P.ndim != 2 or P.shape[1] != self.loop.n_params:
            raise ValueError(f"expected gains (m, {3 * self.loop.n}) and parameters (K, {self.loop.n_params}), "
                             f"got {G.shape} and {P.shape}")
        r = np.ascontiguousarray(r, dtype=float)
        wJ = np.ascontiguousarray(wJ, dtype=float)
        s0 = self._initial_state(self.loop.frame, r)
        wts = self.layout["weights"]
        J = np.empty((m, K))
        if m == 0 or K == 0:
            return J
        units = K * -(-m // self.lanes)
        nt = max(1, min(int(workers), units))
        counter = np.zeros(1, dtype=np.int64)  # the next unit to take, shared by the threads
        var = self.variants(P)

        def run(a, b):
            self._fn(m, K, counter.ctypes.data, var.ctypes.data, G.ctypes.data, P.ctypes.data, s0.ctypes.data, r.ctypes.data,
                     wts.ctypes.data, wJ.ctypes.data, J.ctypes.data, self._buffer().ctypes.data)

        # each thread takes units as it frees up: a thread slowed by other load takes fewer
        in_threads(nt, nt, run)
        return J
