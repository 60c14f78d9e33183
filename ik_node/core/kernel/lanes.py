"""
Goals in lanes: one Newton iteration of several goals at once.

``solve_lanes`` is ``solve_goal`` for a batch solved by lm (any preference, collision
model or not) in structure-of-arrays form (``lane_math``): each step of an iteration
runs over ``LANES`` goals in one loop, so the bookkeeping of a goal, a call and its
arrays' reference counts is paid once a step for all of them, and the lanes'
independent arithmetic keeps the core's units busy. A lane whose goal ends takes the
next goal; between attempts a lane's goal is ``solve_goal``'s to weigh, one lane at a
time (``lane_ends``). The arithmetic is ``attempt``'s and ``solve_goal``'s, operation
for operation and in the same order, so the answers equal a single solve's bit for bit
(the batch tests hold it). Lane by lane: the checks that end an attempt, the limits,
and the step of a lane whose Gram matrix Cholesky refuses (``newton_step``'s SVD).
Calls ``lane_ends``, ``lane_math``, ``newton``, ``steps``, ``preferences``, ``collision``,
``packing``, ``goals``, ``joints``, ``clock`` and ``codes``.
"""

import math

from ik_node.core import kernel_cache
from ik_node.core.kernel.clock import monotonic_seconds
from ik_node.core.kernel.codes import (CONVERGED, GOAL_ROWS, ITERATION_LIMIT, LM, NEAREST,
                                       NOT_STARTED, POSE, STALLED, TIME_BUDGET)
from ik_node.core.kernel.collision import collision_scratch
from ik_node.core.kernel.goals import check_goal
from ik_node.core.kernel.joints import projected, pushed_past, release_blocked
from ik_node.core.kernel.lane_ends import attempt_ended, begin_attempt
from ik_node.core.kernel.lane_math import damped_steps, evaluate_lanes, LANES
from ik_node.core.kernel.newton import (no_nearer_answer, PROGRESS_FRACTION, STALL_ITERATIONS,
                                        workspace)
from ik_node.core.kernel.packing import model_views, world_views
from ik_node.core.kernel.preferences import FARTHER, SAME_ANSWER
from ik_node.core.kernel.steps import ERROR_DAMPING, newton_step
from numba import njit
import numpy as np

kernel_cache.register()

#: Lanes released at once from which their second solves run as one ``damped_steps``.
RELEASED_TOGETHER = 2


@njit(cache=True, nogil=True)
def lanes_apply(integer):
    """Tell whether ``solve_lanes`` solves goals of these settings as ``solve_goal`` does."""
    return integer[0] == LM and (len(integer) < 6 or integer[5] == 0)


