"""The explicit SIMD products of the exact engine against numpy's matrix products."""

import numpy as np
import pytest

from rattle_sim.jit import borrowed, HAVE_NUMBA, njit
from rattle_sim.solve.simd import column_groups, copy, LANES, matvec, matvec_inline
from rattle_sim.solve.simd import matvec_split, MAX_GROUPS, outside, padded_rows, rotate
from rattle_sim.solve.simd import sign_flips


@njit
def _compiled(f, fbase, stride, z, zbase, ncols, y, ybase, nrows):
    """Run the compiled products (both forms) from compiled code; return both sums."""
    y2 = y.copy()
    s1 = matvec(f, fbase, stride, z, zbase, ncols, y, ybase, nrows)
    s2 = matvec_inline(f, fbase, stride, z, zbase, ncols, y2, ybase, nrows)
    return s1, s2, y2


def _case(nrows: int, ncols: int, seed: int) -> tuple:
    """Return a column-major padded matrix M (nrows x ncols) inside a larger flat array."""
    rng = np.random.default_rng(seed)
    stride = padded_rows(nrows) + LANES          # columns further apart than their rows
    fbase = 3 * stride
    f = rng.standard_normal(fbase + ncols * stride + 7)
    z = rng.standard_normal(ncols + 5)
    m = f[fbase:fbase + ncols * stride].reshape(ncols, stride).T   # (stride, ncols)
    return f, fbase, stride, z, m


@pytest.mark.parametrize('ncols', [1, 2, 3, 4, 5, 7, 8, 9, 23])
@pytest.mark.parametrize('nrows', [1, 3, 4, 5, 12, 24, 27, 32, 33, 41, 64, 70])
def test_matvec_is_numpys_product_with_its_padding_rows(nrows: int, ncols: int) -> None:
    """Every padded row is M z, nothing outside them is written; the sum is theirs.

    Column counts below, at and above the column groups' width exercise the grouped
    loop, its tail and both together.
    """
    f, fbase, stride, z, m = _case(nrows, ncols, nrows)
    rows = padded_rows(nrows)
    zbase, ybase = 2, 3
    expected = m[:rows] @ z[zbase:zbase + ncols]
    y = np.full(ybase + rows + 4, 7.5)
    if HAVE_NUMBA:
        s1, s2, y2 = _compiled(f, fbase, stride, z, zbase, ncols, y, ybase, nrows)
        np.testing.assert_allclose(y2, y, rtol=0, atol=0)
        assert s2 == pytest.approx(s1, rel=1e-14)
    else:
        s1 = matvec(f, fbase, stride, z, zbase, ncols, y, ybase, nrows)
    np.testing.assert_allclose(y[ybase:ybase + rows], expected, rtol=1e-13, atol=1e-13)
    assert np.all(y[:ybase] == 7.5) and np.all(y[ybase + rows:] == 7.5)
    assert s1 == pytest.approx(float(np.sum(expected)), rel=1e-12, abs=1e-12)
    # called from Python, it is numpy's product
    y_py = np.full_like(y, 7.5)
    s_py = matvec(f, fbase, stride, z, zbase, ncols, y_py, ybase, nrows)
    np.testing.assert_allclose(y_py[ybase:ybase + rows], expected, rtol=1e-13, atol=1e-13)
    assert np.all(y_py[:ybase] == 7.5) and np.all(y_py[ybase + rows:] == 7.5)
    assert s_py == pytest.approx(float(np.sum(expected)), rel=1e-12, abs=1e-12)


def test_matvec_sum_flags_a_non_finite_entry() -> None:
    """A NaN or infinity in the product makes the returned sum non-finite."""
    f, fbase, stride, z, _ = _case(10, 6, 1)
    y = np.zeros(padded_rows(10))
    f[fbase + 2 * stride + 5] = np.inf
    result = _compiled(f, fbase, stride, z, 0, 6, y, 0, 10)[0] if HAVE_NUMBA else \
        matvec(f, fbase, stride, z, 0, 6, y, 0, 10)
    assert not np.isfinite(result)
    assert not np.isfinite(y[5])


