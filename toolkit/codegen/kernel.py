"""The population cost as one C kernel: the block's SX instructions, evaluated for several candidates at once.

CasADi's generated C for the cost (:meth:`toolkit.loop.graph.SampledLoop.cost_function`)
is one straight-line function per block of ``L`` steps, chained by copying the
delay-line history between blocks. This module emits C of its own from the
same SX block (:meth:`~toolkit.loop.graph.SampledLoop.block_function`, read
instruction by instruction), with three differences that change no arithmetic:

* every scalar is a vector of ``lanes`` candidates (GCC/Clang vector
  extensions; ``lanes`` is 8 with AVX-512, 4 with AVX, else 2), so one
  instruction advances that many candidates;
* the block is short (:data:`KERNEL_BLOCK` steps) and called in a loop, so the
  code stays in the instruction cache and compiles in a fraction of a second;
* each delay line is a linear buffer that the block reads and appends to in
  place (a pointer moves by ``L`` per block); only when a buffer is full are its
  last ``H_j`` samples moved back to its start.

Every operation is the SX instruction's own IEEE operation in the same order,
compiled with ``-ffp-contract=off`` (no fused multiply-add), so each candidate's
``J``, ITSE and ISCO are the same bits as CasADi's compiled and VM cost. The
loop runs the same padded number of steps as the CasADi chain (its last,
partly weighted block included) so that even a response that overflows in the
padding gives the same non-finite value.

The loop is read through its layout only (``n``, ``L``, ``n_blocks``,
``n_state``, ``hist_layout``, ``state_layout``, ``weights``,
``initial_state``) and its ``block_of(length)``, the SX block of another
length in the same layout: this stage imports no loop code.
"""

from __future__ import annotations

import ctypes
import math
import threading

import casadi as ca
import numpy as np

from .compile import KERNEL_CFLAGS, build_library
from .sx import UnsupportedGraph, c_expr, instructions, literal

__all__ = ["CostKernel", "KERNEL_BLOCK", "UnsupportedGraph"]

#: Steps per block of the kernel: short enough to stay in the instruction cache.
KERNEL_BLOCK = 8

def _statements(f: ca.Function, reads, writes, var):
    """``(reads, writes, C statement)`` per SX instruction of ``f``: work slots read and written."""
    for op, o, ins in instructions(f):
        if op == ca.OP_CONST:
            yield (), (o,), f"{var(o)} = bc({literal(ins)});"
        elif op == ca.OP_INPUT:
            yield (), (o,), f"{var(o)} = {reads(*ins)};"
        elif op == ca.OP_OUTPUT:
            dst = writes(*o)
            yield ins, (), (f"{dst} = {var(ins[0])};" if dst else "")
        else:
            yield ins, (o,), f"{var(o)} = {c_expr(op, *map(var, ins))};"


def check_emittable(f: ca.Function) -> None:
    """Raise :class:`UnsupportedGraph` unless :func:`emit_block` can write ``f`` (dense, known operations)."""
    for _ in instructions(f):
        pass


def emit_block(f: ca.Function, reads, writes) -> list[str]:
    """C lines of the body of a function computing the SX function ``f``, instruction by instruction.

    ``reads(i, nz)`` and ``writes(i, nz)`` give the C expression of input ``i``,
    nonzero ``nz`` and the C lvalue of output ``i``, nonzero ``nz`` (an empty
    string drops that output).
    """
    body = [f"  {c}" for _, _, c in _statements(f, reads, writes, lambda i: f"a{i}") if c]
    nw = f.sz_w()
    decl = [f"  V {', '.join(f'a{i}' for i in range(a, min(nw, a + 16)))};" for a in range(0, nw, 16)]
    return decl + body


