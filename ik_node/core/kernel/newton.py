"""
One Newton attempt from one start: ``theta <- theta + J^-1 (g - e)``, iterated.

``evaluate`` writes J and g - e, ``attempt`` iterates until the goal is met, the
iterations or the time run out, or progress stalls, and ``workspace`` allocates what an
attempt writes into. Calls ``frames``, ``steps``, ``joints``, ``clock`` and ``codes``.
"""

import math

from ik_node.core import kernel_cache
from ik_node.core.kernel.clock import monotonic_seconds
from ik_node.core.kernel.codes import (CONVERGED, GOAL_ROWS, ITERATION_LIMIT, PLANAR, POSE,
                                       STALLED, TIME_BUDGET, TRANSPOSE)
from ik_node.core.kernel.frames import forward_kinematics, jacobian, log_map
from ik_node.core.kernel.joints import project, release_blocked, within
from ik_node.core.kernel.steps import newton_step
from numba import njit
import numpy as np

kernel_cache.register()

# An attempt has stalled once its cost has not fallen by this fraction for this many
# iterations: the Newton step then circles a local minimum or presses against a limit.
# Converging, lm's cost falls by far more than a tenth an iteration, so 2 iterations
# without 10 % progress give up on the rest sooner than 3 without 1 % did: Panda, random
# seeds, 17.9 -> 15.6 iterations a goal for 0.91 -> 1.03 restarts, batch 1.1x as fast
# (UR5 11.5 -> 11.2 for 0.28 -> 0.40: the same speed), no goal lost. The transpose method
# is gradient descent, whose slow, steady progress needs a longer and more lenient look.
STALL_ITERATIONS = 2
PROGRESS_FRACTION = 1e-1
# ``attempt``'s ``farthest``: judged from this many iterations on, when Newton's first
# steps (the longest) have taken the attempt towards its answer.
FAR_AFTER = 2
# ``attempt`` reads the clock for its time budget every this many iterations.
CLOCK_EVERY = 4
_STALL_ITERATIONS_TRANSPOSE = 64
_PROGRESS_FRACTION_TRANSPOSE = 1e-3


@njit(cache=True, nogil=True, **kernel_cache.UNCOUNTED)
def evaluate(chain, q, goal_position, goal_rotation, kind, weight, frames, tip, local,
             jacobian_rows, residual):
    """
    Write J and the residual g - e at q; return (cost, position error, orientation error).

    Pose goals add the rotation vector to the residual, weighted like J's angular rows;
    the cost is |g - e|^2 / 2 over the weighted residual (``goal_residual``).
    """
    errors = goal_residual(chain, q, goal_position, goal_rotation, kind, weight, frames, tip,
                           local, residual)
    jacobian(chain[1], chain[2], frames, tip, kind, weight, jacobian_rows)
    return errors


@njit(cache=True, nogil=True, inline='always')
def goal_residual(chain, q, goal_position, goal_rotation, kind, weight, frames, tip, local,
                  residual):
    """Write the frames of q and the residual g - e; return ``evaluate``'s three values."""
    origins, axes, prismatic, tool = chain
    forward_kinematics(origins, axes, prismatic, tool, q, frames, tip, local)
    squared = 0.0
    for row in range(2 if kind == PLANAR else 3):
        residual[row] = goal_position[row] - tip[row, 3]
        squared += residual[row] * residual[row]
    if kind != POSE:
        return 0.5 * squared, math.sqrt(squared), 0.0
    angle = log_map(goal_rotation, tip, residual[3:])
    for row in range(3, 6):
        residual[row] *= weight
    return 0.5 * (squared + (weight * angle) ** 2), math.sqrt(squared), angle


#: ``attempt``'s ``known_radius`` that looks for no known answer.
NO_KNOWN = -1.0


