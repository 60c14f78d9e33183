"""
The steps of the five inverses: what ``J^-1 (g - e)`` means for each method.

lm and dls solve damped normal equations by Cholesky, pinv and svd go through the SVD,
transpose is J^T r scaled along the residual. Calls ``linalg`` and ``codes``.
"""

from ik_node.core import kernel_cache
from ik_node.core.kernel.codes import DLS, LM, PINV, SVD
from ik_node.core.kernel.linalg import cholesky_solve, singular_value_decomposition, SVD_RESOLUTION
from numba import njit

kernel_cache.register()

# lm's damping is ERROR_DAMPING * E + damping^2 (Sugihara 2011 uses E + w): a tenth of
# E damps less far from the goal, which saves about a fifth of the iterations.
ERROR_DAMPING = 0.1


@njit(cache=True, nogil=True, inline='always')
def _svd_step(jacobian_rows, residual, cutoff, damping_squared, columns, rotations, singular,
              delta):
    """
    Write delta = W diag(f(s)) V^T r from the SVD, with f(s) = 1/(s^2 + lambda^2).

    Singular values at or below ``cutoff`` (a fraction of the largest), or below the
    SVD's resolution, count as 0: their direction is dropped.
    """
    singular_value_decomposition(jacobian_rows, columns, rotations, singular)
    largest = 0.0
    for j in range(len(singular)):
        largest = max(largest, singular[j])
    floor = max(cutoff, SVD_RESOLUTION) * largest
    delta[:] = 0.0
    for j in range(len(singular)):
        if not singular[j] > floor:
            continue
        projection = 0.0
        for i in range(len(residual)):
            projection += rotations[i, j] * residual[i]
        factor = projection / (singular[j] * singular[j] + damping_squared)
        for i in range(len(delta)):
            delta[i] += columns[i, j] * factor


@njit(cache=True, nogil=True, inline='always')
def _damped_step(jacobian_rows, residual, damping_squared, scratch, delta):
    """Write delta = J^T (J J^T + lambda^2 I)^-1 r, solved in the small task space."""
    columns, rotations, singular, gram, factor, solution = scratch
    rows, length = jacobian_rows.shape
    for i in range(rows):
        for j in range(i + 1):
            total = 0.0
            for k in range(length):
                total += jacobian_rows[i, k] * jacobian_rows[j, k]
            gram[i, j] = gram[j, i] = total
        gram[i, i] += damping_squared
    if not cholesky_solve(gram, residual, factor, solution):
        # Too close to singular for Cholesky in floating point: the SVD is exact there.
        _svd_step(jacobian_rows, residual, 0.0, damping_squared, columns, rotations, singular,
                  delta)
        return
    for k in range(length):
        total = 0.0
        for i in range(rows):
            total += jacobian_rows[i, k] * solution[i]
        delta[k] = total


@njit(cache=True, nogil=True, inline='always')
def _transpose_step(jacobian_rows, residual, delta):
    """Write Buss' delta = alpha J^T r, alpha = <r, J J^T r> / |J J^T r|^2."""
    rows, length = jacobian_rows.shape
    for k in range(length):
        total = 0.0
        for i in range(rows):
            total += jacobian_rows[i, k] * residual[i]
        delta[k] = total
    numerator = denominator = 0.0
    for i in range(rows):
        image = 0.0
        for k in range(length):
            image += jacobian_rows[i, k] * delta[k]
        numerator += residual[i] * image
        denominator += image * image
    alpha = numerator / denominator if denominator > 0.0 else 0.0
    for k in range(length):
        delta[k] *= alpha


@njit(cache=True, nogil=True, **kernel_cache.UNCOUNTED)
def newton_step(method, jacobian_rows, residual, cost, damping, cutoff, scratch, delta):
    """
    Write the step delta = J^-1 r of ``method`` (LM, DLS, PINV, SVD or TRANSPOSE).

    :param method: method code
    :param jacobian_rows: (m, n) Jacobian
    :param residual: (m,) g - e
    :param cost: |g - e|^2 / 2, for lm's damping
    :param damping: the damping setting in [m]
    :param cutoff: svd's singular value cutoff, a fraction of the largest
    :param scratch: (columns, rotations, singular, gram, factor, solution) scratch arrays,
        shaped (n, m), (m, m), (m,), (m, m), (m, m), (m,)
    :param delta: (n,) result in [rad] or [m]
    """
    if method == LM:
        # Sugihara (2011): damping that shrinks with the error keeps Newton's quadratic
        # convergence near a solution and stays bounded at singularities.
        _damped_step(jacobian_rows, residual, ERROR_DAMPING * cost + damping * damping,
                     scratch, delta)
    elif method == DLS:
        _damped_step(jacobian_rows, residual, damping * damping, scratch, delta)
    elif method == PINV:
        # No cutoff of its own: only the SVD's resolution drops singular values.
        _svd_step(jacobian_rows, residual, 0.0, 0.0, scratch[0], scratch[1], scratch[2],
                  delta)
    elif method == SVD:
        _svd_step(jacobian_rows, residual, cutoff, 0.0, scratch[0], scratch[1], scratch[2],
                  delta)
    else:
        _transpose_step(jacobian_rows, residual, delta)
