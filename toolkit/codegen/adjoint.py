"""The cost's gradient without CasADi's C: the block's SX adjoint as a program, in a loop over the blocks.

:meth:`toolkit.loop.graph.SampledLoop.gradient_function` is an MX chain of ``n_blocks`` block calls
and, in reverse, as many calls of the block's adjoint (``block.reverse(1)``, an
SX function), with the delay-line history copied between them. CasADi's C for
it is one unrolled function of all those calls and copies, and gcc's time on
it grows to tens of seconds at 10,000 steps; even the adjoint block alone, as
C (tens of thousands of instructions), keeps gcc busy for seconds at ``-O0``
on the 4x4 plants (docs/design.md, "Speed of the compiled cost", has the measurements). So this
module runs the same two SX functions from a loop, with
each delay line a linear buffer (no copies) and its adjoint accumulated in
place:

* the forward pass as C (:func:`emit_chunked`) of a short block of at most
  :data:`FORWARD_BLOCK` steps, which gcc compiles in a fraction of a second;
* the adjoint block as data: one row ``(op, out, a, b)`` per SX instruction
  (:func:`adjoint_program`, reading the block through the code generator's one
  walk, :func:`toolkit.codegen.sx.instructions`), run by one small interpreter
  (:data:`ADJOINT_SOURCE`, its arithmetic from the same table as the emitted
  C) that is the same C for every plant and is compiled once per machine.

The arithmetic is the MX chain's, in its order:

* forward: the blocks as in the cost, every block's state kept;
* the last state's adjoint: ``w1`` on the ITSE and ``w2`` on the ISCO entries;
* for ``b`` from the last block to the first: the adjoint of the block's new
  inputs is ``0 + A`` (``A`` the adjoint accumulated so far at those samples),
  the block's adjoint call gives the adjoints of its state, history and gains;
  each history sample's adjoint becomes ``(0 + A) + (the block's)``, and the
  gains' adjoint is the sum of the blocks' in this order, last block first.

Each addition is the one CasADi's MX reverse sweep makes (two terms at a
time, so the order within each is immaterial), and the interpreter runs each
SX instruction as the IEEE operation the emitted C would, on the same work
slots in the same order, so ``J`` and the gradient are CasADi's, bit for bit
(up to the sign of an exact zero).
"""

from __future__ import annotations

import ctypes
import threading
from concurrent.futures import ThreadPoolExecutor

import casadi as ca
import numpy as np

from .compile import ADJOINT_CFLAGS, GRADIENT_CFLAGS, UNIT_SEPARATOR, build_library, find_compiler
from .kernel import check_block, emit_chunked, streams, total_cost
from .sx import BINARY, UNARY, c_expr, instructions, jump_table, narrow

__all__ = ["GradientKernel", "adjoint_program"]

#: Longest block of the gradient's forward pass (a divisor of the chain's block length).
FORWARD_BLOCK = 10
#: Translation units of the forward pieces, compiled in parallel (besides the one of the rest).
UNITS = 2

# The adjoint's instructions as data: (op, out, a, b) per SX instruction, run by ADJOINT_SOURCE.
(IN_S, IN_H, IN_G, IN_R, IN_W, IN_AS, IN_AP, CONST, ADD, SUB, MUL, DIV, SQ, NEG, TWICE, ASSIGN,
 OUT_S, OUT_H, OUT_G, END) = range(20)
#: The SX arithmetic (:data:`~toolkit.codegen.sx.BINARY`, then :data:`~toolkit.codegen.sx.UNARY`) -> its code.
_ARITH = dict(zip([*BINARY, *UNARY], (ADD, SUB, MUL, DIV, SQ, NEG, TWICE, ASSIGN)))
# What each op does, in C, on the fields o, a, b of its instruction: for the arithmetic, the C that
# toolkit.codegen.kernel.emit_chunked emits for that SX instruction (the same IEEE operation on the
# same operands, from the one table of toolkit.codegen.sx), so the values are the emitted code's.
_C = {IN_S: "v[o] = s[a]", IN_H: "v[o] = hp[a][b]", IN_G: "v[o] = g[a]", IN_R: "v[o] = r[a]",
      IN_W: "v[o] = w[a]", IN_AS: "v[o] = as[a]", IN_AP: "v[o] = 0.0 + ap[a][b]", CONST: "v[o] = K[a]",
      **{code: "v[o] = " + c_expr(op, "v[a]", "v[b]") for op, code in _ARITH.items()},
      OUT_S: "aso[o] = v[a]", OUT_H: "ah[b][o] = v[a]", OUT_G: "ag[o] = v[a]"}