@njit(cache=True, nogil=True, **kernel_cache.UNCOUNTED)
def attempt(chain, bounds, goal_position, goal_rotation, kind, real, method, max_iterations,
            deadline, anchor, hold, q, work, best, best_errors, known, known_radius, farthest):
    """
    Run one Newton attempt from q, in place; keep the lowest-cost configuration in ``best``.

    Each iteration is q <- project(q + s J^-1 (g - e)), s scaling the step to
    ``max_joint_step``; joints on a limit that the step pushes outward are taken out of J
    and the step solved again (an active-set step). With ``hold`` the step also moves
    the joints towards ``anchor`` in J's null space, delta = z + J^-1 (r - J z) with
    z = anchor - q: of all the configurations that meet the goal, the attempt heads for
    the one nearest the anchor (redundant chains on a path keep their posture), and for
    a chain without redundancy the step is the plain one.

    :param bounds: (lower, upper, wrapped, wrap_lower, wrap_upper), see ``project``
    :param work: working arrays, see ``workspace``
    :param best_errors: (3,) cost, position error [m] and orientation error [rad] of
        ``best``; a cost of inf before any
    :param known: (n,) an answer already found: an attempt that comes within
        ``known_radius`` of it on every joint (full turns aside) is heading for it, and
        ends there as STALLED (``nearest`` looks for another answer); and so does one
        that, after ``FAR_AFTER`` iterations, is farther than ``farthest`` from the anchor
        on some joint (it heads for an answer no nearer than the one found). A negative
        ``known_radius`` looks for neither (``NO_KNOWN``): every caller passes all three,
        an array whatever it holds, so that ``attempt`` compiles once (with an optional
        ``known`` it compiled twice, 32 s of a first compile's 195).
    :return: (status, iterations); on CONVERGED, q (and ``best``) is the answer
    """
    lower, upper, wrapped, wrap_lower, wrap_upper = bounds
    frames, tip, local, scratch, jacobian_rows, residual, delta, shifted = work[:8]
    position_tolerance, orientation_tolerance, weight = real[0], real[1], real[2]
    damping, cutoff, max_joint_step = real[3], real[4], real[5]
    if method == TRANSPOSE:
        window, fraction = _STALL_ITERATIONS_TRANSPOSE, _PROGRESS_FRACTION_TRANSPOSE
    else:
        window, fraction = STALL_ITERATIONS, PROGRESS_FRACTION
    dof = len(q)
    rows = len(residual)
    project(q, lower, upper, wrapped, wrap_lower, wrap_upper)
    attempt_best = np.inf
    since_progress = 0
    iterations = 0
    while True:
        # J after the checks: the last evaluation of an attempt that converges needs none.
        cost, position_error, orientation_error = goal_residual(
            chain, q, goal_position, goal_rotation, kind, weight, frames, tip, local, residual)
        if cost < best_errors[0]:
            best_errors[0], best_errors[1], best_errors[2] = cost, position_error, \
                orientation_error
            for j in range(dof):  # not best[:] = q: a slice's copy needs the counts
                best[j] = q[j]
        if position_error < position_tolerance and (
                kind != POSE or orientation_error < orientation_tolerance):
            for j in range(dof):
                best[j] = q[j]
            best_errors[0], best_errors[1], best_errors[2] = cost, position_error, \
                orientation_error
            return CONVERGED, iterations
        if known_radius >= 0.0 and no_nearer_answer(q, known, anchor, wrapped, known_radius,
                                                    farthest, iterations):
            return STALLED, iterations
        if cost < attempt_best * (1.0 - fraction):
            since_progress = 0
        else:
            since_progress += 1
        attempt_best = min(attempt_best, cost)
        if iterations >= max_iterations:
            return ITERATION_LIMIT, iterations
        if since_progress >= window or not math.isfinite(cost):
            return STALLED, iterations
        # The clock costs 60-110 ns a call here (a tenth of a UR5 iteration): read at an
        # attempt's first iteration, so that a spent budget ends it at once, then every
        # CLOCK_EVERY iterations (a few microseconds late at most).
        if iterations % CLOCK_EVERY == 0 and monotonic_seconds() > deadline:
            return TIME_BUDGET, iterations
        jacobian(chain[1], chain[2], frames, tip, kind, weight, jacobian_rows)
        for _ in range(2):
            if hold:
                for i in range(rows):
                    total = residual[i]
                    for j in range(dof):
                        total -= jacobian_rows[i, j] * (anchor[j] - q[j])
                    shifted[i] = total
                newton_step(method, jacobian_rows, shifted, cost, damping, cutoff, scratch,
                            delta)
                for j in range(dof):
                    delta[j] += anchor[j] - q[j]
            else:
                newton_step(method, jacobian_rows, residual, cost, damping, cutoff, scratch,
                            delta)
            if not release_blocked(q, lower, upper, delta, jacobian_rows):
                break
        largest = 0.0
        for j in range(dof):
            largest = max(largest, abs(delta[j]))
        scale = max_joint_step / largest if largest > max_joint_step else 1.0
        for j in range(dof):
            q[j] += scale * delta[j]
        project(q, lower, upper, wrapped, wrap_lower, wrap_upper)
        iterations += 1