def emit_chunked(f: ca.Function, name: str, params: str, args: str, reads, writes,
                 chunk: int = 1500) -> tuple[list[str], list[list[str]], list[str]]:
    """C computing the SX function ``f`` as ``void name(params)``, in functions of ``chunk`` instructions each.

    gcc's time on one straight-line function grows faster than its length; in
    pieces it stays linear, and the pieces can go to separate translation
    units compiled in parallel. The work slots live in an array between the
    pieces and in locals within each (loaded where a piece first reads them,
    stored where it wrote them); the operations and their order are ``f``'s.
    ``args`` is the argument list that passes ``params`` on.

    Returns
    -------
    (list of str, list of list of str, list of str)
        The pieces' prototypes, each piece's definition, and ``name`` itself
        (static, calling the pieces in order).
    """
    stmts = list(_statements(f, reads, writes, lambda i: f"a{i}"))
    protos, pieces, names = [], [], []
    for c0 in range(0, len(stmts), chunk):
        part = stmts[c0:c0 + chunk]
        written, live_in = set(), []
        for rd, wr, _ in part:
            for x in rd:
                if x not in written and x not in live_in:
                    live_in.append(x)
            written.update(wr)
        used = sorted(set(live_in) | written)
        fn = f"tk_{name}_{len(names)}"
        names.append(fn)
        head = f'__attribute__((visibility("hidden"), noinline)) void {fn}({params}, V *restrict wk)'
        protos.append(head + ";")
        body = [head + " {"]
        body += [f"  V {', '.join(f'a{i}' for i in used[a:a + 16])};" for a in range(0, len(used), 16)]
        body += [f"  a{x} = wk[{x}];" for x in sorted(live_in)]
        body += [f"  {c}" for _, _, c in part if c]
        body += [f"  wk[{x}] = a{x};" for x in sorted(written)]
        body.append("}")
        pieces.append(body)
    driver = [f"static void {name}({params}) {{", f"  V wk[{max(1, f.sz_w())}];"]
    driver += [f"  {fn}({args}, wk);" for fn in names]
    driver.append("}")
    return protos, pieces, driver


def streams(loop) -> tuple[list[int], dict[int, tuple[int, int]]]:
    """The delay lines of ``loop``'s history: their lengths, and ``nz -> (line, offset)`` of each history entry."""
    lengths, where = [], {}
    for m, (_, sl) in enumerate(loop.hist_layout.items()):
        lengths.append(sl.stop - sl.start)
        for k in range(sl.start, sl.stop):
            where[k] = (m, k - sl.start)
    return lengths, where


def total_cost(loop, state: str, indent: str) -> list[str]:
    """C lines setting ``x`` to ``J`` from the final ``state[k]``, as CasADi's MX evaluates it.

    ``J = w1 * (0 + 1*itse_1 + ...) + w2 * (0 + 1*isco_1 + ...)`` (``wJ`` the weights).
    """
    lay = loop.state_layout
    it, isc = lay["itse"].start, lay["isco"].start
    return [f"{indent}double a = 0.0, c = 0.0, x, y;",
            f"{indent}for (int i = 0; i < {loop.n}; ++i) a += 1.0 * {state.format(f'{it} + i')};",
            f"{indent}for (int i = 0; i < {loop.n}; ++i) c += 1.0 * {state.format(f'{isc} + i')};",
            f"{indent}x = wJ[0]; x *= a; y = wJ[1]; y *= c; x += y;"]


#: The C every kernel starts with: the vector width ``W`` of the CPU, the vector type ``V``, a broadcast.
PRELUDE = ("#include <string.h>",
           "#if defined(__AVX512F__)", "#define W 8", "#elif defined(__AVX__)", "#define W 4",
           "#else", "#define W 2", "#endif",
           "typedef double V __attribute__((vector_size(W * sizeof(double))));",
           "static inline V bc(double x) { V v; for (int l = 0; l < W; ++l) v[l] = x; return v; }")


def buffer_layout(history, block: int) -> tuple[int, np.ndarray]:
    """Room ``S`` after each delay line's history and the lines' offsets in one work buffer (in vectors).

    A line of history ``H`` holds ``H + S`` vectors: blocks append in place
    until the next would pass ``S``, then the last ``H`` move back to the start
    (every ``S`` steps, at least twice the history: the move costs little).
    """
    S = block * max(2, math.ceil(2 * max(history) / block))
    return S, np.concatenate([[0], np.cumsum([h + S for h in history])]).astype(int)