@njit(cache=True, nogil=True)
def solve_lanes(chain, limits, collision, world, goal_positions, goal_quaternions, kind, seeds,
                real, integer, start_by, first_begins, results):
    """
    Solve goals in ``LANES`` lanes, each goal as ``solve_goal`` does (``lanes_apply``).

    Parameters and ``results`` (positions, status, counts, errors, contacts, values,
    nearer) as ``solve_goals``'.
    """
    count, dof = seeds.shape
    rows = GOAL_ROWS[kind]
    origins, axes, prismatic, tool = chain
    position_tolerance, orientation_tolerance, weight = real[0], real[1], real[2]
    damping, cutoff, max_joint_step, timeout = real[3], real[4], real[5], real[6]
    max_iterations = integer[1]
    lower, upper, wrapped, wrap_lower, wrap_upper = limits[0], limits[1], limits[2], \
        limits[3], limits[4]
    # The lanes' state, lane last; a lane of goal -1 is idle (its arithmetic is ignored).
    goal = np.full(LANES, -1)
    q = np.zeros((dof, LANES))
    frames, tip, local = np.empty((dof, 3, 4, LANES)), np.empty((3, 4, LANES)), \
        np.empty((3, 4, LANES))
    jacobian_rows = np.zeros((rows, dof, LANES))
    turn = np.zeros((9, LANES))
    residual, evaluated = np.zeros((rows, LANES)), np.zeros((3, LANES))
    factors = (np.zeros((rows, rows, LANES)), np.zeros((rows, rows, LANES)),
               np.zeros((rows, LANES)))
    refused, stepping = np.zeros(LANES, dtype=np.bool_), np.zeros(LANES, dtype=np.bool_)
    single, released = np.zeros(LANES, dtype=np.bool_), np.zeros(LANES, dtype=np.bool_)
    damping_squared, delta, costs = np.empty(LANES), np.zeros((dof, LANES)), np.empty(LANES)
    target, rotation = np.zeros((3, LANES)), np.zeros((3, 3, LANES))
    progress = (np.empty(LANES), np.zeros(LANES, dtype=np.int64),
                np.zeros(LANES, dtype=np.int64))
    lowest, since, iterations = progress
    total_iterations, restart = np.zeros(LANES, dtype=np.int64), np.zeros(LANES, dtype=np.int64)
    deadline, fallback_cost = np.empty(LANES), np.empty(LANES)
    attempt_errors, best_errors = np.empty((3, LANES)), np.empty((3, LANES))
    attempt_q, fallback = np.empty((dof, LANES)), np.empty((dof, LANES))
    # What ``solve_goal`` keeps of collisions: the last pair met and the touching answer
    # pending for the exact check, (collided, pending, free), the pending answer's restart,
    # errors, configuration and score.
    # and the answers met: how many, the first one's restart, the chosen one's score,
    # value and errors (the chosen answer itself in ``fallback``, ``solve_goal``'s out).
    touches = (np.zeros((4, LANES), dtype=np.int64), np.zeros((3, LANES), dtype=np.int64),
               np.zeros(LANES, dtype=np.int64), np.zeros((3, LANES)), np.zeros((dof, LANES)),
               np.zeros(LANES), np.zeros(LANES, dtype=np.int64),
               np.zeros(LANES, dtype=np.int64), np.zeros(LANES), np.zeros(LANES),
               np.zeros((3, LANES)))
    answers, chosen_value, nearest = touches[6], touches[9], integer[4] == NEAREST
    checking = len(collision[0]) > 0
    collision, world = model_views(collision), world_views(world)
    scratch_collision = collision_scratch(collision)
    # One lane's step, when it is the single-goal one's, and its frames for the checks.
    one_q, one_delta, one_rows, one_residual = np.empty(dof), np.empty(dof), \
        np.empty((rows, dof)), np.empty(rows)
    work = workspace(dof, kind)
    scratch, goal_rotation = work[3], np.empty((3, 3))
    anchor, scale = np.empty(dof), np.empty(dof)  # polish's, per answer (lane_ends)
    one = (one_q, work, np.empty(3), np.empty(dof), np.empty(3), np.zeros(2, dtype=np.int64),
           np.empty(dof), np.empty(dof), np.empty(dof), np.empty((3, 3)), anchor, scale)
    lanes = (goal, target, rotation, deadline, best_errors, fallback_cost, fallback, restart,
             total_iterations)
    taken = 0
    for lane in range(LANES):
        taken = _take_goal(lane, taken, goal_positions, goal_quaternions, kind, seeds, timeout,
                           start_by, first_begins, limits, lanes, touches, checking, q,
                           attempt_errors, progress, goal_rotation, results)
    while True:
        busy = False
        for lane in range(LANES):
            busy = busy or goal[lane] >= 0
        if not busy:
            return
        evaluate_lanes(origins, axes, prismatic, tool, q, target, rotation, kind, weight, goal,
                       turn, local, frames, tip, jacobian_rows, residual, evaluated)
        now = monotonic_seconds()
        for lane in range(LANES):
            stepping[lane] = False
            if goal[lane] < 0:
                continue
            # ``attempt``'s checks after ``evaluate``, in their order.
            cost, position_error, orientation_error = evaluated[0, lane], evaluated[1, lane], \
                evaluated[2, lane]
            costs[lane] = cost
            if cost < attempt_errors[0, lane]:
                attempt_errors[0, lane], attempt_errors[1, lane], attempt_errors[2, lane] = \
                    cost, position_error, orientation_error
                for j in range(dof):
                    attempt_q[j, lane] = q[j, lane]
            if position_error < position_tolerance and (
                    kind != POSE or orientation_error < orientation_tolerance):
                for j in range(dof):
                    attempt_q[j, lane] = q[j, lane]
                attempt_errors[0, lane], attempt_errors[1, lane], attempt_errors[2, lane] = \
                    cost, position_error, orientation_error
                code = CONVERGED
            elif nearest and answers[lane] and no_nearer_answer(
                    q[:, lane], fallback[:, lane], seeds[goal[lane]], wrapped, SAME_ANSWER,
                    chosen_value[lane] + FARTHER, iterations[lane]):
                code = STALLED  # as ``attempt`` with ``known``
            else:
                if cost < lowest[lane] * (1.0 - PROGRESS_FRACTION):
                    since[lane] = 0
                else:
                    since[lane] += 1
                lowest[lane] = min(lowest[lane], cost)
                if iterations[lane] >= max_iterations:
                    code = ITERATION_LIMIT
                elif since[lane] >= STALL_ITERATIONS or not math.isfinite(cost):
                    code = STALLED
                elif now > deadline[lane]:
                    code = TIME_BUDGET
                else:
                    stepping[lane] = True
                    damping_squared[lane] = ERROR_DAMPING * cost + damping * damping
                    continue
            if attempt_ended(lane, code, chain, goal_positions, seeds, real, integer, limits,
                             kind, checking, collision, world, scratch_collision, lanes,
                             touches, q, attempt_q, attempt_errors, progress,
                             one, results):
                continue
            taken = _take_goal(lane, taken, goal_positions, goal_quaternions, kind, seeds,
                               timeout, start_by, first_begins, limits, lanes, touches,
                               checking, q, attempt_errors, progress, goal_rotation, results)
        # ``attempt``'s step: solved for all lanes at once, and where a joint on a limit is
        # pushed past it, solved again without that joint (``release_blocked``); a lane
        # whose Gram matrix Cholesky refuses takes the single-goal step (the SVD). One
        # lane released solves again alone (``newton_step``, its lane's arithmetic in
        # ``damped_steps``); several, all lanes at once (the others' steps come out the
        # same), which costs less than their single solves.
        damped_steps(jacobian_rows, residual, damping_squared, *factors, refused, delta)
        count = 0
        for lane in range(LANES):
            single[lane], released[lane] = refused[lane], False
            if not stepping[lane] or refused[lane]:
                continue
            for j in range(dof):
                if pushed_past(q[j, lane], lower[j], upper[j], delta[j, lane]):
                    released[lane] = True
                    for i in range(rows):
                        jacobian_rows[i, j, lane] = 0.0
            count += released[lane]
        if count >= RELEASED_TOGETHER:
            damped_steps(jacobian_rows, residual, damping_squared, *factors, refused, delta)
            for lane in range(LANES):
                released[lane] = released[lane] and refused[lane]  # the SVD's, alone
        for lane in range(LANES):
            if not stepping[lane] or not (single[lane] or released[lane]):
                continue
            # Refused at the first solve: the whole single-goal step; released: its second.
            for i in range(rows):
                one_residual[i] = residual[i, lane]
                for j in range(dof):
                    one_rows[i, j] = jacobian_rows[i, j, lane]
            for j in range(dof):
                one_q[j] = q[j, lane]
            for _ in range(2 if single[lane] else 1):
                newton_step(LM, one_rows, one_residual, costs[lane], damping, cutoff, scratch,
                            one_delta)
                if not release_blocked(one_q, lower, upper, one_delta, one_rows):
                    break
            for j in range(dof):
                delta[j, lane] = one_delta[j]
        for lane in range(LANES):
            if not stepping[lane]:
                continue
            largest = 0.0
            for j in range(dof):
                largest = max(largest, abs(delta[j, lane]))
            scale = max_joint_step / largest if largest > max_joint_step else 1.0
            for j in range(dof):
                q[j, lane] = projected(q[j, lane] + scale * delta[j, lane], lower[j], upper[j],
                                       wrapped[j], wrap_lower[j], wrap_upper[j])
            iterations[lane] += 1


