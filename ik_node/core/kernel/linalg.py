"""
The factorizations: Cholesky solve, one-sided Jacobi SVD and the Gram matrix M M^T.

Small dense matrices (at most 6 x n), in place, without allocation. Calls nothing.
"""

import math

from ik_node.core import kernel_cache
from numba import njit

kernel_cache.register()

# The SVD's resolution: Jacobi sweeps end when every pair of columns is orthogonal to
# this relative precision (a bound near machine epsilon is often never met, and costs
# sweeps), so singular values below it, relative to the largest, are rounding noise and
# count as 0 for every method.
SVD_RESOLUTION = 1e-13
_JACOBI_SWEEPS = 30


@njit(cache=True, nogil=True, inline='always')
def cholesky_solve(matrix, right, factor, out):
    """
    Solve ``matrix @ out = right`` for a symmetric positive definite (m, m) ``matrix``.

    :param matrix: (m, m) symmetric matrix
    :param right: (m,) right-hand side
    :param factor: (m, m) scratch for the lower Cholesky factor
    :param out: (m,) result
    :return: False when ``matrix`` is not numerically positive definite (out undefined)
    """
    size = len(right)
    for row in range(size):
        for column in range(row + 1):
            total = matrix[row, column]
            for k in range(column):
                total -= factor[row, k] * factor[column, k]
            if row == column:
                if not total > 1e-300:
                    return False
                factor[row, row] = math.sqrt(total)
            else:
                factor[row, column] = total / factor[column, column]
    for row in range(size):
        total = right[row]
        for k in range(row):
            total -= factor[row, k] * out[k]
        out[row] = total / factor[row, row]
    for row in range(size - 1, -1, -1):
        total = out[row]
        for k in range(row + 1, size):
            total -= factor[k, row] * out[k]
        out[row] = total / factor[row, row]
    return True


@njit(cache=True, nogil=True, **kernel_cache.UNCOUNTED)
def singular_value_decomposition(matrix, columns, rotations, singular):
    """
    Factor a short, wide (m, n) ``matrix`` as V diag(s) (W / s)^T by one-sided Jacobi.

    Plane rotations V make the m columns of W = matrix^T V orthogonal (Hestenes 1958);
    then matrix = V W^T, the column norms of W are the singular values and W / s the
    right singular vectors. It works on the n-long columns of J^T, so its cost is
    O(m^2 n) per sweep, and it is accurate for singular matrices too.

    :param matrix: (m, n) matrix, m small (the goal rows)
    :param columns: (n, m) result W
    :param rotations: (m, m) result V, orthogonal: the left singular vectors
    :param singular: (m,) result s: the singular values, unsorted
    """
    rows, length = matrix.shape
    for i in range(length):
        for j in range(rows):
            columns[i, j] = matrix[j, i]
    for i in range(rows):
        for j in range(rows):
            rotations[i, j] = 1.0 if i == j else 0.0
    # A column whose norm is rounding noise beside the largest is a zero singular value:
    # rotating it against the others would never converge.
    negligible = 0.0
    for i in range(length):
        for j in range(rows):
            negligible = max(negligible, columns[i, j] * columns[i, j])
    negligible *= length * SVD_RESOLUTION * SVD_RESOLUTION
    for _ in range(_JACOBI_SWEEPS):
        rotated = False
        for p in range(rows - 1):
            for r in range(p + 1, rows):
                alpha = beta = gamma = 0.0
                for i in range(length):
                    alpha += columns[i, p] * columns[i, p]
                    beta += columns[i, r] * columns[i, r]
                    gamma += columns[i, p] * columns[i, r]
                if alpha <= negligible or beta <= negligible or \
                        abs(gamma) <= SVD_RESOLUTION * math.sqrt(alpha * beta):
                    continue
                rotated = True
                zeta = (beta - alpha) / (2.0 * gamma)
                tangent = math.copysign(1.0, zeta) / (abs(zeta) + math.sqrt(1.0 + zeta * zeta))
                cosine = 1.0 / math.sqrt(1.0 + tangent * tangent)
                sine = cosine * tangent
                for i in range(length):
                    wp, wr = columns[i, p], columns[i, r]
                    columns[i, p] = cosine * wp - sine * wr
                    columns[i, r] = sine * wp + cosine * wr
                for i in range(rows):
                    vp, vr = rotations[i, p], rotations[i, r]
                    rotations[i, p] = cosine * vp - sine * vr
                    rotations[i, r] = sine * vp + cosine * vr
        if not rotated:
            break
    for j in range(rows):
        total = 0.0
        for i in range(length):
            total += columns[i, j] * columns[i, j]
        singular[j] = math.sqrt(total)


@njit(cache=True, nogil=True, inline='always')
def gram_matrix(matrix, rows, out):
    """Write the (rows, rows) matrix M M^T of the first ``rows`` rows of ``matrix``."""
    for a in range(rows):
        for b in range(a + 1):
            total = 0.0
            for c in range(matrix.shape[1]):
                total += matrix[a, c] * matrix[b, c]
            out[a, b], out[b, a] = total, total
