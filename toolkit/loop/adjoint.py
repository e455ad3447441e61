"""The cost's gradient as C of the toolkit's own: the block and its SX adjoint, in a loop over the blocks.

:meth:`SampledLoop.gradient_function` is an MX chain of ``n_blocks`` block calls
and, in reverse, as many calls of the block's adjoint (``block.reverse(1)``, an
SX function), with the delay-line history copied between them. CasADi's C for
it is one unrolled function of all those calls and copies, and gcc's time on
it grows to tens of seconds at 10,000 steps. This module emits the same two SX
functions (in pieces that gcc compiles in linear time, :func:`emit_chunked`)
and calls them from a loop, with each delay line a linear buffer (no copies)
and its adjoint accumulated in place. The arithmetic is the MX chain's, in its
order:

* forward: the blocks as in the cost, every block's state kept;
* the last state's adjoint: ``w1`` on the ITSE and ``w2`` on the ISCO entries;
* for ``b`` from the last block to the first: the adjoint of the block's new
  inputs is ``0 + A`` (``A`` the adjoint accumulated so far at those samples),
  the block's adjoint call gives the adjoints of its state, history and gains;
  each history sample's adjoint becomes ``(0 + A) + (the block's)``, and the
  gains' adjoint is the sum of the blocks' in this order, last block first.

Each addition is the one CasADi's MX reverse sweep makes (two terms at a
time, so the order within each is immaterial), so ``J`` and the gradient are
CasADi's, bit for bit (up to the sign of an exact zero).
"""

from __future__ import annotations

import ctypes
import threading

import casadi as ca
import numpy as np

from .compile import GRADIENT_CFLAGS, UNIT_SEPARATOR, build_library
from .graph import SampledLoop
from .kernel import emit_chunked, streams, total_cost

__all__ = ["GradientKernel"]

#: Longest block of the gradient's forward pass (a divisor of the chain's block length).
FORWARD_BLOCK = 10
#: Translation units of the adjoint's pieces, compiled in parallel (besides the one of the rest).
UNITS = 2


