"""Explicit SIMD matrix-vector products for the exact engine's kernels.

numba vectorizes a loop only where LLVM's loop vectorizer can (its SLP vectorizer is
off: numba disabled it for miscompilations), and a product whose output rows stay in
memory, or whose indices may be negative, runs as scalar code.  :func:`matvec` is the
one product the exact engine's hot paths need, written in LLVM vector instructions:
a column-major matrix (each column a contiguous run of rows, padded to a multiple of
:data:`LANES`) times a vector, the output rows held in vector registers over the
column loop, one fused multiply-add per register and column.

A product's latency, not its arithmetic, bounds the engine (each step's product
needs the last one's result): one chain of fused multiply-adds per register would
take the adder's latency (4 cycles) per column.  So the columns are split into up to
:data:`MAX_GROUPS` interleaved groups, each with its own registers, summed at the
end; the registers kept (:data:`ACCUMULATORS`) fit the host's register file.  A host
with AVX-512 gets 8-wide vectors (32 registers), others 4-wide (AVX2, 16).

Called from Python (or with numba absent) it runs the same product in numpy, so the
kernels stay runnable as plain Python.
"""

import numpy as np

from rattle_sim.jit import HAVE_NUMBA

__all__ = ['copy', 'LANES', 'matvec', 'matvec_inline', 'padded_rows']


def _host_lanes() -> int:
    """Return the float64 lanes of the widest vector registers numba compiles for (8 or 4)."""
    if not HAVE_NUMBA:
        return 4
    from numba.core import config
    if config.CPU_NAME:  # a fixed target (NUMBA_CPU_NAME): its named features only
        return 8 if '+avx512f' in (config.CPU_FEATURES or '') else 4
    import llvmlite.binding as llvm
    return 8 if llvm.get_host_cpu_features().get('avx512f') else 4


#: Rows per vector register (float64 in 512 bits with AVX-512, else 256 bits).
LANES = _host_lanes()

#: Vector registers of output rows that one pass over the columns keeps.
PASS_VECTORS = 8

#: Accumulator registers a pass may use (its rows' registers times its column groups).
ACCUMULATORS = 16 if LANES == 8 else 12

#: The most interleaved column groups of a pass.
MAX_GROUPS = 4