#: Ops run two at a time (one dispatch for two consecutive instructions): code PAIR0 + 7 x first + second.
_PAIRED = (ADD, SUB, MUL, SQ, TWICE, NEG, DIV)
PAIR0 = END + 1


def _interpreter(name: str, index: str) -> str:
    """C of the interpreter ``name`` of programs whose fields are of C type ``index``."""
    def body(op, at):
        stmt = _C[op]
        for f, k in (("o", 1), ("a", 2), ("b", 3)):
            stmt = stmt.replace(f"[{f}]", f"[c[{at + k}]]")
        return stmt + ";"
    lines = [f"void {name}(const {index} *restrict c, const double *restrict K, const double *restrict s,",
             "    double *const *restrict hp, const double *restrict g, const double *restrict r, const double *restrict w,",
             "    const double *restrict as, double *const *restrict ap, double *restrict aso, double *const *restrict ah,",
             "    double *restrict ag, double *restrict v) {",
             jump_table("T", PAIR0 + len(_PAIRED) ** 2),
             "  goto *T[c[0]];"]
    for op in _C:
        lines.append(f"  L{op}: {body(op, 0)} c += 4; goto *T[c[0]];")
    lines.append(f"  L{END}: return;")
    for i, x in enumerate(_PAIRED):
        for j, y in enumerate(_PAIRED):
            lines.append(f"  L{PAIR0 + len(_PAIRED) * i + j}: {body(x, 0)} {body(y, 4)} c += 8; goto *T[c[0]];")
    lines.append("}")
    return "\n".join(lines)


#: The interpreter of an adjoint program: the same C for every plant, compiled once per machine.
#: Threaded dispatch (each case jumps to the next instruction's case itself, an indirect jump the
#: branch predictor learns per case), and pairs of arithmetic instructions dispatched as one; the
#: fields are 16-bit where every index fits, else 32-bit (:func:`adjoint_program`).
ADJOINT_SOURCE = ("#include <stdint.h>\n" + _interpreter("tk_adjoint16", "uint16_t") + "\n"
                  + _interpreter("tk_adjoint32", "int32_t") + "\n")


def adjoint_program(adj: ca.Function, stream: dict, Hm: list[int], L: int) -> tuple[np.ndarray, np.ndarray]:
    """The SX adjoint block ``adj`` (``block.reverse(1)``) as a program of :data:`ADJOINT_SOURCE`.

    Parameters
    ----------
    adj : casadi.Function
        ``(s, hist, gains, r, w, s_next, u_new, adj_s_next, adj_u_new) -> (adj_s, adj_hist, adj_gains, ...)``.
    stream : dict
        History entry ``nz -> (delay line, offset)`` (:func:`toolkit.codegen.kernel.streams`).
    Hm : list of int
        The delay lines' history lengths.
    L : int
        Steps per block.

    Returns
    -------
    (ndarray of uint16 or int32, shape (n, 4); ndarray of float)
        ``(op, out, a, b)`` per instruction, in ``adj``'s order, and the constants.

    Raises
    ------
    UnsupportedGraph
        An SX operation the interpreter does not run.
    """
    rows, consts = [], []
    for op, o, ins in instructions(adj):
        if op == ca.OP_CONST:
            rows.append((CONST, o, len(consts), 0))
            consts.append(ins)
        elif op == ca.OP_INPUT:
            i, nz = ins
            if i == 1:
                rows.append((IN_H, o, *stream[nz]))
            elif i == 8:  # the adjoint of a new input: 0 + what the later blocks accumulated there
                m, q = divmod(nz, L)
                rows.append((IN_AP, o, m, Hm[m] + q))
            elif i in (0, 2, 3, 4, 7):
                rows.append(({0: IN_S, 2: IN_G, 3: IN_R, 4: IN_W, 7: IN_AS}[i], o, nz, 0))
            else:
                raise ValueError(f"the adjoint block reads input {i}")
        elif op == ca.OP_OUTPUT:
            (a,), (i, nz) = ins, o
            if i == 0:
                rows.append((OUT_S, nz, a, 0))
            elif i == 1:  # a history sample's adjoint, added to the accumulated one by the driver
                m, off = stream[nz]
                rows.append((OUT_H, off, a, m))
            elif i == 2:
                rows.append((OUT_G, nz, a, 0))
        else:
            rows.append((_ARITH[op], o, ins[0], ins[1] if len(ins) == 2 else 0))
    rows.append((END, 0, 0, 0))
    code = np.array(rows, dtype=np.int64).reshape(-1, 4)
    # pairs of consecutive arithmetic instructions: the first's op becomes the pair's, the second's is skipped
    paired = np.isin(code[:, 0], _PAIRED)
    k = 0
    idx = {op: i for i, op in enumerate(_PAIRED)}
    ops = code[:, 0].copy()
    while k < len(code) - 1:
        if paired[k] and paired[k + 1]:
            ops[k] = PAIR0 + len(_PAIRED) * idx[code[k, 0]] + idx[code[k + 1, 0]]
            k += 2
        else:
            k += 1
    code[:, 0] = ops
    return narrow(code), np.array(consts, dtype=float)


