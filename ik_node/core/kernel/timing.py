"""
The timing of a joint path within velocity, acceleration and jerk limits: ``time_path``.

Time-optimal path parameterization by reachability analysis (TOPP-RA, Pham and Pham
2018) on the natural cubic spline through the path points, then the curve the
controller builds from positions, velocities and accelerations (quintic segments,
joint_trajectory_controller) checked and, where it overshoots, re-timed.

Calls nothing in the kernels.
"""

import math

from ik_node.core import kernel_cache
from numba import njit
import numpy as np

kernel_cache.register()

# The squared path rate x = (ds/dt)^2 (s counts grid steps) stays below this, so a path
# whose points do not move still takes a finite, tiny time.
_HIGHEST_RATE_SQUARED = 1e12
# Grid steps: _GRID_STEPS a path segment, and at least _SHORTEST_GRID in all, so that a
# path of few points can speed up and slow down (TOPP-RA's rate is constant over a step
# from rest). In the benchmark 8 steps a segment against 4 brought the median duration
# from 1.025x to 1.010x TOPP-RA's on a 10x finer grid (Panda), at 14 against 8 us a point.
_SHORTEST_GRID = 16
_GRID_STEPS = 8
# Samples of each quintic segment in the check of the controller's curve; and the rounds
# of lowering the acceleration bound of a segment that overshoots, before the whole
# trajectory is slowed by what remains.
_CURVE_SAMPLES = 12
_REPAIR_ROUNDS = 8


@njit(cache=True, nogil=True)
def _spline(positions, steps, first, second):
    """
    Write q' and q'' on a grid of ``steps`` points a segment, of the natural spline.

    The natural cubic spline through the points in s = point index (unit spacing): per
    joint the knots' second derivatives M solve M[k-1] + 4 M[k] + M[k+1] =
    6 (q[k+1] - 2 q[k] + q[k-1]) with M = 0 at both ends (the Thomas algorithm). The
    derivatives are per grid step (s / steps).
    """
    count, dof = positions.shape
    segments = count - 1
    moments = np.zeros(count)
    factor = np.empty(count)
    for j in range(dof):
        moments[:] = 0.0
        if segments >= 2:
            # Forward elimination over the interior knots 1 .. count - 2.
            factor[1] = 0.25
            moments[1] = 6.0 * (positions[2, j] - 2.0 * positions[1, j] + positions[0, j]) / 4.0
            for k in range(2, segments):
                pivot = 4.0 - factor[k - 1]
                factor[k] = 1.0 / pivot
                right = 6.0 * (positions[k + 1, j] - 2.0 * positions[k, j] + positions[k - 1, j])
                moments[k] = (right - moments[k - 1]) / pivot
            for k in range(segments - 2, 0, -1):
                moments[k] -= factor[k] * moments[k + 1]
        for k in range(segments):
            q0, q1, m0, m1 = positions[k, j], positions[k + 1, j], moments[k], moments[k + 1]
            for i in range(steps):
                t = i / steps
                node = k * steps + i
                first[node, j] = (q1 - q0 - (3.0 * (1.0 - t) ** 2 - 1.0) * m0 / 6.0
                                  + (3.0 * t * t - 1.0) * m1 / 6.0) / steps
                second[node, j] = ((1.0 - t) * m0 + t * m1) / (steps * steps)
        last = segments * steps
        first[last, j] = (positions[segments, j] - positions[segments - 1, j]
                          + (moments[segments - 1] + 2.0 * moments[segments]) / 6.0) / steps
        second[last, j] = moments[segments] / (steps * steps)


@njit(cache=True, nogil=True)
def _push_bounds(first, second, acceleration, next_rate, lows, highs):
    """
    Write the bounds on u = d(x)/ds / 2 at a grid point, each linear in the rate x.

    Joint j's acceleration q' u + q'' x must lie within +-acceleration[j]; the next
    point's rate x + 2 u within [0, next_rate]. Row i of ``lows`` is (alpha, beta) of
    u >= alpha + beta x, of ``highs`` (gamma, delta) of u <= gamma + delta x.

    :return: the number of rows written (a joint with q' = 0 bounds x alone, not u)
    """
    lows[0, 0], lows[0, 1] = 0.0, -0.5
    highs[0, 0], highs[0, 1] = 0.5 * next_rate, -0.5
    count = 1
    for j in range(len(first)):
        slope, curve, limit = first[j], second[j], acceleration[j]
        if slope == 0.0:
            continue
        lower_limit, upper_limit = (-limit, limit) if slope > 0.0 else (limit, -limit)
        lows[count, 0], lows[count, 1] = lower_limit / slope, -curve / slope
        highs[count, 0], highs[count, 1] = upper_limit / slope, -curve / slope
        count += 1
    return count


