"""
The timing of a joint path within velocity, acceleration and jerk limits: ``time_path``.

Time-optimal path parameterization by reachability analysis (TOPP-RA, Pham and Pham
2018) on the natural cubic spline through the path points, then the curve the
controller builds from positions, velocities and accelerations (quintic segments,
joint_trajectory_controller) checked and, where it overshoots, mended: by a point added
on the spline where the optimal acceleration switches, or by a lower bound.

Calls ``topp``.
"""

import math

from ik_node.core import kernel_cache
from ik_node.core.kernel.topp import (HIGHEST_RATE_SQUARED, parameterize, parameterize_scratch,
                                      spline, spline_moments)
from numba import njit
import numpy as np

kernel_cache.register()

# Grid steps: _GRID_STEPS a path segment, and at least _SHORTEST_GRID in all, so that a
# path of few points can speed up and slow down (TOPP-RA's rate is constant over a step
# from rest).
_SHORTEST_GRID = 16
_GRID_STEPS = 4
# Where a joint's optimal acceleration jumps by more than _SWITCH of its limit between
# two grid steps (bang-bang, or leaving a velocity limit), the _SWITCH_WIDTH steps on
# either side are cut into _FINE_STEPS: the switch can then be bracketed closely. On the
# benchmark's paths (and 200 held-out ones) 4 steps a segment so refined came within
# 1.05x TOPP-RA's duration on every path, as 8 did, in about two thirds of the time.
_SWITCH = 0.2
_SWITCH_WIDTH = 2
_FINE_STEPS = 8
# Samples of each quintic segment in the check of the controller's curve.
_CURVE_SAMPLES = 12
# The mending of the controller's curve. No quintic through two points follows an
# acceleration that jumps between them (its acceleration is a cubic), and lowering the
# bound of the whole segment loses time in proportion to its length: on the benchmark's
# paths up to 1.19x TOPP-RA's duration. So a segment overshooting by more than
# _SPLIT_ABOVE gets a point on the spline: _HALO grid steps before and after its largest
# jump of acceleration (that jump in a span of a few fine steps only), else at its
# middle; a span of _SHORTEST_SPAN grid steps or less, or one overshooting less, has its
# acceleration bound lowered by the overshoot and the path is timed again. Overshoot
# below _TOLERANCE is left to the final slowing of the whole trajectory (a factor of
# its square root at most). Both bounded by _REPAIR_ROUNDS rounds.
_SPLIT_ABOVE = 1.05
_HALO = 3
_SHORTEST_SPAN = 6
_TOLERANCE = 0.005
_REPAIR_ROUNDS = 32


@njit(cache=True, nogil=True, **kernel_cache.UNCOUNTED)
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


@njit(cache=True, nogil=True, **kernel_cache.UNCOUNTED)
def _acceleration_jump(first, pushes, acceleration, node):
    """Return the largest jump of a joint's acceleration at a grid point, over its limit."""
    jump = 0.0
    for j in range(first.shape[1]):
        jump = max(jump, abs(first[node, j] * (pushes[node] - pushes[node - 1])) / acceleration[j])
    return jump


