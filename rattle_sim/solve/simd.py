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

:func:`matvec_split` is the cruise's product: its vector comes in two parts, the columns
that need the last step's result last, so that the rest of the product (the forcing)
runs while that result is still in flight.  :func:`outside` and :func:`sign_flips` test
a block of rows against bounds, and two blocks for a change of sign, a vector at a time.

Called from Python (or with numba absent) each runs the same operation in numpy, so the
kernels stay runnable as plain Python.
"""

import numpy as np

from rattle_sim.jit import HAVE_NUMBA

__all__ = ['aligned_zeros', 'copy', 'LANES', 'matvec', 'matvec_inline', 'matvec_split', 'outside',
           'padded_rows', 'rotate', 'sign_flips']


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


def aligned_zeros(shape) -> np.ndarray:
    """Return float64 zeros of ``shape`` (an int or a tuple) starting a 64-byte cache line.

    The SIMD products load whole vectors of a column (columns padded to whole vectors): a
    load split across two cache lines costs two, and numpy aligns only to 16 bytes.
    """
    size = int(np.prod(shape))
    block = np.zeros(size + 8)
    start = (-block.ctypes.data % 64) // 8
    return block[start:start + size].reshape(shape)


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
    return matvec_split(f, fbase, stride, z, zbase, ncols, z, zbase, 0, y, ybase, nrows)


def copy(src, sbase, dst, dbase, count):
    """Set ``dst[dbase:dbase + count] = src[sbase:sbase + count]`` (float64, contiguous).

    Compiled, it is vector moves with the offsets taken as they are, the last one masked
    to the entries left: an indexed loop whose offsets numba cannot prove non-negative
    gets a wrap-around test per entry, which LLVM vectorizes into gathers and scatters.
    """
    dst[dbase:dbase + count] = src[sbase:sbase + count]


def matvec_inline(f, fbase, stride, z, zbase, ncols, y, ybase, nrows):
    """Do what :func:`matvec` does, its code emitted at the call site (no call).

    For the kernels' hot paths: a call passes every array's fields on the stack (measured:
    5-7 % of an event-heavy run), and each call site of this one compiles the whole
    product again.
    """
    return matvec(f, fbase, stride, z, zbase, ncols, y, ybase, nrows)


def matvec_split(f, fbase, stride, za, zabase, na, zb, zbbase, nb, y, ybase, nrows):
    """Do what :func:`matvec` does for the vector ``[za[zabase:][:na], zb[zbbase:][:nb]]``.

    The columns of ``zb`` are summed first, those of ``za`` last: where ``za`` is the
    result of the product before (a step's state) and ``zb`` is known early (the
    forcing), only the ``za`` columns wait for it.  Emitted at the call site, as
    :func:`matvec_inline`.
    """
    rows = padded_rows(nrows)
    block = f[fbase:fbase + (na + nb) * stride].reshape(na + nb, stride)[:, :rows]
    z = np.concatenate((za[zabase:zabase + na], zb[zbbase:zbbase + nb]))
    out = z @ block if na + nb > 0 else np.zeros(rows)
    y[ybase:ybase + rows] = out
    return float(np.sum(out))


def outside(y, ybase, lo, hi, count):
    """Return True if some ``y[ybase + r]`` is above ``hi[r]``, below ``lo[r]`` or not finite.

    ``r`` runs over ``count`` rounded up to a multiple of :data:`LANES` (``lo`` and ``hi``
    hold the padding: -inf and inf).  A NaN or an infinity is outside on every row, so
    that the test also guards the rows' finiteness.
    """
    rows = padded_rows(count)
    values = y[ybase:ybase + rows]
    return bool(np.any((values > hi[:rows]) | (values < lo[:rows]) | ~np.isfinite(values)))


def rotate(q, qbase, count, cr, ci, rbase):
    """Multiply ``count`` complex numbers by others, in place, a vector at a time.

    ``q`` holds the real parts from ``qbase`` and the imaginary parts right after them
    (``count`` each); ``cr`` and ``ci`` the multipliers' real and imaginary parts from
    ``rbase``.  Compiled, the last vector's lanes past ``count`` are masked off: nothing
    beyond the entries is read or written.
    """
    a = q[qbase:qbase + count].copy()
    b = q[qbase + count:qbase + 2 * count].copy()
    c = cr[rbase:rbase + count]
    s = ci[rbase:rbase + count]
    q[qbase:qbase + count] = a * c - b * s
    q[qbase + count:qbase + 2 * count] = a * s + b * c


def sign_flips(y, ybase, yp, ypbase, mask, count):
    """Return True if some ``y[ybase + r] * yp[ypbase + r] * mask[r]`` is negative.

    With ``mask`` 1 on the rows tested and 0 elsewhere: a strict change of sign between
    two blocks of rows (``r`` as in :func:`outside`).
    """
    rows = padded_rows(count)
    return bool(np.any(y[ybase:ybase + rows] * yp[ypbase:ypbase + rows] * mask[:rows] < 0.0))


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

    def _pass(builder, fma, segments, count, total):
        """Emit one pass over the columns for ``count`` registers; return (sums, total).

        ``segments``: (matrix pointer, vector pointer, columns) in the order summed.  The
        columns of each go :func:`column_groups` at a time, each group into its own
        registers, then one at a time into the first group's; the groups are summed at
        the end.
        """
        zero = ir.Constant(_VEC, [0.0] * LANES)
        groups = [[zero] * count for _ in range(column_groups(count))]
        for fptr, zptr, ncols, stride in segments:
            col = ir.Constant(_I64, 0)
            if len(groups) > 1:
                col, groups = _column_loop(builder, fma, fptr, zptr, ncols, stride, col, groups)
            _, (first,) = _column_loop(builder, fma, fptr, zptr, ncols, stride, col,
                                       groups[:1])
            groups = [first] + groups[1:]

        result = []
        for k in range(count):
            parts = [group[k] for group in groups]
            while len(parts) > 1:   # a balanced sum
                parts = [builder.fadd(parts[i], parts[i + 1]) if i + 1 < len(parts)
                         else parts[i] for i in range(0, len(parts), 2)]
            result.append(parts[0])
            total = builder.fadd(total, parts[0])
        return result, total

    def _emit_product(builder, yptr, nrows_v, fptr, segments):
        """Emit ``y = sum over segments``, padded rows, in passes; return the rows' sum.

        ``segments``: (column offset, vector pointer, columns, stride) per part of the
        vector, in the order summed; the matrix columns of a part start at ``fptr`` plus
        its column offset times its stride.
        """
        fma = cgutils.get_or_insert_function(
            builder.module, ir.FunctionType(_VEC, [_VEC] * 3), f'llvm.fma.v{LANES}f64')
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
        pass_y = builder.gep(yptr, [offset])
        pass_segments = [(builder.gep(fptr, [builder.add(builder.mul(first, stride), offset)]),
                          zptr, ncols, stride) for first, zptr, ncols, stride in segments]
        switch = builder.switch(count_v, latch)
        latch_in = []
        for count in range(1, PASS_VECTORS + 1):
            block = builder.append_basic_block(f'matvec.pass{count}')
            switch.add_case(ir.Constant(_I64, count), block)
            builder.position_at_end(block)
            sums, subtotal = _pass(builder, fma, pass_segments, count, total)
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

    def _float_arrays(*arrays):
        """Return True if every argument is a contiguous 1-d float64 array."""
        return all(isinstance(a, types.Array) and a.ndim == 1 and a.dtype == types.float64
                   and a.layout == 'C' for a in arrays)

    def _integers(*values):
        """Return True if every argument is an integer."""
        return all(isinstance(i, types.Integer) for i in values)

    def _pointer(context, builder, array_type, array, base_type, base):
        """Return the data pointer of a 1-d array advanced by ``base`` entries."""
        data = context.make_array(array_type)(context, builder, array).data
        return builder.gep(data, [context.cast(builder, base, base_type, types.int64)])

    @intrinsic
    def _matvec_split_simd(typingctx, f, fbase, stride, za, zabase, na, zb, zbbase, nb, y,
                           ybase, nrows):
        """Type and emit the compiled body of :func:`matvec_split` (same arguments)."""
        if not (_float_arrays(f, za, zb, y)
                and _integers(fbase, stride, zabase, na, zbbase, nb, ybase, nrows)):
            return None
        sig = types.float64(f, fbase, stride, za, zabase, na, zb, zbbase, nb, y, ybase, nrows)

        def codegen(context, builder, signature, args):
            tys = signature.args

            def as_i64(index):
                return context.cast(builder, args[index], tys[index], types.int64)

            fptr = _pointer(context, builder, tys[0], args[0], tys[1], args[1])
            zaptr = _pointer(context, builder, tys[3], args[3], tys[4], args[4])
            zbptr = _pointer(context, builder, tys[6], args[6], tys[7], args[7])
            yptr = _pointer(context, builder, tys[9], args[9], tys[10], args[10])
            stride_v, na_v = as_i64(2), as_i64(5)
            segments = [(na_v, zbptr, as_i64(8), stride_v),
                        (ir.Constant(_I64, 0), zaptr, na_v, stride_v)]
            return _emit_product(builder, yptr, as_i64(11), fptr, segments)

        return sig, codegen

    def _matvec_impl(f, fbase, stride, z, zbase, ncols, y, ybase, nrows):
        """Return the compiled body of :func:`matvec` (a split product, its second part empty)."""
        def impl(f, fbase, stride, z, zbase, ncols, y, ybase, nrows):
            return _matvec_split_simd(f, fbase, stride, z, zbase, ncols, z, zbase, 0, y, ybase,
                                      nrows)
        return impl

    overload(matvec)(_matvec_impl)
    overload(matvec_inline, inline='always')(_matvec_impl)

    @overload(matvec_split, inline='always')
    def _matvec_split_impl(f, fbase, stride, za, zabase, na, zb, zbbase, nb, y, ybase, nrows):
        """Return the compiled body of :func:`matvec_split`."""
        def impl(f, fbase, stride, za, zabase, na, zb, zbbase, nb, y, ybase, nrows):
            return _matvec_split_simd(f, fbase, stride, za, zabase, na, zb, zbbase, nb, y,
                                      ybase, nrows)
        return impl

    def _any_lane(builder, flags):
        """Return an i1: some lane of the <LANES x i1> ``flags`` is set."""
        bits = builder.bitcast(flags, ir.IntType(LANES))
        return builder.icmp_unsigned('!=', bits, ir.Constant(ir.IntType(LANES), 0))

    def _vector_at(builder, pointer, at):
        """Return the vector load of LANES entries from ``pointer + at``."""
        return builder.load(builder.bitcast(builder.gep(pointer, [at]), _VEC.as_pointer()),
                            align=8)

    def _emit_any(builder, count_v, lane_test):
        """Emit a loop over whole vectors of ``count`` rows rounded up; return an i1 result.

        ``lane_test(at)`` returns the <LANES x i1> flags of the rows from ``at``.
        """
        vectors = builder.sdiv(builder.add(count_v, ir.Constant(_I64, LANES - 1)),
                               ir.Constant(_I64, LANES))
        end = builder.mul(vectors, ir.Constant(_I64, LANES))
        mask_type = ir.VectorType(ir.IntType(1), LANES)
        at, before, head, body, done = _open_loop(builder, 'any.vectors', ir.Constant(_I64, 0))
        flags = builder.phi(mask_type)
        flags.add_incoming(ir.Constant(mask_type, [0] * LANES), before)
        builder.cbranch(builder.icmp_signed('<', at, end), body, done)
        builder.position_at_end(body)
        new = builder.or_(flags, lane_test(at))
        at.add_incoming(builder.add(at, ir.Constant(_I64, LANES)), body)
        flags.add_incoming(new, body)
        builder.branch(head)
        builder.position_at_end(done)
        return _any_lane(builder, flags)

    @intrinsic
    def _outside_simd(typingctx, y, ybase, lo, hi, count):
        """Type and emit the compiled body of :func:`outside` (same arguments)."""
        if not (_float_arrays(y, lo, hi) and _integers(ybase, count)):
            return None
        sig = types.boolean(y, ybase, lo, hi, count)

        def codegen(context, builder, signature, args):
            tys = signature.args
            yptr = _pointer(context, builder, tys[0], args[0], tys[1], args[1])
            zero = ir.Constant(_I64, 0)
            loptr = _pointer(context, builder, tys[2], args[2], types.int64, zero)
            hiptr = _pointer(context, builder, tys[3], args[3], types.int64, zero)

            fabs = cgutils.get_or_insert_function(
                builder.module, ir.FunctionType(_VEC, [_VEC]), f'llvm.fabs.v{LANES}f64')
            infinity = ir.Constant(_VEC, [float('inf')] * LANES)

            def lane_test(at):
                value = _vector_at(builder, yptr, at)
                above = builder.fcmp_ordered('>', value, _vector_at(builder, hiptr, at))
                below = builder.fcmp_ordered('<', value, _vector_at(builder, loptr, at))
                # not (|value| < inf): NaN or an infinity
                infinite = builder.fcmp_unordered('>=', builder.call(fabs, [value]), infinity)
                return builder.or_(builder.or_(above, below), infinite)

            count_v = context.cast(builder, args[4], tys[4], types.int64)
            return _emit_any(builder, count_v, lane_test)

        return sig, codegen

    @overload(outside, inline='always')
    def _outside_impl(y, ybase, lo, hi, count):
        """Return the compiled body of :func:`outside`."""
        def impl(y, ybase, lo, hi, count):
            return _outside_simd(y, ybase, lo, hi, count)
        return impl

    @intrinsic
    def _sign_flips_simd(typingctx, y, ybase, yp, ypbase, mask, count):
        """Type and emit the compiled body of :func:`sign_flips` (same arguments)."""
        if not (_float_arrays(y, yp, mask) and _integers(ybase, ypbase, count)):
            return None
        sig = types.boolean(y, ybase, yp, ypbase, mask, count)

        def codegen(context, builder, signature, args):
            tys = signature.args
            yptr = _pointer(context, builder, tys[0], args[0], tys[1], args[1])
            ypptr = _pointer(context, builder, tys[2], args[2], tys[3], args[3])
            mptr = _pointer(context, builder, tys[4], args[4], types.int64,
                            ir.Constant(_I64, 0))
            zero = ir.Constant(_VEC, [0.0] * LANES)

            def lane_test(at):
                product = builder.fmul(builder.fmul(_vector_at(builder, yptr, at),
                                                    _vector_at(builder, ypptr, at)),
                                       _vector_at(builder, mptr, at))
                return builder.fcmp_ordered('<', product, zero)

            count_v = context.cast(builder, args[5], tys[5], types.int64)
            return _emit_any(builder, count_v, lane_test)

        return sig, codegen

    def _lanes_below(builder, count):
        """Return the <LANES x i1> mask of the lanes below ``count`` (an i64)."""
        lanes = ir.Constant(ir.VectorType(_I64, LANES), list(range(LANES)))
        splat = builder.shuffle_vector(
            builder.insert_element(ir.Constant(ir.VectorType(_I64, LANES), ir.Undefined),
                                   count, ir.Constant(_I32, 0)),
            ir.Constant(ir.VectorType(_I64, LANES), ir.Undefined),
            ir.Constant(ir.VectorType(_I32, LANES), [0] * LANES))
        return builder.icmp_signed('<', lanes, splat)

    def _masked_moves(builder):
        """Return LLVM's masked vector load and store, as functions of (pointer, mask).

        The load's masked-off lanes read as zero and touch no memory; so does the store's.
        """
        vec_ptr = _VEC.as_pointer()
        mask_type = ir.VectorType(ir.IntType(1), LANES)
        load = cgutils.get_or_insert_function(
            builder.module, ir.FunctionType(_VEC, [vec_ptr, _I32, mask_type, _VEC]),
            f'llvm.masked.load.v{LANES}f64.p0')
        store = cgutils.get_or_insert_function(
            builder.module, ir.FunctionType(ir.VoidType(), [_VEC, vec_ptr, _I32, mask_type]),
            f'llvm.masked.store.v{LANES}f64.p0')
        align = ir.Constant(_I32, 8)
        zero = ir.Constant(_VEC, [0.0] * LANES)

        def masked_load(pointer, mask):
            return builder.call(load, [builder.bitcast(pointer, vec_ptr), align, mask, zero])

        def masked_store(value, pointer, mask):
            builder.call(store, [value, builder.bitcast(pointer, vec_ptr), align, mask])

        return masked_load, masked_store

    @intrinsic
    def _rotate_simd(typingctx, q, qbase, count, cr, ci, rbase):
        """Type and emit the compiled body of :func:`rotate` (same arguments)."""
        if not (_float_arrays(q, cr, ci) and _integers(qbase, count, rbase)):
            return None
        sig = types.void(q, qbase, count, cr, ci, rbase)

        def codegen(context, builder, signature, args):
            tys = signature.args
            count_v = context.cast(builder, args[2], tys[2], types.int64)
            re_ptr = _pointer(context, builder, tys[0], args[0], tys[1], args[1])
            im_ptr = builder.gep(re_ptr, [count_v])
            cr_ptr = _pointer(context, builder, tys[3], args[3], tys[5], args[5])
            ci_ptr = _pointer(context, builder, tys[4], args[4], tys[5], args[5])
            masked_load, masked_store = _masked_moves(builder)
            fma = cgutils.get_or_insert_function(
                builder.module, ir.FunctionType(_VEC, [_VEC] * 3), f'llvm.fma.v{LANES}f64')
            at, _, head, body, done = _open_loop(builder, 'rotate.vectors', ir.Constant(_I64, 0))
            builder.cbranch(builder.icmp_signed('<', at, count_v), body, done)
            builder.position_at_end(body)
            mask = _lanes_below(builder, builder.sub(count_v, at))
            a = masked_load(builder.gep(re_ptr, [at]), mask)
            b = masked_load(builder.gep(im_ptr, [at]), mask)
            c = masked_load(builder.gep(cr_ptr, [at]), mask)
            s = masked_load(builder.gep(ci_ptr, [at]), mask)
            real = builder.call(fma, [a, c, builder.fneg(builder.fmul(b, s))])
            imag = builder.call(fma, [a, s, builder.fmul(b, c)])
            masked_store(real, builder.gep(re_ptr, [at]), mask)
            masked_store(imag, builder.gep(im_ptr, [at]), mask)
            at.add_incoming(builder.add(at, ir.Constant(_I64, LANES)), body)
            builder.branch(head)
            builder.position_at_end(done)
            return context.get_dummy_value()

        return sig, codegen

    @overload(rotate, inline='always')
    def _rotate_impl(q, qbase, count, cr, ci, rbase):
        """Return the compiled body of :func:`rotate`."""
        def impl(q, qbase, count, cr, ci, rbase):
            _rotate_simd(q, qbase, count, cr, ci, rbase)
        return impl

    @overload(sign_flips, inline='always')
    def _sign_flips_impl(y, ybase, yp, ypbase, mask, count):
        """Return the compiled body of :func:`sign_flips`."""
        def impl(y, ybase, yp, ypbase, mask, count):
            return _sign_flips_simd(y, ybase, yp, ypbase, mask, count)
        return impl

    @intrinsic
    def _copy_simd(typingctx, src, sbase, dst, dbase, count):
        """Type and emit the compiled body of :func:`copy` (same arguments)."""
        if not (_float_arrays(src, dst) and _integers(sbase, dbase, count)):
            return None
        sig = types.void(src, sbase, dst, dbase, count)

        def codegen(context, builder, signature, args):
            tys = signature.args
            sptr = _pointer(context, builder, tys[0], args[0], tys[1], args[1])
            dptr = _pointer(context, builder, tys[2], args[2], tys[3], args[3])
            count_v = context.cast(builder, args[4], tys[4], types.int64)
            # whole vectors, then the rest as one masked vector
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
            tail = builder.append_basic_block('copy.tail')
            finish = builder.append_basic_block('copy.done')
            builder.cbranch(builder.icmp_signed('<', at, count_v), tail, finish)
            builder.position_at_end(tail)
            mask = _lanes_below(builder, builder.sub(count_v, at))
            masked_load, masked_store = _masked_moves(builder)
            masked_store(masked_load(builder.gep(sptr, [at]), mask), builder.gep(dptr, [at]), mask)
            builder.branch(finish)
            builder.position_at_end(finish)
            return context.get_dummy_value()

        return sig, codegen

    @overload(copy, inline='always')
    def _copy_impl(src, sbase, dst, dbase, count):
        """Return the compiled body of :func:`copy`."""
        def impl(src, sbase, dst, dbase, count):
            _copy_simd(src, sbase, dst, dbase, count)
        return impl