@njit(cache=True, nogil=True)
def _highest_controllable(first, second, max_velocity, acceleration, next_rate, lows, highs):
    """
    Return the largest rate x at a grid point from which the next point's set is reached.

    The one-step set of TOPP-RA: the largest x with some u meeting every bound of
    ``_push_bounds`` and the velocity limits |q' sqrt(x)| <= v. Every lower bound on u
    and every upper bound is linear in x, so each pair bounds x linearly: exact, no LP.

    :param lows, highs: (n + 1, 2) scratch for ``_push_bounds``
    """
    best = _HIGHEST_RATE_SQUARED
    for j in range(len(first)):
        slope, curve = abs(first[j]), second[j]
        if slope > 0.0:
            best = min(best, (max_velocity[j] / slope) ** 2)
        elif curve != 0.0:
            best = min(best, acceleration[j] / abs(curve))
    count = _push_bounds(first, second, acceleration, next_rate, lows, highs)
    for a in range(count):
        for b in range(count):
            # alpha_a + beta_a x <= gamma_b + delta_b x
            grow = lows[a, 1] - highs[b, 1]
            if grow > 0.0:
                best = min(best, (highs[b, 0] - lows[a, 0]) / grow)
    return max(best, 0.0)


@njit(cache=True, nogil=True)
def _quintic_excess(q0, v0, a0, q1, v1, a1, h, max_velocity, max_acceleration, max_jerk):
    """
    Return (velocity, acceleration, jerk) peaks of a quintic segment over their limits.

    The quintic through positions, velocities and accelerations at both ends is the
    curve joint_trajectory_controller runs between two points that carry accelerations.
    Its jerk is a parabola and its acceleration a cubic: their peaks are exact, at the
    ends or where their derivative vanishes; the velocity (a quartic) is sampled at
    _CURVE_SAMPLES + 1 instants and at the acceleration's zeros. A jerk limit of 0 is
    none (ratio 0).
    """
    distance = q1 - q0
    c2 = 0.5 * a0
    c3 = (20.0 * distance - (8.0 * v1 + 12.0 * v0) * h - (3.0 * a0 - a1) * h * h) / (2.0 * h ** 3)
    c4 = (-30.0 * distance + (14.0 * v1 + 16.0 * v0) * h + (3.0 * a0 - 2.0 * a1) * h * h) / \
        (2.0 * h ** 4)
    c5 = (12.0 * distance - 6.0 * (v1 + v0) * h + (a1 - a0) * h * h) / (2.0 * h ** 5)
    speed = max(abs(v0), abs(v1))
    for i in range(1, _CURVE_SAMPLES):
        t = h * i / _CURVE_SAMPLES
        velocity = v0 + t * (2.0 * c2 + t * (3.0 * c3 + t * (4.0 * c4 + t * 5.0 * c5)))
        speed = max(speed, abs(velocity))
    push = max(abs(a0), abs(a1))
    # jerk = 6 c3 + 24 c4 t + 60 c5 t^2: its zeros are the acceleration's extremes.
    a, b, c = 60.0 * c5, 24.0 * c4, 6.0 * c3
    jerk = max(abs(c), abs(c + h * (b + h * a)))
    if a != 0.0:
        vertex = -b / (2.0 * a)
        if 0.0 < vertex < h:
            jerk = max(jerk, abs(c + vertex * (b + vertex * a)))
        discriminant = b * b - 4.0 * a * c
        if discriminant >= 0.0:
            root = math.sqrt(discriminant)
            for t in ((-b - root) / (2.0 * a), (-b + root) / (2.0 * a)):
                if 0.0 < t < h:
                    value = 2.0 * c2 + t * (6.0 * c3 + t * (12.0 * c4 + t * 20.0 * c5))
                    push = max(push, abs(value))
    elif b != 0.0:
        t = -c / b
        if 0.0 < t < h:
            push = max(push, abs(2.0 * c2 + t * (6.0 * c3 + t * (12.0 * c4 + t * 20.0 * c5))))
    return (speed / max_velocity, push / max_acceleration,
            jerk / max_jerk if max_jerk > 0.0 else 0.0)


