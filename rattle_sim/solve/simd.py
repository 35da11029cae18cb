"""Explicit SIMD matrix-vector products for the exact engine's kernels.

numba vectorizes a loop only where LLVM's loop vectorizer can (its SLP vectorizer is
off: numba disabled it for miscompilations), and a product whose output rows stay in
memory, or whose indices may be negative, runs as scalar code.  :func:`matvec` is the
one product the exact engine's hot paths need, written in LLVM vector instructions:
a column-major matrix (each column a contiguous run of rows, padded to a multiple of
4) times a vector, with up to 32 output rows held in eight 4-wide registers over the
column loop, one fused multiply-add per register and column.

Called from Python (or with numba absent) it runs the same product in numpy, so the
kernels stay runnable as plain Python.
"""

import numpy as np

from rattle_sim.jit import HAVE_NUMBA

__all__ = ['LANES', 'matvec', 'matvec_inline', 'padded_rows']

#: Rows per vector register (float64 in 256 bits).
LANES = 4

#: Vector registers that one pass over the columns keeps (32 rows).
PASS_VECTORS = 8


def padded_rows(rows: int) -> int:
    """Return ``rows`` rounded up to a multiple of :data:`LANES` (the storage a column needs)."""
    return LANES * ((int(rows) + LANES - 1) // LANES)


def matvec(f, fbase, stride, z, zbase, ncols, y, ybase, nrows):
    """Set ``y[ybase + r] = sum_c f[fbase + c stride + r] z[zbase + c]``; return their sum.

    ``r`` runs over ``nrows`` rounded up to a multiple of :data:`LANES` (the padding
    rows of ``f`` are computed too, and written to ``y``), ``c`` over ``ncols``.  The
    sum of the rows written is a finiteness check: a NaN or infinity anywhere in
    the product makes it non-finite.

    :param f: the matrices, flat float64, C-contiguous; column ``c`` of this one starts at
        ``fbase + c * stride`` (``stride`` >= the padded rows)
    :param z: the vector, float64, contiguous, from ``zbase``
    :param y: the output, float64, contiguous, from ``ybase``, room for the padded rows
    :return: the sum of the rows written
    """
    rows = padded_rows(nrows)
    block = f[fbase:fbase + ncols * stride].reshape(ncols, stride)[:, :rows]
    out = z[zbase:zbase + ncols] @ block if ncols > 0 else np.zeros(rows)
    y[ybase:ybase + rows] = out
    return float(np.sum(out))


def matvec_inline(f, fbase, stride, z, zbase, ncols, y, ybase, nrows):
    """Do what :func:`matvec` does, its code emitted at the call site (no call).

    For the hottest loop only: a call passes every array's fields on the stack, and each
    call site of this one compiles the whole product again.
    """
    return matvec(f, fbase, stride, z, zbase, ncols, y, ybase, nrows)


if HAVE_NUMBA:  # pragma: no branch - numba is a pinned dependency
    from llvmlite import ir
    from numba import types
    from numba.core import cgutils
    from numba.extending import intrinsic, overload

    _F64 = ir.DoubleType()
    _V4 = ir.VectorType(_F64, LANES)
    _I64 = ir.IntType(64)
    _I32 = ir.IntType(32)

    def _pass(builder, fma, fptr, zptr, ncols, stride, count, total):
        """Emit one pass over the columns for ``count`` registers; return (sums, total)."""
        entry = builder.block
        loop = builder.append_basic_block('matvec.columns')
        body = builder.append_basic_block('matvec.column')
        done = builder.append_basic_block('matvec.pass_done')
        zero = ir.Constant(_V4, [0.0] * LANES)
        builder.branch(loop)
        builder.position_at_end(loop)
        col = builder.phi(_I64)
        col.add_incoming(ir.Constant(_I64, 0), entry)
        sums = []
        for _ in range(count):
            phi = builder.phi(_V4)
            phi.add_incoming(zero, entry)
            sums.append(phi)
        builder.cbranch(builder.icmp_signed('<', col, ncols), body, done)
        builder.position_at_end(body)
        zc = builder.load(builder.gep(zptr, [col]))
        splat = builder.shuffle_vector(
            builder.insert_element(ir.Constant(_V4, ir.Undefined), zc, ir.Constant(_I32, 0)),
            ir.Constant(_V4, ir.Undefined), ir.Constant(ir.VectorType(_I32, LANES),
                                                        [0] * LANES))
        column = builder.gep(fptr, [builder.mul(col, stride)])
        new = []
        for k in range(count):
            address = builder.bitcast(builder.gep(column, [ir.Constant(_I64, LANES * k)]),
                                      _V4.as_pointer())
            new.append(builder.call(fma, [builder.load(address, align=8), splat, sums[k]]))
        end = builder.block
        col.add_incoming(builder.add(col, ir.Constant(_I64, 1)), end)
        for k in range(count):
            sums[k].add_incoming(new[k], end)
        builder.branch(loop)
        builder.position_at_end(done)
        for k in range(count):
            total = builder.fadd(total, sums[k])
        return sums, total

    @intrinsic
    def _matvec_simd(typingctx, f, fbase, stride, z, zbase, ncols, y, ybase, nrows):
        """Type and emit the compiled body of :func:`matvec` (same arguments)."""
        arrays = (f, z, y)
        if not all(isinstance(a, types.Array) and a.ndim == 1 and a.dtype == types.float64
                   and a.layout == 'C' for a in arrays):
            return None
        ints = (fbase, stride, zbase, ncols, ybase, nrows)
        if not all(isinstance(i, types.Integer) for i in ints):
            return None
        sig = types.float64(f, fbase, stride, z, zbase, ncols, y, ybase, nrows)

        def codegen(context, builder, signature, args):
            tys = signature.args
            fa = context.make_array(tys[0])(context, builder, args[0])
            za = context.make_array(tys[3])(context, builder, args[3])
            ya = context.make_array(tys[6])(context, builder, args[6])

            def as_i64(index):
                return context.cast(builder, args[index], tys[index], types.int64)

            fbase_v, stride_v, zbase_v = as_i64(1), as_i64(2), as_i64(4)
            ncols_v, ybase_v, nrows_v = as_i64(5), as_i64(7), as_i64(8)
            fma = cgutils.get_or_insert_function(
                builder.module, ir.FunctionType(_V4, [_V4] * 3), 'llvm.fma.v4f64')
            fptr = builder.gep(fa.data, [fbase_v])
            zptr = builder.gep(za.data, [zbase_v])
            yptr = builder.gep(ya.data, [ybase_v])
            vectors = builder.ashr(builder.add(nrows_v, ir.Constant(_I64, LANES - 1)),
                                   ir.Constant(_I64, 2))
            entry = builder.block
            outer = builder.append_basic_block('matvec.outer')
            dispatch = builder.append_basic_block('matvec.dispatch')
            latch = builder.append_basic_block('matvec.latch')
            finish = builder.append_basic_block('matvec.finish')
            zero = ir.Constant(_V4, [0.0] * LANES)
            builder.branch(outer)
            builder.position_at_end(outer)
            done_v = builder.phi(_I64)         # registers (4-row groups) done
            total = builder.phi(_V4)
            done_v.add_incoming(ir.Constant(_I64, 0), entry)
            total.add_incoming(zero, entry)
            left = builder.sub(vectors, done_v)
            builder.cbranch(builder.icmp_signed('>', left, ir.Constant(_I64, 0)), dispatch,
                            finish)
            builder.position_at_end(dispatch)
            count_v = builder.select(
                builder.icmp_signed('<', left, ir.Constant(_I64, PASS_VECTORS)), left,
                ir.Constant(_I64, PASS_VECTORS))
            offset = builder.mul(done_v, ir.Constant(_I64, LANES))
            pass_f = builder.gep(fptr, [offset])
            pass_y = builder.gep(yptr, [offset])
            switch = builder.switch(count_v, latch)
            latch_in = []
            for count in range(1, PASS_VECTORS + 1):
                block = builder.append_basic_block(f'matvec.pass{count}')
                switch.add_case(ir.Constant(_I64, count), block)
                builder.position_at_end(block)
                sums, subtotal = _pass(builder, fma, pass_f, zptr, ncols_v, stride_v, count,
                                       total)
                for k in range(count):
                    address = builder.bitcast(builder.gep(pass_y, [ir.Constant(_I64, LANES * k)]),
                                              _V4.as_pointer())
                    builder.store(sums[k], address, align=8)
                latch_in.append((subtotal, builder.block))
                builder.branch(latch)
            builder.position_at_end(latch)
            merged = builder.phi(_V4)
            merged.add_incoming(total, dispatch)   # unreachable default: count is 1..8
            for value, block in latch_in:
                merged.add_incoming(value, block)
            done_v.add_incoming(builder.add(done_v, count_v), latch)
            total.add_incoming(merged, latch)
            builder.branch(outer)
            builder.position_at_end(finish)
            result = builder.extract_element(total, ir.Constant(_I32, 0))
            for lane in range(1, LANES):
                result = builder.fadd(result,
                                      builder.extract_element(total, ir.Constant(_I32, lane)))
            return result

        return sig, codegen

    def _matvec_impl(f, fbase, stride, z, zbase, ncols, y, ybase, nrows):
        """Return the compiled body of :func:`matvec` (for its overloads)."""
        def impl(f, fbase, stride, z, zbase, ncols, y, ybase, nrows):
            return _matvec_simd(f, fbase, stride, z, zbase, ncols, y, ybase, nrows)
        return impl

    overload(matvec)(_matvec_impl)
    overload(matvec_inline, inline='always')(_matvec_impl)