def gradient_source(loop) -> tuple[str, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`forward_source` and :func:`adjoint_program` of ``loop``: ``(source, wf, code, K)``."""
    src, wf = forward_source(loop)
    Hm, stream = streams(loop)
    return (src, wf, *adjoint_program(loop.block_of(loop.L).reverse(1), stream, Hm, loop.L))


def forward_source(loop) -> tuple[str, np.ndarray]:
    """C source of ``int toolkit_grad(g, r, wJ, s0, wts, wf, code, K, nv, adjoint, J, grad)`` for ``loop``, and ``wf``.

    The forward pass runs blocks shorter than ``loop``'s, compiled (``wf``:
    their weight columns); the adjoint runs ``loop``'s own blocks (``wts``:
    their weight columns) as the program ``code`` (constants ``K``, ``nv`` work
    slots) of the interpreter ``adjoint`` (:data:`ADJOINT_SOURCE`). The source
    needs ``loop``'s layout only, not its block, so that gcc can compile it
    while the block and its adjoint are built.

    Parameters
    ----------
    loop : SampledLoop
        The sampled loop (:class:`toolkit.loop.graph.SampledLoop`), read for its layout and
        its short block (:meth:`~toolkit.loop.graph.SampledLoop.block_of`).
    """
    n, L, nb = loop.n, loop.L, loop.n_blocks
    Hm, stream = streams(loop)
    ns, NS, NG = len(Hm), loop.n_state, 3 * n
    length = [h + nb * L for h in Hm]
    offs = np.concatenate([[0], np.cumsum(length)]).astype(int)
    lay = loop.state_layout
    it, isc = lay["itse"], lay["isco"]

    # The forward pass needs the state only at the chain's block boundaries: it runs a short block
    # (d steps, d dividing L) whose values are the same bits, in a fraction of the code.
    d = max(k for k in range(1, min(L, FORWARD_BLOCK) + 1) if L % k == 0)
    short = loop.block_of(d)
    check_block(short, NS, sum(Hm), ns, d)

    def reads_fwd(i, nz):
        if i == 0:
            return f"s[{nz}]"
        if i == 1:
            m, off = stream[nz]
            return f"hp[{m}][{off}]"
        return ("g", "r", "w")[i - 2] + f"[{nz}]"

    def writes_fwd(i, nz):
        if i == 0:
            return f"so[{nz}]"
        m, q = divmod(nz, d)
        return f"hp[{m}][{Hm[m] + q}]"

    P = ("const double *restrict s, double *restrict so, double *const *restrict hp, const double *restrict g, "
         "const double *restrict r, const double *restrict w")
    fp, fpieces, fdriver = emit_chunked(short, "fwd", P, "s, so, hp, g, r, w", reads_fwd, writes_fwd)
    header = ["#include <stdlib.h>", "#include <string.h>", "typedef double V;",
              "#define bc(x) (x)", *fp,
              "typedef void (*adjoint_fn)(const void *, const double *, const double *, double *const *, "
              "const double *, const double *, const double *, const double *, double *const *, double *, "
              "double *const *, double *, double *);"]
    # The forward pieces go to UNITS translation units that gcc compiles in parallel.
    units = [[] for _ in range(min(UNITS, len(fpieces)))]
    for i, piece in enumerate(fpieces):
        units[i * len(units) // len(fpieces)] += piece
    lines = fdriver + [
        "/* J and dJ/dgains; s0 the initial state; wts the blocks' weight columns (n_blocks x 5L), wf the forward",
        "   blocks'; code and K the adjoint block's program and constants for adjoint. 0 on success */",
        "int toolkit_grad(const double *g, const double *r, const double *wJ, const double *s0, const double *wts, "
        "const double *wf, const void *code, const double *K, long nv, adjoint_fn adjoint, "
        "double *J, double *grad) {",
        f"  double *mem = calloc({2 * offs[-1] + (nb + 1) * NS + 2 * NS + NG + sum(Hm)} + nv, sizeof(double));",
        "  if (!mem) return 1;",
        f"  double *U = mem, *A = mem + {offs[-1]}, *S = mem + {2 * offs[-1]};",
        f"  double *as = S + {(nb + 1) * NS}, *aso = as + {NS}, *ag = aso + {NS}, *tmp = ag + {NG}, "
        f"*v = tmp + {sum(Hm)};",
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
        f"    adjoint(code, K, S + b * {NS}, hp, g, r, wts + b * {5 * L}, as, ap, aso, ah, ag, v);",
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
        The sampled closed loop (:class:`toolkit.loop.graph.SampledLoop`).
    cache : path, optional
        The compile cache (default :func:`toolkit.codegen.compile.cache_dir`).
    compiler : str, optional
        The C compiler (default :func:`toolkit.codegen.compile.find_compiler`).

    Raises
    ------
    UnsupportedGraph
        An SX operation the emitter does not know.
    RuntimeError
        No C compiler, or compiling failed (after a :class:`CompilerWarning`).
    """

    def __init__(self, loop, *, cache=None, compiler=None):
        self.loop = loop
        src, self._wf = forward_source(loop)
        Hm, stream = streams(loop)

        def build(source, flags):
            return build_library(source, flags, cache=cache, compiler=compiler, what="the gradient")
        if (compiler or find_compiler()) is None:  # build_library warns once and falls back
            interp, lib = build(ADJOINT_SOURCE, ADJOINT_CFLAGS), (None, "vm")
        else:  # gcc compiles the interpreter (once per machine) and the forward pass while Python builds the block
            with ThreadPoolExecutor(2) as pool:
                jobs = [pool.submit(build, ADJOINT_SOURCE, ADJOINT_CFLAGS), pool.submit(build, src, GRADIENT_CFLAGS)]
                adj = loop.block_of(loop.L).reverse(1)
                self._code, self._K = adjoint_program(adj, stream, Hm, loop.L)
                interp, lib = (job.result() for job in jobs)
        (interp, how), (lib, self.how) = interp, lib
        if interp is None or lib is None:
            raise RuntimeError("the gradient could not be compiled")
        if how == "compiled":
            self.how = "compiled"
        self._nv = max(1, adj.sz_w())
        self._interp = ctypes.CDLL(str(interp))
        self._adjoint = ctypes.cast(self._interp.tk_adjoint16 if self._code.dtype == np.uint16
                                    else self._interp.tk_adjoint32, ctypes.c_void_p)
        self._lib = ctypes.CDLL(str(lib))
        vp = ctypes.c_void_p
        self._fn = self._lib.toolkit_grad
        self._fn.argtypes = [vp] * 8 + [ctypes.c_long, vp, vp, vp]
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
                    self._wf.ctypes.data, self._code.ctypes.data, self._K.ctypes.data,
                    self._nv, self._adjoint, J.ctypes.data, grad.ctypes.data):
            raise MemoryError("the gradient's buffers could not be allocated")
        return float(J[0]), grad