@njit(cache=True, nogil=True)
def _parameterize(first, second, max_velocity, acceleration, scale, rates, pushes):
    """
    Write TOPP-RA's time-optimal squared rates x and path accelerations u on the grid.

    A backward pass finds, from the end at rest, the largest controllable rate at every
    point (``_highest_controllable``); a forward pass from rest takes at every point the
    largest u that keeps the next rate controllable. ``scale`` lowers the acceleration
    bounds of each step (the repair of ``time_path``).
    """
    nodes, dof = first.shape
    limits = np.empty(dof)
    lows, highs = np.empty((dof + 1, 2)), np.empty((dof + 1, 2))
    controllable = np.empty(nodes)
    controllable[nodes - 1] = 0.0
    for k in range(nodes - 2, -1, -1):
        for j in range(dof):
            limits[j] = acceleration[j] * scale[k]
        controllable[k] = _highest_controllable(first[k], second[k], max_velocity, limits,
                                                controllable[k + 1], lows, highs)
    rates[0] = 0.0
    for k in range(nodes - 1):
        for j in range(dof):
            limits[j] = acceleration[j] * scale[k]
        # The largest u of the upper bounds; the next rate stays controllable.
        count = _push_bounds(first[k], second[k], limits, controllable[k + 1], lows, highs)
        high = np.inf
        for i in range(count):
            high = min(high, highs[i, 0] + highs[i, 1] * rates[k])
        push = max(high, -0.5 * rates[k])
        pushes[k] = push
        rates[k + 1] = min(max(rates[k] + 2.0 * push, 0.0), controllable[k + 1])
    pushes[nodes - 1] = pushes[nodes - 2]


@njit(cache=True, nogil=True)
def time_path(positions, max_velocity, max_acceleration, max_jerk, durations, velocities,
              accelerations):
    """
    Time a joint path within velocity, acceleration (and jerk) limits, rest to rest.

    The path is the natural cubic spline through the points; TOPP-RA
    (``_parameterize``) times it on a grid of the points (subdivided for short paths),
    and each point gets the velocity q' ds/dt and the acceleration q' d2s/dt2 + q''
    (ds/dt)^2 of that timing. The controller's quintic between two points
    (``_quintic_excess``) may still overshoot where the optimal acceleration switches;
    the acceleration bound of such a segment is lowered by its overshoot and the path
    timed again, up to _REPAIR_ROUNDS times; what overshoot remains (and any jerk above
    ``max_jerk``) slows the whole trajectory by one factor: scaling time by c divides
    velocities by c, accelerations by c^2 and jerks by c^3, and keeps the shape.

    :param positions: (count, n) joint positions in [rad] or [m], count >= 2
    :param max_velocity: (n,) velocity limits in [rad/s] or [m/s], > 0
    :param max_acceleration: (n,) acceleration limits in [rad/s^2] or [m/s^2], > 0
    :param max_jerk: (n,) jerk limits in [rad/s^3] or [m/s^3]; 0 for none
    :param durations: (count - 1,) result: the time of each segment in [s]
    :param velocities: (count, n) result: the joint velocities at the points
    :param accelerations: (count, n) result: the joint accelerations at the points
    """
    count, dof = positions.shape
    segments = count - 1
    steps = max(_GRID_STEPS, -(-_SHORTEST_GRID // segments))
    nodes = segments * steps + 1
    first, second = np.empty((nodes, dof)), np.empty((nodes, dof))
    _spline(positions, steps, first, second)
    rates, pushes = np.empty(nodes), np.empty(nodes)
    scale = np.ones(nodes)
    worst = 1.0
    for round_ in range(_REPAIR_ROUNDS + 1):
        _parameterize(first, second, max_velocity, max_acceleration, scale, rates, pushes)
        for k in range(segments):
            time = 0.0
            for i in range(steps):
                node = k * steps + i
                time += 2.0 / max(math.sqrt(rates[node]) + math.sqrt(rates[node + 1]),
                                  2.0 / _HIGHEST_RATE_SQUARED)
            durations[k] = time
        for k in range(count):
            node = k * steps
            rate = math.sqrt(rates[node])
            # The path acceleration at a point: the mean of the steps' on either side.
            push = pushes[node] if k == 0 else (pushes[node - 1] if k == segments else
                                                0.5 * (pushes[node - 1] + pushes[node]))
            for j in range(dof):
                velocities[k, j] = first[node, j] * rate
                accelerations[k, j] = first[node, j] * push + second[node, j] * rates[node]
        worst, repaired = 1.0, False
        for k in range(segments):
            segment_worst = 1.0
            for j in range(dof):
                speed, push, jerk = _quintic_excess(
                    positions[k, j], velocities[k, j], accelerations[k, j], positions[k + 1, j],
                    velocities[k + 1, j], accelerations[k + 1, j], durations[k],
                    max_velocity[j], max_acceleration[j], max_jerk[j])
                segment_worst = max(segment_worst, speed, push)
                worst = max(worst, speed, math.sqrt(push), jerk ** (1.0 / 3.0))
            if segment_worst > 1.0 + 1e-9 and round_ < _REPAIR_ROUNDS:
                repaired = True
                for node in range(k * steps, (k + 1) * steps + 1):
                    scale[node] = min(scale[node], scale[node] / segment_worst)
        if not repaired:
            break
    if worst > 1.0:
        for k in range(segments):
            durations[k] *= worst * (1.0 + 1e-12)
        for k in range(count):
            for j in range(dof):
                velocities[k, j] /= worst
                accelerations[k, j] /= worst * worst