def test_matvec_of_no_column_is_zero() -> None:
    """No column: the padded rows are zero."""
    f, fbase, stride, z, _ = _case(6, 0, 2)
    y = np.full(padded_rows(6), 3.0)
    result = _compiled(f, fbase, stride, z, 0, 0, y, 0, 6)[0] if HAVE_NUMBA else \
        matvec(f, fbase, stride, z, 0, 0, y, 0, 6)
    assert result == 0.0 and np.all(y == 0.0)


def test_column_groups_fit_the_accumulator_registers() -> None:
    """A pass keeps at most MAX_GROUPS groups and at least one, and shrinks them as rows grow."""
    groups = [column_groups(r) for r in range(1, 9)]
    assert groups[0] == MAX_GROUPS and min(groups) >= 1
    assert all(a >= b for a, b in zip(groups, groups[1:]))


@njit
def _copied(src, sbase, dst, dbase, count):
    """Run the compiled copy."""
    copy(src, sbase, dst, dbase, count)


@pytest.mark.parametrize('count', [0, 1, 3, 4, 7, 8, 9, 17, 24])
def test_copy_moves_exactly_its_entries(count: int) -> None:
    """The entries land at the offset, in order; nothing around them changes."""
    rng = np.random.default_rng(count)
    src = rng.standard_normal(40)
    for run in (_copied, copy):
        dst = np.full(50, -3.0)
        run(src, 5, dst, 11, count)
        np.testing.assert_array_equal(dst[11:11 + count], src[5:5 + count])
        assert np.all(dst[:11] == -3.0) and np.all(dst[11 + count:] == -3.0)


@njit
def _through_borrowed(arrays, value):
    """Write through borrowed views of a tuple's arrays; return their sums."""
    a, scale, b = borrowed(arrays)
    view = a[1:3]
    view[0] = value
    b[0] = scale
    return a.sum() + b.sum()


def test_borrowed_arrays_are_the_callers_memory() -> None:
    """Borrowed arrays (and slices of them) read and write the caller's arrays."""
    a = np.arange(5.0)
    b = np.zeros(2)
    expected = 0.0 + 7.5 + 2.0 + 3.0 + 4.0 + 2.5
    assert _through_borrowed((a, 2.5, b), 7.5) == pytest.approx(expected)
    assert a[1] == 7.5 and b[0] == 2.5
    assert borrowed(a) is a


@njit
def _split(f, fbase, stride, za, zabase, na, zb, zbbase, nb, y, ybase, nrows):
    """Run the compiled split product."""
    return matvec_split(f, fbase, stride, za, zabase, na, zb, zbbase, nb, y, ybase, nrows)


@pytest.mark.parametrize('na,nb', [(10, 13), (0, 5), (3, 0), (7, 9), (1, 1)])
@pytest.mark.parametrize('nrows', [3, 13, 24, 70])
def test_split_product_is_the_product_of_the_joined_vector(nrows: int, na: int,
                                                           nb: int) -> None:
    """[za, zb] times M: za's columns first in M, zb's after them; padding rows too."""
    f, fbase, stride, z, m = _case(nrows, na + nb, 7 * nrows + na)
    rng = np.random.default_rng(na + 3 * nb)
    za, zb = rng.standard_normal(na + 4), rng.standard_normal(nb + 3)
    rows = padded_rows(nrows)
    expected = m[:rows] @ np.concatenate((za[1:1 + na], zb[2:2 + nb]))
    for run in (_split, matvec_split):
        y = np.full(rows + 6, 7.5)
        total = run(f, fbase, stride, za, 1, na, zb, 2, nb, y, 3, nrows)
        np.testing.assert_allclose(y[3:3 + rows], expected, rtol=1e-13, atol=1e-13)
        assert np.all(y[:3] == 7.5) and np.all(y[3 + rows:] == 7.5)
        assert total == pytest.approx(float(np.sum(expected)), rel=1e-12, abs=1e-12)