def call_block(call: str, length: int, S: int, offs, history) -> list[str]:
    """C lines running one block (``call``, a statement) at ``p`` in the work buffer, moving the lines back first.

    The block reads ``hp[m]`` (line ``m``'s history) and appends ``length``
    inputs after it; the state pointers ``s`` and ``so`` swap afterwards.
    """
    ns = len(history)
    out = [f"      if (p + {length} > {S}) {{"]
    out += [f"        memmove(buf + {offs[m]}, buf + {offs[m]} + p, {history[m]} * sizeof(V));" for m in range(ns)]
    out += ["        p = 0;", "      }"]
    out += [f"      hp[{m}] = buf + {offs[m]} + p;" for m in range(ns)]
    out += [f"      {call}", f"      {{ V *t = s; s = so; so = t; }} p += {length};"]
    return out


def size_functions(offs) -> list[str]:
    """C of ``toolkit_kernel_lanes`` (the vector width) and ``toolkit_kernel_work`` (the work buffer's doubles)."""
    return ["int toolkit_kernel_lanes(void) { return W; }",
            f"long toolkit_kernel_work(void) {{ return ({offs[-1]} + 1) * W; }}"]


def block_weights(weights, L: int, n_blocks: int, block: int) -> tuple[int, int, np.ndarray]:
    """A chain's per-sample weights (``(5L, n_blocks)``) cut into kernel blocks of ``block`` steps.

    Returns
    -------
    (int, int, ndarray)
        Full blocks, the tail block's length (0: none) and the weights, block
        after block, each a ``5 x length`` column as the block reads ``w``.
    """
    total = n_blocks * L
    nb, tail = divmod(total, block)
    steps = np.asarray(weights).reshape(5, L, n_blocks).transpose(0, 2, 1).reshape(5, total)
    cols = [steps[:, b * block:(b + 1) * block].ravel() for b in range(nb)]
    if tail:
        cols.append(steps[:, nb * block:].ravel())
    return nb, tail, np.ascontiguousarray(np.concatenate(cols))


def check_block(f: ca.Function, n_state: int, n_hist: int, lines: int, length: int) -> None:
    """Raise :class:`UnsupportedGraph` unless ``f`` is a block ``(s, hist, ...) -> (s_next, u_new)`` of this layout.

    ``n_state`` states, ``n_hist`` history entries and ``lines`` delay lines
    that the block appends ``length`` inputs to each.
    """
    if (f.nnz_in(0), f.nnz_in(1), f.nnz_out(0), f.nnz_out(1)) != (n_state, n_hist, n_state, lines * length):
        raise UnsupportedGraph(f"a block of {length} steps has another layout")