def gradient_source(loop: SampledLoop) -> tuple[str, np.ndarray]:
    """C source of ``int toolkit_grad(g, r, wJ, s0, wts, wf, J, grad)`` for ``loop``, and ``wf``.

    The adjoint runs ``loop``'s own blocks (``wts``: their weight columns); the
    forward pass shorter ones (``wf``: theirs).
    """
    n, L, nb = loop.n, loop.L, loop.n_blocks
    blk = loop._block
    adj = blk.reverse(1)
    Hm, stream = streams(loop)
    ns, NS, NG = len(Hm), loop.n_state, 3 * n
    length = [h + nb * L for h in Hm]
    offs = np.concatenate([[0], np.cumsum(length)]).astype(int)
    lay = loop.state_layout
    it, isc = lay["itse"], lay["isco"]

    def hist(m, off):
        return f"hp[{m}][{off}]"

    def reads_fwd(i, nz):
        if i == 0:
            return f"s[{nz}]"
        if i == 1:
            return hist(*stream[nz])
        return ("g", "r", "w")[i - 2] + f"[{nz}]"

    # The forward pass needs the state only at the chain's block boundaries: it runs a short block
    # (d steps, d dividing L) whose values are the same bits, in a fraction of the code.
    d = max(k for k in range(1, min(L, FORWARD_BLOCK) + 1) if L % k == 0)
    short = SampledLoop(loop.plant, loop.h, loop.horizon, loop.derivative_filter, block=d)
    short.__dict__["elements"] = loop.elements

    def writes_fwd(i, nz):
        if i == 0:
            return f"so[{nz}]"
        m, q = divmod(nz, d)
        return f"hp[{m}][{Hm[m] + q}]"


    def reads_adj(i, nz):
        if i <= 4:
            return reads_fwd(i, nz)
        if i == 7:
            return f"as[{nz}]"
        if i == 8:  # the adjoint of a new input: 0 + what the later blocks accumulated there
            m, q = divmod(nz, L)
            return f"(0.0 + ap[{m}][{Hm[m] + q}])"
        raise ValueError(f"the adjoint block reads input {i}")

    def writes_adj(i, nz):
        if i == 0:
            return f"aso[{nz}]"
        if i == 1:  # a history sample's adjoint: (0 + accumulated) + this block's, in place
            m, off = stream[nz]
            return f"ah[{m}][{off}]"
        return f"ag[{nz}]" if i == 2 else ""

    P = ("const double *restrict s, double *restrict so, double *const *restrict hp, const double *restrict g, "
         "const double *restrict r, const double *restrict w")
    A = "s, so, hp, g, r, w"
    PA = (P + ", const double *restrict as, double *const *restrict ap, double *restrict aso, "
          "double *const *restrict ah, double *restrict ag")
    AA = A + ", as, ap, aso, ah, ag"
    fp, fpieces, fdriver = emit_chunked(short.block_function(), "fwd", P, A, reads_fwd, writes_fwd)
    rp, rpieces, rdriver = emit_chunked(adj, "rev", PA, AA, reads_adj, writes_adj)
    header = ["#include <stdlib.h>", "#include <string.h>", "typedef double V;", "#define bc(x) (x)", *fp, *rp]
    # The adjoint's pieces go to UNITS translation units that gcc compiles in parallel.
    units = [[] for _ in range(min(UNITS, len(rpieces)))]
    for i, piece in enumerate(rpieces):
        units[i * len(units) // len(rpieces)] += piece
    lines = [line for piece in fpieces for line in piece] + fdriver + rdriver
    lines += [
        "/* J and dJ/dgains; s0 the initial state; wts the blocks' weight columns (n_blocks x 5L). 0 on success */",
        "int toolkit_grad(const double *g, const double *r, const double *wJ, const double *s0, const double *wts, "
        "const double *wf, double *J, double *grad) {",
        f"  double *mem = calloc({2 * offs[-1] + (nb + 1) * NS + 2 * NS + NG + sum(Hm)}, sizeof(double));",
        "  if (!mem) return 1;",
        f"  double *U = mem, *A = mem + {offs[-1]}, *S = mem + {2 * offs[-1]};",
        f"  double *as = S + {(nb + 1) * NS}, *aso = as + {NS}, *ag = aso + {NS}, *tmp = ag + {NG};",
        f"  double *hp[{ns}], *ap[{ns}], *ah[{ns}], acc[{NG}];",
        *[f"  ah[{m}] = tmp + {sum(Hm[:m])};" for m in range(ns)],
        f"  double cur[{NS}], nxt[{NS}];",
        f"  memcpy(cur, s0, {NS} * sizeof(double));",
        f"  for (long b = 0; b < {nb * L // d}; ++b) {{",
        f"    if (b % {L // d} == 0) memcpy(S + (b / {L // d}) * {NS}, cur, {NS} * sizeof(double));",
        *[f"    hp[{m}] = U + {offs[m]} + b * {d};" for m in range(ns)],
        f"    fwd(cur, nxt, hp, g, r, wf + b * {5 * d});",
        f"    memcpy(cur, nxt, {NS} * sizeof(double));",
        "  }",
        f"  memcpy(S + {nb * NS}, cur, {NS} * sizeof(double));",
        f"  const double *sN = S + {nb * NS};",
        *total_cost(loop, "sN[{}]", "  "),
        "  *J = x;",
        # the seed of the last state: 0 + (0 + w * 1) on the ITSE and ISCO entries, 0 elsewhere
        f"  for (int i = 0; i < {n}; ++i) {{ as[{it.start} + i] = 0.0 + (0.0 + wJ[0] * 1.0); "
        f"as[{isc.start} + i] = 0.0 + (0.0 + wJ[1] * 1.0); }}",
        f"  for (long b = {nb - 1}; b >= 0; --b) {{",
        *[f"    hp[{m}] = U + {offs[m]} + b * {L}; ap[{m}] = A + {offs[m]} + b * {L};" for m in range(ns)],
        f"    memset(tmp, 0, {sum(Hm)} * sizeof(double));",
        f"    rev(S + b * {NS}, S + (b + 1) * {NS}, hp, g, r, wts + b * {5 * L}, as, ap, aso, ah, ag);",
        # each history sample's adjoint: (0 + what the later blocks gave it) + this block's
        *[f"    for (int k = 0; k < {Hm[m]}; ++k) ap[{m}][k] = (0.0 + ap[{m}][k]) + ah[{m}][k];" for m in range(ns)],
        f"    if (b == {nb - 1}) memcpy(acc, ag, {NG} * sizeof(double));",
        f"    else for (int k = 0; k < {NG}; ++k) acc[k] = acc[k] + ag[k];",
        f"    memcpy(as, aso, {NS} * sizeof(double));",
        "  }",
        f"  memcpy(grad, acc, {NG} * sizeof(double));",
        "  free(mem);",
        "  return 0;",
        "}",
    ]
    steps = np.asarray(loop.weights).reshape(5, L, nb).transpose(0, 2, 1).reshape(5, nb * L)
    wf = steps.reshape(5, nb * L // d, d).transpose(1, 0, 2).ravel()
    src = "\n".join(header) + "\n" + UNIT_SEPARATOR + "\n".join(lines) + "\n"
    for unit in units:
        src += UNIT_SEPARATOR + "\n".join(unit) + "\n"
    return src, np.ascontiguousarray(wf)


class GradientKernel:
    """The compiled gradient of ``loop``'s cost: ``(J, dJ/dgains)``, CasADi's values.

    Parameters
    ----------
    loop : SampledLoop
        The sampled closed loop.
    cache : path, optional
        The compile cache (default :func:`toolkit.loop.compile.cache_dir`).
    compiler : str, optional
        The C compiler (default :func:`toolkit.loop.compile.find_compiler`).

    Raises
    ------
    UnsupportedGraph
        An SX operation the emitter does not know.
    RuntimeError
        No C compiler, or compiling failed (after a :class:`CompilerWarning`).
    """

    def __init__(self, loop: SampledLoop, *, cache=None, compiler=None):
        self.loop = loop
        src, self._wf = gradient_source(loop)
        lib, self.how = build_library(src, GRADIENT_CFLAGS, cache=cache, compiler=compiler, what="the gradient")
        if lib is None:
            raise RuntimeError("the gradient could not be compiled")
        self._lib = ctypes.CDLL(str(lib))
        vp = ctypes.c_void_p
        self._fn = self._lib.toolkit_grad
        self._fn.argtypes = [vp] * 8
        self._fn.restype = ctypes.c_int
        self._wts = np.ascontiguousarray(np.asarray(loop.weights).T)
        self._lock = threading.Lock()

    def __call__(self, g, r, wJ) -> tuple[float, np.ndarray]:
        """``(J, dJ/dgains)`` at gains ``g`` for set-points ``r`` and weights ``wJ`` (raw, possibly non-finite).

        Parameters
        ----------
        g : array_like, shape (3n,)
            Gains.
        r : array_like, shape (n,)
            Set-points.
        wJ : array_like, shape (2,)
            ``(w1, w2)``.

        Returns
        -------
        (float, ndarray)
        """
        g = np.ascontiguousarray(g, dtype=float)
        r = np.ascontiguousarray(r, dtype=float)
        wJ = np.ascontiguousarray(wJ, dtype=float)
        s0 = np.ascontiguousarray(np.array(self.loop.initial_state(ca.DM(r))).ravel())
        J = np.zeros(1)
        grad = np.zeros(g.size)
        if self._fn(g.ctypes.data, r.ctypes.data, wJ.ctypes.data, s0.ctypes.data, self._wts.ctypes.data,
                    self._wf.ctypes.data, J.ctypes.data, grad.ctypes.data):
            raise MemoryError("the gradient's buffers could not be allocated")
        return float(J[0]), grad
