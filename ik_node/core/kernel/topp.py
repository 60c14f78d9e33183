"""
TOPP-RA on the natural cubic spline through a joint path's points, on a given grid.

Time-optimal path parameterization by reachability analysis (Pham and Pham 2018): the
spline (``spline_moments``, ``spline``), the largest controllable rate of each grid
point, and the forward pass of the largest path accelerations (``parameterize``), again
only where a change of bounds reaches. ``timing`` chooses the grid and checks the
controller's curve.

Calls nothing in the kernels.
"""

from ik_node.core import kernel_cache
from numba import njit
import numpy as np

kernel_cache.register()

# The squared path rate x = (ds/dt)^2 (s counts path points) stays below this, so a path
# whose points do not move still takes a finite, tiny time.
HIGHEST_RATE_SQUARED = 1e12
# A pass of TOPP-RA again after a change of bounds stops where its rates meet the old
# ones to this share (they meet where the profile runs along a bound, up to rounding).
_REJOINED = 1e-12


@njit(cache=True, nogil=True)
def spline_moments(positions):
    """
    Return the (count, n) second derivatives of the natural spline at the points.

    The natural cubic spline through the points in s = point index (unit spacing): per
    joint the knots' second derivatives M solve M[k-1] + 4 M[k] + M[k+1] =
    6 (q[k+1] - 2 q[k] + q[k-1]) with M = 0 at both ends (the Thomas algorithm).
    """
    count, dof = positions.shape
    segments = count - 1
    moments = np.zeros((count, dof))
    factor = np.empty(count)
    if segments < 2:
        return moments
    for j in range(dof):
        # Forward elimination over the interior knots 1 .. count - 2.
        factor[1] = 0.25
        moments[1, j] = 6.0 * (positions[2, j] - 2.0 * positions[1, j] + positions[0, j]) / 4.0
        for k in range(2, segments):
            pivot = 4.0 - factor[k - 1]
            factor[k] = 1.0 / pivot
            right = 6.0 * (positions[k + 1, j] - 2.0 * positions[k, j] + positions[k - 1, j])
            moments[k, j] = (right - moments[k - 1, j]) / pivot
        for k in range(segments - 2, 0, -1):
            moments[k, j] -= factor[k] * moments[k + 1, j]
    return moments


@njit(cache=True, nogil=True, **kernel_cache.UNCOUNTED)
def spline(positions, moments, grid, values, first, second):
    """
    Write q, q' and q'' of the natural spline at the grid's parameters (per unit of s).

    :param grid: (nodes,) path parameters s in [0, count - 1], ascending
    """
    segments = len(positions) - 1
    for node in range(len(grid)):
        k = min(int(grid[node]), segments - 1)
        t = grid[node] - k
        u = 1.0 - t
        for j in range(positions.shape[1]):
            q0, q1, m0, m1 = positions[k, j], positions[k + 1, j], moments[k, j], \
                moments[k + 1, j]
            values[node, j] = u * q0 + t * q1 + ((u ** 3 - u) * m0 + (t ** 3 - t) * m1) / 6.0
            first[node, j] = q1 - q0 + ((1.0 - 3.0 * u * u) * m0 + (3.0 * t * t - 1.0) * m1) / 6.0
            second[node, j] = u * m0 + t * m1


@njit(cache=True, nogil=True, **kernel_cache.UNCOUNTED)
def _push_bounds(first, second, k, acceleration, next_rate, step, lows, highs):
    """
    Write the bounds on u = d(x)/ds / 2 at grid point k, each linear in the rate x.

    Joint j's acceleration q' u + q'' x must lie within +-acceleration[j]; the next
    point's rate x + 2 u step within [0, next_rate]. Row i of ``lows`` is (alpha, beta)
    of u >= alpha + beta x, of ``highs`` (gamma, delta) of u <= gamma + delta x.

    :param step: the grid step to the next point, in s
    :return: the number of rows written (a joint with q' = 0 bounds x alone, not u)
    """
    half = 0.5 / step
    lows[0, 0], lows[0, 1] = 0.0, -half
    highs[0, 0], highs[0, 1] = next_rate * half, -half
    count = 1
    for j in range(first.shape[1]):
        slope, curve, limit = first[k, j], second[k, j], acceleration[j]
        if slope == 0.0:
            continue
        # One division, not three: divisions were most of a grid point's time.
        inverse = 1.0 / slope
        reach, beta = abs(limit * inverse), -curve * inverse
        lows[count, 0], lows[count, 1] = -reach, beta
        highs[count, 0], highs[count, 1] = reach, beta
        count += 1
    return count