@njit
def _outside(y, ybase, lo, hi, count):
    """Run the compiled bounds test."""
    return outside(y, ybase, lo, hi, count)


@njit
def _flips(y, ybase, yp, ypbase, mask, count):
    """Run the compiled sign test."""
    return sign_flips(y, ybase, yp, ypbase, mask, count)


@pytest.mark.parametrize('count', [1, 5, 8, 13, 17])
def test_outside_fires_on_each_row_strictly_beyond_its_bounds(count: int) -> None:
    """One row above hi or below lo fires, on each row, and a NaN or infinity; a bound does not."""
    rows = padded_rows(count)
    lo, hi = np.full(rows, -1.0), np.full(rows, 2.0)
    for run in (_outside, outside):
        y = np.zeros(rows + 5)
        assert not run(y, 2, lo, hi, count)
        for r in range(rows):
            for value, fires in ((2.0, False), (-1.0, False), (2.5, True), (-1.5, True),
                                 (np.nan, True), (np.inf, True), (-np.inf, True)):
                y[:] = 0.0
                y[2 + r] = value
                assert run(y, 2, lo, hi, count) is fires, (r, value)
        y[:] = np.nan     # beyond its bounds, but outside the rows tested
        y[2:2 + rows] = 0.0
        assert not run(y, 2, lo, hi, count)
        unbounded = np.full(rows, np.inf)
        y[2:2 + rows] = 1e300
        assert not run(y, 2, -unbounded, unbounded, count)


@pytest.mark.parametrize('count', [1, 5, 8, 13, 17])
def test_sign_flips_finds_a_strict_change_of_sign_on_a_masked_row(count: int) -> None:
    """A change of sign fires only on a row of the mask; a zero on either side does not."""
    rows = padded_rows(count)
    for run in (_flips, sign_flips):
        yp = np.ones(rows + 3)
        y = np.ones(rows + 4)
        mask = np.zeros(rows)
        assert not run(y, 1, yp, 0, mask, count)
        for r in range(rows):
            y[:] = 1.0
            y[1 + r] = -2.0
            mask[:] = 1.0
            mask[r] = 0.0
            assert not run(y, 1, yp, 0, mask, count)
            mask[r] = 1.0
            assert run(y, 1, yp, 0, mask, count)
            y[1 + r] = 0.0
            assert not run(y, 1, yp, 0, mask, count)


@njit
def _rotated(q, qbase, count, cr, ci, rbase):
    """Run the compiled rotation."""
    rotate(q, qbase, count, cr, ci, rbase)


@pytest.mark.parametrize('count', [0, 1, 3, 6, 8, 9, 17])
def test_rotate_multiplies_each_complex_entry_and_nothing_else(count: int) -> None:
    """q_k (c_k + i s_k) for each k < count, as complex numbers; the entries around stay."""
    rng = np.random.default_rng(count)
    q = rng.standard_normal(2 * count + 12)
    cr, ci = rng.standard_normal(count + 5), rng.standard_normal(count + 5)
    expected = (q[3:3 + count] + 1j * q[3 + count:3 + 2 * count]) * (cr[2:2 + count]
                                                                     + 1j * ci[2:2 + count])
    for run in (_rotated, rotate):
        out = q.copy()
        run(out, 3, count, cr, ci, 2)
        np.testing.assert_allclose(out[3:3 + count], expected.real, rtol=1e-14, atol=1e-15)
        np.testing.assert_allclose(out[3 + count:3 + 2 * count], expected.imag, rtol=1e-14,
                                   atol=1e-15)
        np.testing.assert_array_equal(out[:3], q[:3])
        np.testing.assert_array_equal(out[3 + 2 * count:], q[3 + 2 * count:])
