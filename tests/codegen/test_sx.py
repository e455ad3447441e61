"""The code generator's one walk of SX instructions and its one table of operations."""

import casadi as ca
import numpy as np
import pytest

from toolkit.codegen import sx


def _every_operation():
    x = ca.SX.sym("x", 3)
    e = [x[0] * x[1] + 0.3, x[0] - x[2] / x[1], x[2] ** 2, -x[0], 2 * x[1], x[0] + x[0], x[2]]
    return ca.Function("f", [x], [ca.vertcat(*e)])


def _run(f, x):
    """``f`` at ``x`` by the decoded instructions, each operation's C expression evaluated as Python floats."""
    v, out = {}, np.zeros(f.nnz_out(0))
    for op, o, ins in sx.instructions(f):
        if op == ca.OP_CONST:
            v[o] = float.fromhex(sx.literal(ins))
        elif op == ca.OP_INPUT:
            v[o] = float(x[ins[1]])
        elif op == ca.OP_OUTPUT:
            out[o[1]] = v[ins[0]]
        else:  # IEEE doubles, no contraction: the same operation as the C
            v[o] = eval(sx.c_expr(op, *(f"v[{a}]" for a in ins)), {"v": v})
    return out


def test_the_table_computes_what_casadi_does_bit_for_bit():
    f = _every_operation()
    ops = {op for op, _, _ in sx.instructions(f)}
    assert set(sx.BINARY) | {ca.OP_SQ, ca.OP_NEG, ca.OP_TWICE} <= ops
    rng = np.random.default_rng(0)
    for x in [rng.standard_normal(3) * 10.0 ** rng.integers(-300, 300, 3) for _ in range(50)] + [
            np.array([-0.0, 1e308, np.inf]), np.array([np.nan, -3.0, 5e-324])]:
        want = np.array(f(x)).ravel()
        np.testing.assert_array_equal(_run(f, x).view(np.int64), want.view(np.int64))


def test_an_operation_outside_the_table_is_refused():
    x = ca.SX.sym("x")
    with pytest.raises(sx.UnsupportedGraph, match="SX operation"):
        list(sx.instructions(ca.Function("f", [x], [ca.sin(x)])))


def test_a_sparse_input_is_refused():
    x = ca.SX.sym("x", ca.Sparsity.diag(2))
    with pytest.raises(sx.UnsupportedGraph, match="sparse"):
        list(sx.instructions(ca.Function("f", [x], [ca.densify(x)])))


def test_programs_narrow_to_16_bits_where_they_fit():
    assert sx.narrow(np.array([0, 2 ** 16 - 1])).dtype == np.uint16
    wide = sx.narrow(np.array([3, 2 ** 16]))
    assert wide.dtype == np.int32 and wide.tolist() == [3, 2 ** 16]
    with pytest.raises(sx.UnsupportedGraph, match="32-bit"):
        sx.narrow(np.array([2 ** 31]))


def test_jump_table_lists_the_labels():
    assert sx.jump_table("T", 3) == "  static const void *const T[] = {&&L0, &&L1, &&L2};"