@njit(cache=True, nogil=True, **kernel_cache.UNCOUNTED)
def _highest_controllable(first, second, k, max_velocity, acceleration, next_rate, step, lows,
                          highs):
    """
    Return the largest rate x at grid point k from which the next point's set is reached.

    The one-step set of TOPP-RA: the largest x with some u meeting every bound of
    ``_push_bounds`` and the velocity limits |q' sqrt(x)| <= v. Every lower bound on u
    and every upper bound is linear in x, so each pair bounds x linearly: exact, no LP.

    :param lows, highs: (n + 1, 2) scratch for ``_push_bounds``
    """
    best = HIGHEST_RATE_SQUARED
    for j in range(first.shape[1]):
        slope, curve = abs(first[k, j]), second[k, j]
        # Divide only where the bound is lower (the comparison costs a product).
        if slope > 0.0:
            if max_velocity[j] ** 2 < best * slope * slope:
                best = (max_velocity[j] / slope) ** 2
        elif curve != 0.0:
            best = min(best, acceleration[j] / abs(curve))
    count = _push_bounds(first, second, k, acceleration, next_rate, step, lows, highs)
    for a in range(count):
        for b in range(count):
            # alpha_a + beta_a x <= gamma_b + delta_b x
            grow = lows[a, 1] - highs[b, 1]
            if grow > 0.0 and highs[b, 0] - lows[a, 0] < best * grow:
                best = (highs[b, 0] - lows[a, 0]) / grow
    return max(best, 0.0)


@njit(cache=True, nogil=True)
def parameterize_scratch(dof):
    """Return the working arrays of ``parameterize`` for ``dof`` joints."""
    return np.empty(dof), np.empty((dof + 1, 2)), np.empty((dof + 1, 2))


@njit(cache=True, nogil=True, **kernel_cache.UNCOUNTED)
def parameterize(first, second, steps, max_velocity, acceleration, scale, low, high,
                 controllable, rates, pushes, scratch):
    """
    Write TOPP-RA's time-optimal squared rates x and path accelerations u on the grid.

    A backward pass finds, from the end at rest, the largest controllable rate at every
    point (``_highest_controllable``); a forward pass from rest takes at every point the
    largest u that keeps the next rate controllable. ``scale`` lowers the acceleration
    bounds of each step (the mending of ``timing.time_path``). After a change of ``scale`` on
    the steps ``low`` .. ``high`` only what it changes is computed again: the backward
    pass from ``high`` until a value below ``low`` is unchanged, the forward pass from
    the first change until a rate beyond ``high`` is unchanged (each pass's next value
    depends only on the one before and the step's own bounds).

    :param steps: (nodes,) the grid step from each point to the next, in s
    :param low, high: the grid steps whose scale changed; 0 and nodes - 1 the first time
    :param controllable: (nodes,) the backward pass's rates, kept between calls
    :param scratch: ``parameterize_scratch(n)``
    :return: (first, last) grid point whose rate or path acceleration may have changed
    """
    nodes, dof = first.shape
    limits, lows, highs = scratch
    controllable[nodes - 1] = 0.0
    start = low
    for k in range(min(high, nodes - 2), -1, -1):
        for j in range(dof):
            limits[j] = acceleration[j] * scale[k]
        rate = _highest_controllable(first, second, k, max_velocity, limits,
                                     controllable[k + 1], steps[k], lows, highs)
        if k < low and abs(rate - controllable[k]) <= _REJOINED * controllable[k]:
            break
        controllable[k] = rate
        start = min(start, k)
    if start == 0:
        rates[0] = 0.0
    first_changed, last_changed = max(start - 1, 0), nodes - 1
    for k in range(first_changed, nodes - 1):
        for j in range(dof):
            limits[j] = acceleration[j] * scale[k]
        # The largest u of the upper bounds; the next rate stays controllable.
        count = _push_bounds(first, second, k, limits, controllable[k + 1], steps[k], lows,
                             highs)
        push = np.inf
        for i in range(count):
            push = min(push, highs[i, 0] + highs[i, 1] * rates[k])
        pushes[k] = max(push, -0.5 * rates[k] / steps[k])
        rate = min(max(rates[k] + 2.0 * pushes[k] * steps[k], 0.0), controllable[k + 1])
        if k >= high and abs(rate - rates[k + 1]) <= _REJOINED * rates[k + 1]:
            last_changed = k + 1
            break
        rates[k + 1] = rate
    pushes[nodes - 1] = pushes[nodes - 2]
    return first_changed, last_changed