@njit(cache=True, nogil=True, **kernel_cache.UNCOUNTED)
def _take_goal(lane, taken, goal_positions, goal_quaternions, kind, seeds, timeout, start_by,
               first_begins, limits, lanes, touches, checking, q, attempt_errors, progress,
               goal_rotation, results):
    """
    Begin the next goal in a lane, or leave it idle; return the number of goals taken.

    Goals refused or past the start-by time get their outcome as ``solve_goals`` gives it.
    """
    goal, target, rotation, deadline, best_errors, fallback_cost, fallback, restart, \
        total_iterations = lanes
    positions, status, counts, errors, contacts, values, nearer = results
    while taken < len(seeds):
        g = taken
        taken += 1
        seed = seeds[g]
        if (g > 0 or not first_begins) and start_by < math.inf and \
                monotonic_seconds() > start_by:
            status[g], counts[g, 0], counts[g, 1] = NOT_STARTED, 0, 0
            errors[g, 0], errors[g, 1] = 0.0, 0.0
            for j in range(len(seed)):
                positions[g, j] = seed[j]
            contacts[g, 0], contacts[g, 1], contacts[g, 2] = 0, 0, 0
            values[g] = 0.0
            nearer[g, 0] = np.nan
            continue
        code = check_goal(goal_positions[g], goal_quaternions[g], kind, seed, goal_rotation)
        if code:
            status[g], counts[g, 0], counts[g, 1] = code, 0, 0
            errors[g, 0], errors[g, 1] = 0.0, 0.0
            values[g] = 0.0
            continue
        deadline[lane] = monotonic_seconds() + timeout
        goal[lane] = g
        for row in range(len(goal_positions[g])):
            target[row, lane] = goal_positions[g, row]
        for i in range(3):
            for j in range(3):
                rotation[i, j, lane] = goal_rotation[i, j]
        best_errors[0, lane], best_errors[1, lane], best_errors[2, lane] = np.inf, 0.0, 0.0
        fallback_cost[lane] = np.inf
        for j in range(len(seed)):
            fallback[j, lane] = seed[j]
        restart[lane], total_iterations[lane] = 0, 0
        pairs, marks, pending_score = touches[0], touches[1], touches[5]
        for k in range(4):
            pairs[k, lane] = 0
        marks[0, lane], marks[1, lane], marks[2, lane] = 0, 0, 0 if checking else 1
        pending_score[lane] = -np.inf
        touches[6][lane], touches[7][lane], touches[8][lane], touches[9][lane] = \
            0, -1, -np.inf, 0.0
        begin_attempt(lane, seed, limits, q, attempt_errors, progress)
        return taken
    goal[lane] = -1
    return taken