def kernel_source(loop, block: int = KERNEL_BLOCK) -> tuple[str, dict]:
    """C source of the kernel for ``loop``, and its layout (blocks, weights, work size).

    The kernel runs ``loop.n_blocks * loop.L`` steps, the CasADi chain's padded
    count, as blocks of ``block`` steps and one shorter tail block.

    Parameters
    ----------
    loop : SampledLoop
        The sampled loop (:class:`toolkit.loop.graph.SampledLoop`), read for its layout and
        its blocks (:meth:`~toolkit.loop.graph.SampledLoop.block_of`).
    block : int
        Steps per kernel block.

    Raises
    ------
    UnsupportedGraph
        The block uses an SX operation the kernel does not emit, or has another layout.
    """
    n = loop.n
    total = loop.n_blocks * loop.L
    Lk = max(1, min(int(block), total))
    nb, tail, wts = block_weights(loop.weights, loop.L, loop.n_blocks, Lk)
    Hm, stream = streams(loop)
    ns, NS, NG = len(Hm), loop.n_state, 3 * n
    S, offs = buffer_layout(Hm, Lk)
    lay = loop.state_layout
    it, isc = lay["itse"], lay["isco"]

    lines = list(PRELUDE)

    def reads(i, nz):
        if i == 0:
            return f"s[{nz}]"
        if i == 1:
            m, off = stream[nz]
            return f"h{m}[{off}]"
        return f"g[{nz}]" if i == 2 else (f"bc(r[{nz}])" if i == 3 else f"bc(w[{nz}])")

    blocks = [("block", Lk)] + ([("tail", tail)] if tail else [])
    for name, length in blocks:
        f = loop.block_of(length)
        check_block(f, NS, sum(Hm), ns, length)

        def writes(i, nz, length=length):
            if i == 0:
                return f"so[{nz}]"
            m, q = divmod(nz, length)
            return f"n{m}[{q}]"

        lines.append(f"static void {name}(const V *restrict s, V *restrict so, V *const *hp, const V *restrict g, "
                     "const double *restrict r, const double *restrict w) {")
        # Reads ([0, H)) and appends ([H, H + L)) of one buffer never overlap, hence two restrict pointers.
        lines += [f"  const V *restrict h{m} = hp[{m}]; V *restrict n{m} = hp[{m}] + {Hm[m]};" for m in range(ns)]
        lines += emit_block(f, reads, writes)
        lines.append("}")

    def call(name, length, wexpr):
        return call_block(f"{name}(s, so, hp, g, r, {wexpr});", length, S, offs, Hm)

    lines += [
        *size_functions(offs),
        "/* m candidates, gains row-major (m x NG); s0 the initial state; wts the blocks' weight columns;",
        "   J (m), and if terms is not NULL, itse and isco per candidate (m x 2n); work: toolkit_kernel_work doubles */",
        "int toolkit_kernel(long m, const double *G, const double *s0, const double *r, const double *wts, "
        "const double *wJ, double *J, double *terms, double *work) {",
        "  V *buf = (V *) (((unsigned long) work + sizeof(V) - 1) & ~(unsigned long) (sizeof(V) - 1));",
        f"  V sa[{NS}], sb[{NS}], g[{NG}]; V *hp[{ns}];",
        "  for (long c0 = 0; c0 < m; c0 += W) {",
        f"    for (int k = 0; k < {NG}; ++k) for (int l = 0; l < W; ++l) "
        f"g[k][l] = G[(c0 + l < m ? c0 + l : m - 1) * {NG} + k];",
        "    V *s = sa, *so = sb;",
        f"    for (int k = 0; k < {NS}; ++k) s[k] = bc(s0[k]);",
        *[f"    memset(buf + {offs[m]}, 0, {Hm[m]} * sizeof(V));" for m in range(ns)],
        "    long p = 0;",
        f"    for (long b = 0; b < {nb}; ++b) {{",
        *call("block", Lk, f"wts + b * {5 * Lk}"),
        "    }",
        *(["    {", *call("tail", tail, f"wts + {nb * 5 * Lk}"), "    }"] if tail else []),
        "    for (int l = 0; l < W && c0 + l < m; ++l) {",
        *total_cost(loop, "s[{}][l]", "      "),
        "      J[c0 + l] = x;",
        f"      if (terms) for (int i = 0; i < {n}; ++i) {{",
        f"        terms[(c0 + l) * {2 * n} + i] = s[{it.start} + i][l];",
        f"        terms[(c0 + l) * {2 * n} + {n} + i] = s[{isc.start} + i][l];",
        "      }",
        "    }",
        "  }",
        "  return 0;",
        "}",
    ]
    return "\n".join(lines) + "\n", {"block": Lk, "blocks": nb, "tail": tail, "weights": wts}