def column_groups(registers: int) -> int:
    """Return the column groups of a pass whose output rows fill ``registers`` registers."""
    return max(1, min(MAX_GROUPS, ACCUMULATORS // max(int(registers), 1)))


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


def copy(src, sbase, dst, dbase, count):
    """Set ``dst[dbase:dbase + count] = src[sbase:sbase + count]`` (float64, contiguous).

    Compiled, it is vector moves with the offsets taken as they are: an indexed loop
    whose offsets numba cannot prove non-negative gets a wrap-around test per entry,
    which LLVM vectorizes into gathers and scatters.
    """
    dst[dbase:dbase + count] = src[sbase:sbase + count]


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
    _VEC = ir.VectorType(_F64, LANES)
    _I64 = ir.IntType(64)
    _I32 = ir.IntType(32)

    def _fma_column(builder, fma, fptr, zptr, col, stride, sums):
        """Emit ``sums[k] += column col's rows k * z[col]`` for each register; return them."""
        zc = builder.load(builder.gep(zptr, [col]))
        splat = builder.shuffle_vector(
            builder.insert_element(ir.Constant(_VEC, ir.Undefined), zc, ir.Constant(_I32, 0)),
            ir.Constant(_VEC, ir.Undefined), ir.Constant(ir.VectorType(_I32, LANES),
                                                         [0] * LANES))
        column = builder.gep(fptr, [builder.mul(col, stride)])
        new = []
        for k, acc in enumerate(sums):
            address = builder.bitcast(builder.gep(column, [ir.Constant(_I64, LANES * k)]),
                                      _VEC.as_pointer())
            new.append(builder.call(fma, [builder.load(address, align=8), splat, acc]))
        return new

    def _open_loop(builder, name, start):
        """Branch into a new loop; return (its index phi from ``start``, and its blocks).

        The blocks: the one before the loop, the loop's head (where the builder is left,
        to add the other phis and the exit test), its body and the block after it.
        """
        before = builder.block
        head = builder.append_basic_block(f'{name}.head')
        body = builder.append_basic_block(f'{name}.body')
        done = builder.append_basic_block(f'{name}.done')
        builder.branch(head)
        builder.position_at_end(head)
        index = builder.phi(_I64)
        index.add_incoming(start, before)
        return index, before, head, body, done

    def _column_loop(builder, fma, fptr, zptr, ncols, stride, start, groups):
        """Emit a loop over the columns from ``start``, ``len(groups)`` at a time.

        Each column of an iteration goes into its own group of registers (``groups``:
        the initial values, a list of registers per group).  It runs while a whole
        iteration fits; return (the first column left, the groups' final values).
        """
        width = len(groups)
        col, before, head, body, done = _open_loop(builder, 'matvec.columns', start)
        sums = [[builder.phi(_VEC) for _ in group] for group in groups]
        for group, initial in zip(sums, groups):
            for phi, value in zip(group, initial):
                phi.add_incoming(value, before)
        last = builder.add(col, ir.Constant(_I64, width))
        builder.cbranch(builder.icmp_signed('<=', last, ncols), body, done)
        builder.position_at_end(body)
        new = [_fma_column(builder, fma, fptr, zptr, builder.add(col, ir.Constant(_I64, g)),
                           stride, sums[g]) for g in range(width)]
        col.add_incoming(last, builder.block)
        for group, values in zip(sums, new):
            for phi, value in zip(group, values):
                phi.add_incoming(value, builder.block)
        builder.branch(head)
        builder.position_at_end(done)
        return col, sums

    def _pass(builder, fma, fptr, zptr, ncols, stride, count, total):
        """Emit one pass over the columns for ``count`` registers; return (sums, total).

        The columns go :func:`column_groups` at a time, each group into its own
        registers, then one at a time into the first group's; the groups are summed.
        """
        zero = ir.Constant(_VEC, [0.0] * LANES)
        groups = [[zero] * count for _ in range(column_groups(count))]
        col = ir.Constant(_I64, 0)
        if len(groups) > 1:
            col, groups = _column_loop(builder, fma, fptr, zptr, ncols, stride, col, groups)
        _, (first,) = _column_loop(builder, fma, fptr, zptr, ncols, stride, col, groups[:1])

        result = []
        for k in range(count):
            parts = [first[k]] + [group[k] for group in groups[1:]]
            while len(parts) > 1:   # a balanced sum
                parts = [builder.fadd(parts[i], parts[i + 1]) if i + 1 < len(parts)
                         else parts[i] for i in range(0, len(parts), 2)]
            result.append(parts[0])
            total = builder.fadd(total, parts[0])
        return result, total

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
                builder.module, ir.FunctionType(_VEC, [_VEC] * 3), f'llvm.fma.v{LANES}f64')
            fptr = builder.gep(fa.data, [fbase_v])
            zptr = builder.gep(za.data, [zbase_v])
            yptr = builder.gep(ya.data, [ybase_v])
            vectors = builder.sdiv(builder.add(nrows_v, ir.Constant(_I64, LANES - 1)),
                                   ir.Constant(_I64, LANES))
            entry = builder.block
            outer = builder.append_basic_block('matvec.outer')
            dispatch = builder.append_basic_block('matvec.dispatch')
            latch = builder.append_basic_block('matvec.latch')
            finish = builder.append_basic_block('matvec.finish')
            zero = ir.Constant(_VEC, [0.0] * LANES)
            builder.branch(outer)
            builder.position_at_end(outer)
            done_v = builder.phi(_I64)         # registers (LANES rows each) done
            total = builder.phi(_VEC)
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
                                              _VEC.as_pointer())
                    builder.store(sums[k], address, align=8)
                latch_in.append((subtotal, builder.block))
                builder.branch(latch)
            builder.position_at_end(latch)
            merged = builder.phi(_VEC)
            merged.add_incoming(total, dispatch)   # unreachable default: count is 1..8
            for value, block in latch_in:
                merged.add_incoming(value, block)
            done_v.add_incoming(builder.add(done_v, count_v), latch)
            total.add_incoming(merged, latch)
            builder.branch(outer)
            builder.position_at_end(finish)
            # the lanes' sum by halves (a tree, not a chain of LANES - 1 additions)
            width = LANES
            while width > 1:
                width //= 2
                upper = builder.shuffle_vector(
                    total, ir.Constant(_VEC, ir.Undefined),
                    ir.Constant(ir.VectorType(_I32, LANES),
                                [width + (i % width) for i in range(LANES)]))
                total = builder.fadd(total, upper)
            return builder.extract_element(total, ir.Constant(_I32, 0))

        return sig, codegen

    def _matvec_impl(f, fbase, stride, z, zbase, ncols, y, ybase, nrows):
        """Return the compiled body of :func:`matvec` (for its overloads)."""
        def impl(f, fbase, stride, z, zbase, ncols, y, ybase, nrows):
            return _matvec_simd(f, fbase, stride, z, zbase, ncols, y, ybase, nrows)
        return impl

    overload(matvec)(_matvec_impl)
    overload(matvec_inline, inline='always')(_matvec_impl)

    @intrinsic
    def _copy_simd(typingctx, src, sbase, dst, dbase, count):
        """Type and emit the compiled body of :func:`copy` (same arguments)."""
        if not all(isinstance(a, types.Array) and a.ndim == 1 and a.dtype == types.float64
                   and a.layout == 'C' for a in (src, dst)):
            return None
        if not all(isinstance(i, types.Integer) for i in (sbase, dbase, count)):
            return None
        sig = types.void(src, sbase, dst, dbase, count)

        def codegen(context, builder, signature, args):
            tys = signature.args
            sa = context.make_array(tys[0])(context, builder, args[0])
            da = context.make_array(tys[2])(context, builder, args[2])
            sptr = builder.gep(sa.data, [context.cast(builder, args[1], tys[1], types.int64)])
            dptr = builder.gep(da.data, [context.cast(builder, args[3], tys[3], types.int64)])
            count_v = context.cast(builder, args[4], tys[4], types.int64)
            # whole vectors, then the rest one by one
            at, _, head, body, done = _open_loop(builder, 'copy.vectors', ir.Constant(_I64, 0))
            nxt = builder.add(at, ir.Constant(_I64, LANES))
            builder.cbranch(builder.icmp_signed('<=', nxt, count_v), body, done)
            builder.position_at_end(body)
            value = builder.load(builder.bitcast(builder.gep(sptr, [at]), _VEC.as_pointer()),
                                 align=8)
            builder.store(value, builder.bitcast(builder.gep(dptr, [at]), _VEC.as_pointer()),
                          align=8)
            at.add_incoming(nxt, body)
            builder.branch(head)
            builder.position_at_end(done)
            rest, _, head, body, done = _open_loop(builder, 'copy.scalars', at)
            builder.cbranch(builder.icmp_signed('<', rest, count_v), body, done)
            builder.position_at_end(body)
            builder.store(builder.load(builder.gep(sptr, [rest])), builder.gep(dptr, [rest]))
            rest.add_incoming(builder.add(rest, ir.Constant(_I64, 1)), body)
            builder.branch(head)
            builder.position_at_end(done)
            return context.get_dummy_value()

        return sig, codegen

    @overload(copy, inline='always')
    def _copy_impl(src, sbase, dst, dbase, count):
        """Return the compiled body of :func:`copy`."""
        def impl(src, sbase, dst, dbase, count):
            _copy_simd(src, sbase, dst, dbase, count)
        return impl