@njit(cache=True, nogil=True)
def _grid(positions, moments, max_velocity, max_acceleration, refine, scratch):
    """
    Return the grid of s: _GRID_STEPS a segment, cut finer around the switches.

    A first TOPP-RA on the even grid finds where the optimal acceleration switches; with
    ``refine`` false (a jerk limit: the switch is spread out anyway) the even grid.

    :return: ((nodes,) s of each grid point, (nodes,) step to the next point)
    """
    count, dof = positions.shape
    segments = count - 1
    per_segment = max(_GRID_STEPS, -(-_SHORTEST_GRID // segments))
    nodes = segments * per_segment + 1
    grid = np.arange(nodes) / per_segment
    cuts = np.ones(nodes - 1, np.int64)
    if refine:
        values, first, second = np.empty((nodes, dof)), np.empty((nodes, dof)), \
            np.empty((nodes, dof))
        spline(positions, moments, grid, values, first, second)
        controllable, rates, pushes = np.empty(nodes), np.empty(nodes), np.empty(nodes)
        parameterize(first, second, np.full(nodes, 1.0 / per_segment), max_velocity,
                     max_acceleration, np.ones(nodes), 0, nodes - 1, controllable, rates, pushes,
                     scratch)
        for node in range(1, nodes - 1):
            if _acceleration_jump(first, pushes, max_acceleration, node) > _SWITCH:
                cuts[max(node - _SWITCH_WIDTH, 0):min(node + _SWITCH_WIDTH, nodes - 1)] = \
                    _FINE_STEPS
    fine = np.empty(cuts.sum() + 1)
    steps = np.empty(len(fine))
    node = 0
    for k in range(nodes - 1):
        for i in range(cuts[k]):
            fine[node] = (k + i / cuts[k]) / per_segment
            steps[node] = 1.0 / (per_segment * cuts[k])
            node += 1
    fine[node], steps[node] = segments, 1.0
    return fine, steps


@njit(cache=True, nogil=True, **kernel_cache.UNCOUNTED)
def _mend(first, pushes, max_acceleration, scale, trajectory, start, end, overshoot, may_add):
    """
    Mend one span of the controller's curve that overshoots: a point, or a lower bound.

    :param trajectory: (nodes,) true at the grid points that are trajectory points
    :param start, end: the span's grid points
    :param may_add: whether a point may be added (false: the bound is lowered)
    :return: whether the bounds changed (the path must be timed again)
    """
    if not may_add or end - start <= _SHORTEST_SPAN or overshoot <= _SPLIT_ABOVE:
        for node in range(start, end + 1):
            scale[node] = min(scale[node], scale[node] / overshoot)
        return True
    largest, at = 0.0, (start + end) // 2
    for node in range(start + 1, end):
        jump = _acceleration_jump(first, pushes, max_acceleration, node)
        if jump > largest:
            largest, at = jump, node
    if largest <= _SWITCH:
        trajectory[(start + end) // 2] = True
    elif at - _HALO <= start and at + _HALO >= end:
        trajectory[at] = True
    else:
        trajectory[max(at - _HALO, start + 1)] = True
        trajectory[min(at + _HALO, end - 1)] = True
    return False


@njit(cache=True, nogil=True)
def time_path(positions, max_velocity, max_acceleration, max_jerk):
    """
    Time a joint path within velocity, acceleration (and jerk) limits, rest to rest.

    The path is the natural cubic spline through the points; TOPP-RA
    (``topp.parameterize``) times it on a grid of the points (``_grid``), and each
    trajectory point gets the velocity q' ds/dt and the acceleration q' d2s/dt2 + q''
    (ds/dt)^2 of that timing. The controller's quintic between two trajectory points
    (``_quintic_excess``) may still overshoot where the optimal acceleration switches:
    ``_mend`` adds a point of the spline there or lowers the acceleration bound, up to
    _REPAIR_ROUNDS times. What overshoot remains (and any jerk above ``max_jerk``) slows
    the whole trajectory by one factor: scaling time by c divides velocities by c,
    accelerations by c^2 and jerks by c^3, and keeps the shape. With a jerk limit no
    point is added (a switch a few grid steps long breaks it).

    :param positions: (count, n) joint positions in [rad] or [m], count >= 2
    :param max_velocity: (n,) velocity limits in [rad/s] or [m/s], > 0
    :param max_acceleration: (n,) acceleration limits in [rad/s^2] or [m/s^2], > 0
    :param max_jerk: (n,) jerk limits in [rad/s^3] or [m/s^3]; 0 for none
    :return: the trajectory: ((m - 1,) the time of each segment in [s], (m, n) joint
        positions, (m, n) velocities, (m, n) accelerations, (count,) the row of each
        path point), m >= count; the rows between path points lie on the spline
    """
    count, dof = positions.shape
    refine = True
    for j in range(dof):
        refine = refine and max_jerk[j] <= 0.0
    moments = spline_moments(positions)
    scratch = parameterize_scratch(dof)
    grid, steps = _grid(positions, moments, max_velocity, max_acceleration, refine, scratch)
    nodes = len(grid)
    values, first, second = np.empty((nodes, dof)), np.empty((nodes, dof)), \
        np.empty((nodes, dof))
    spline(positions, moments, grid, values, first, second)
    trajectory = np.zeros(nodes, np.bool_)
    for node in range(nodes):
        trajectory[node] = grid[node] == math.floor(grid[node])
    controllable, rates, pushes = np.empty(nodes), np.empty(nodes), np.empty(nodes)
    scale = np.ones(nodes)
    # A span that met the limits and whose grid points' timing has not changed since is
    # not checked again: passed[start] and its share of the final slowing, excess[start].
    passed, excess = np.zeros(nodes, np.bool_), np.ones(nodes)
    low, high = 0, nodes - 1
    for round_ in range(_REPAIR_ROUNDS + 1):
        changed_from, changed_to = nodes, -1
        if low <= high:
            changed_from, changed_to = parameterize(
                first, second, steps, max_velocity, max_acceleration, scale, low, high,
                controllable, rates, pushes, scratch)
        rows = np.flatnonzero(trajectory)
        points = len(rows)
        durations = np.zeros(points - 1)
        velocities, accelerations = np.empty((points, dof)), np.empty((points, dof))
        for p in range(points - 1):
            for node in range(rows[p], rows[p + 1]):
                durations[p] += 2.0 * steps[node] / max(
                    math.sqrt(rates[node]) + math.sqrt(rates[node + 1]),
                    2.0 / HIGHEST_RATE_SQUARED)
        for p in range(points):
            node = rows[p]
            rate = math.sqrt(rates[node])
            # The path acceleration at a point: the mean of the steps' on either side.
            push = pushes[node] if node == 0 else (pushes[node - 1] if node == nodes - 1 else
                                                   0.5 * (pushes[node - 1] + pushes[node]))
            for j in range(dof):
                velocities[p, j] = first[node, j] * rate
                accelerations[p, j] = first[node, j] * push + second[node, j] * rates[node]
        worst, low, high, mended = 1.0, nodes, -1, False
        for p in range(points - 1):
            start, end = rows[p], rows[p + 1]
            if passed[start] and (end < changed_from or start > changed_to + 1):
                worst = max(worst, excess[start])
                continue
            span_worst, excess[start] = 1.0, 1.0
            for j in range(dof):
                speed, push, jerk = _quintic_excess(
                    values[start, j], velocities[p, j], accelerations[p, j], values[end, j],
                    velocities[p + 1, j], accelerations[p + 1, j], durations[p],
                    max_velocity[j], max_acceleration[j], max_jerk[j])
                span_worst = max(span_worst, speed, push)
                excess[start] = max(excess[start], speed, math.sqrt(push), jerk ** (1.0 / 3.0))
            worst = max(worst, excess[start])
            passed[start] = span_worst <= 1.0 + _TOLERANCE
            if not passed[start] and round_ < _REPAIR_ROUNDS:
                mended = True
                if _mend(first, pushes, max_acceleration, scale, trajectory, start, end,
                         span_worst, refine):
                    low, high = min(low, start), max(high, end)
        if not mended:
            break
    if worst > 1.0:
        for p in range(points - 1):
            durations[p] *= worst * (1.0 + 1e-12)
        for p in range(points):
            for j in range(dof):
                velocities[p, j] /= worst
                accelerations[p, j] /= worst * worst
    joint_positions = np.empty((points, dof))
    path_rows = np.empty(count, np.int64)
    for p in range(points):
        joint_positions[p] = values[rows[p]]
        if grid[rows[p]] == math.floor(grid[rows[p]]):
            path_rows[int(grid[rows[p]])] = p
    return durations, joint_positions, velocities, accelerations, path_rows