def in_threads(units: int, workers: int, run) -> None:
    """``run(a, b)`` over contiguous shares of ``range(units)`` on up to ``workers`` threads (this one included).

    The kernels are called through ctypes, which releases the GIL for the
    call, so the threads run in parallel; each share is one call.
    """
    nt = max(1, min(int(workers), units))
    cuts = [t * units // nt for t in range(nt + 1)]
    threads = [threading.Thread(target=run, args=(cuts[t], cuts[t + 1])) for t in range(1, nt)]
    for th in threads:
        th.start()
    if cuts[0] < cuts[1]:
        run(cuts[0], cuts[1])
    for th in threads:
        th.join()


class KernelLibrary:
    """A compiled kernel: its entry point ``toolkit_kernel``, vector width and per-thread work buffer.

    Parameters
    ----------
    src : str
        C source defining ``toolkit_kernel_lanes``, ``toolkit_kernel_work`` (the
        work buffer's size in doubles) and ``toolkit_kernel`` (pointer and long
        arguments only, returning int).
    what : str
        What it computes, for the compiler's warning.
    cache, compiler
        As for :func:`toolkit.codegen.compile.build_library`.
    n_args : int
        ``toolkit_kernel``'s number of arguments.
    longs : sequence of int
        Which of them are ``long`` (the others are pointers).

    Raises
    ------
    RuntimeError
        No C compiler, or compiling failed (after a :class:`CompilerWarning`).
    """

    def __init__(self, src: str, what: str, cache=None, compiler=None, n_args: int = 9, longs=(0,)):
        lib, self.how = build_library(src, KERNEL_CFLAGS, cache=cache, compiler=compiler, what=what)
        if lib is None:
            raise RuntimeError("the kernel could not be compiled")
        self._lib = ctypes.CDLL(str(lib))
        self._lib.toolkit_kernel_lanes.restype = ctypes.c_int
        self._lib.toolkit_kernel_work.restype = ctypes.c_long
        self._fn = self._lib.toolkit_kernel
        self._fn.argtypes = [ctypes.c_long if i in longs else ctypes.c_void_p for i in range(n_args)]
        self._fn.restype = ctypes.c_int
        self.lanes = int(self._lib.toolkit_kernel_lanes())
        self._work = int(self._lib.toolkit_kernel_work())
        self._local = threading.local()
        self._s0 = {}

    def _initial_state(self, loop, r: np.ndarray) -> np.ndarray:
        """``loop``'s fold state at ``t = 0`` for the set-points ``r`` (it depends on them only), cached."""
        key = r.tobytes()
        s0 = self._s0.get(key)
        if s0 is None:
            s0 = self._s0[key] = np.ascontiguousarray(np.array(loop.initial_state(ca.DM(r))).ravel())
        return s0

    def _buffer(self) -> np.ndarray:
        buf = getattr(self._local, "work", None)
        if buf is None:
            buf = self._local.work = np.empty(self._work)
        return buf


class CostKernel(KernelLibrary):
    """The compiled kernel of ``loop``: ``J`` (and the per-loop terms) of many gain vectors at once.

    Parameters
    ----------
    loop : SampledLoop
        The sampled closed loop (:class:`toolkit.loop.graph.SampledLoop`).
    block : int
        Steps per kernel block (the result does not depend on it).
    cache : path, optional
        The compile cache (default :func:`toolkit.codegen.compile.cache_dir`).
    compiler : str, optional
        The C compiler (default :func:`toolkit.codegen.compile.find_compiler`).

    Raises
    ------
    UnsupportedGraph
        The block uses an SX operation the kernel does not emit.
    RuntimeError
        No C compiler, or compiling failed (after a :class:`CompilerWarning`).
    """

    def __init__(self, loop, block: int = KERNEL_BLOCK, *, cache=None, compiler=None):
        self.loop = loop
        src, self.layout = kernel_source(loop, block)
        super().__init__(src, "the population cost", cache, compiler)

    def __call__(self, G, r, wJ, *, workers: int = 1, terms: bool = False):
        """``J`` of each row of ``G`` (shape ``(m, 3n)``, finite), set-points ``r``, weights ``wJ``.

        Parameters
        ----------
        G : array_like, shape (m, 3n)
            Gain vectors.
        r : array_like, shape (n,)
            Set-points.
        wJ : array_like, shape (2,)
            ``(w1, w2)``.
        workers : int
            Threads; each takes a contiguous share of the rows, in multiples of :attr:`lanes`.
        terms : bool
            Also return ITSE and ISCO per loop.

        Returns
        -------
        ndarray (m,), or (J, itse, isco) with ``itse``, ``isco`` of shape (m, n)
            Raw values: non-finite where the response blew up.
        """
        G = np.ascontiguousarray(G, dtype=float)
        m, n = G.shape[0], self.loop.n
        r = np.ascontiguousarray(r, dtype=float)
        wJ = np.ascontiguousarray(wJ, dtype=float)
        s0 = self._initial_state(self.loop, r)
        wts = self.layout["weights"]
        J = np.empty(m)
        T = np.empty((m, 2 * n)) if terms else None

        def run(c0, c1):  # vectors c0 .. c1 - 1 of lanes rows each
            a, b = c0 * self.lanes, min(m, c1 * self.lanes)
            self._fn(b - a, G[a:].ctypes.data, s0.ctypes.data, r.ctypes.data, wts.ctypes.data, wJ.ctypes.data,
                     J[a:].ctypes.data, None if T is None else T[a:].ctypes.data, self._buffer().ctypes.data)

        in_threads(-(-m // self.lanes), workers, run)
        return (J, T[:, :n], T[:, n:]) if terms else J