@njit(cache=True, nogil=True, inline='always')
def no_nearer_answer(q, known, anchor, wrapped, known_radius, farthest, iterations):
    """
    Tell whether an attempt at q heads for no answer nearer the anchor than ``known``.

    Within ``known_radius`` of ``known`` on every joint it heads for that answer again;
    after ``FAR_AFTER`` iterations, farther than ``farthest`` from the anchor on some
    joint, for one no nearer (``attempt``'s ``known``, and the lanes' same test).
    """
    return within(q, known, wrapped, known_radius) or (
        iterations >= FAR_AFTER and not within(q, anchor, wrapped, farthest))


@njit(cache=True, nogil=True, inline='always')
def workspace_size(dof, kind):
    """Return the length of the buffer ``carved_workspace`` carves."""
    rows = GOAL_ROWS[kind]
    return 16 * dof + 32 + 3 * dof * rows + 5 * rows * rows + 5 * rows + 12 * dof + 6


@njit(cache=True, nogil=True)
def workspace(dof, kind):
    """
    Return the working arrays of ``attempt`` for a chain of ``dof`` joints.

    (frames, tip, local, scratch (newton_step's), jacobian_rows, residual, delta,
    shifted, pulling (``_manipulability_gradient``'s: its array 5 is the pull z), polish's
    (saved, direction, projected, best, errors)): allocated once a solve, so that what
    runs in it allocates nothing.
    """
    # One allocation carved into views: 26 allocations were a fifth of a solve whose
    # seed already meets its goal (0.85 us of 4 on the UR5).
    return carved_workspace(np.empty(workspace_size(dof, kind)), 0, dof, kind)[0]


@njit(cache=True, nogil=True, inline='always')
def carved_workspace(buffer, at, dof, kind):
    """
    Return ``workspace``'s arrays carved from ``buffer`` at ``at``, and the offset past them.

    Inlined, so that it is compiled as its caller is: in ``solve``'s search, which runs
    without reference counts, the thirty views cost none (0.65 us a solve with them).
    """
    rows = GOAL_ROWS[kind]
    frames, at = carve(buffer, at, 16 * dof)
    tip, at = carve(buffer, at, 16)
    local, at = carve(buffer, at, 16)
    step_rows, at = carve(buffer, at, dof * rows)
    step_gram, at = carve(buffer, at, rows * rows)
    step_right, at = carve(buffer, at, rows)
    step_factor, at = carve(buffer, at, rows * rows)
    step_inverse, at = carve(buffer, at, rows * rows)
    step_solution, at = carve(buffer, at, rows)
    jacobian_rows, at = carve(buffer, at, rows * dof)
    residual, at = carve(buffer, at, rows)
    delta, at = carve(buffer, at, dof)
    shifted, at = carve(buffer, at, rows)
    pull_jacobian, at = carve(buffer, at, 6 * dof)
    pull_gram, at = carve(buffer, at, rows * rows)
    pull_factor, at = carve(buffer, at, rows * rows)
    pull_right, at = carve(buffer, at, rows)
    pull_rows, at = carve(buffer, at, dof * rows)
    pull_z, at = carve(buffer, at, dof)
    pull_three, at = carve(buffer, at, 3)
    saved, at = carve(buffer, at, dof)
    direction, at = carve(buffer, at, dof)
    projected, at = carve(buffer, at, dof)
    best, at = carve(buffer, at, dof)
    errors, at = carve(buffer, at, 3)
    scratch = (step_rows.reshape((dof, rows)), step_gram.reshape((rows, rows)), step_right,
               step_factor.reshape((rows, rows)), step_inverse.reshape((rows, rows)),
               step_solution)
    pulling = (pull_jacobian.reshape((6, dof)), pull_gram.reshape((rows, rows)),
               pull_factor.reshape((rows, rows)), pull_right, pull_rows.reshape((dof, rows)),
               pull_z, pull_three)
    return (frames.reshape((dof, 4, 4)), tip.reshape((4, 4)), local.reshape((4, 4)), scratch,
            jacobian_rows.reshape((rows, dof)), residual, delta, shifted, pulling,
            (saved, direction, projected, best, errors)), at


@njit(cache=True, nogil=True, inline='always')
def carve(buffer, at, size):
    """Return ``buffer[at:at + size]`` and the offset past it: many arrays, one allocation."""
    return buffer[at:at + size], at + size
