"""
A lane's goal after each attempt: ``solve_goal``'s bookkeeping, one lane at a time.

``attempt_ended`` does what ``solve_goal`` does between attempts -- the answer turned,
polished, checked by the spheres and weighed by the preference, or the fallback; then
the goal's outcome or its next restart -- on one lane's slice of ``lanes``' arrays, in
the same order and with the same kernels, so that a lane ends as the single solve does.
Calls ``preferences``, ``solve``, ``collision``, ``joints``, ``frames`` and ``codes``.
"""

from ik_node.core import kernel_cache
from ik_node.core.kernel.codes import (COLLISION, CONTACT, CONVERGED, FIRST, GOAL_ROWS,
                                       MANIPULABILITY, NEAREST, TIME_BUDGET)
from ik_node.core.kernel.collision import collision_contact, sure_contact
from ik_node.core.kernel.frames import placed_frames
from ik_node.core.kernel.joints import copy_vector, nearest_copy, projected
from ik_node.core.kernel.preferences import (enough_answers, polish, polish_target, preference,
                                             restart_start)
from ik_node.core.kernel.solve import contact_patience
from numba import njit
import numpy as np

kernel_cache.register()


@njit(cache=True, nogil=True, **kernel_cache.UNCOUNTED)
def begin_attempt(lane, start, limits, q, attempt_errors, progress):
    """Put an attempt from ``start`` (projected, as ``attempt`` begins) into a lane."""
    for j in range(len(start)):
        q[j, lane] = projected(start[j], limits[0][j], limits[1][j], limits[2][j], limits[3][j],
                               limits[4][j])
    attempt_errors[0, lane] = np.inf
    lowest, since, iterations = progress
    lowest[lane], since[lane], iterations[lane] = np.inf, 0, 0


@njit(cache=True, nogil=True, **kernel_cache.UNCOUNTED)
def write_outcome(goal, code, answer, lane, iterations, restart, position_error,
                  orientation_error, value, contact, results):
    """
    Write a goal's outcome as ``solve_goals`` writes ``solve_goal``'s.

    :param contact: (3,) ``solve_goal``'s contact
    """
    positions, status, counts, errors, contacts, values, nearer = results
    for j in range(answer.shape[0]):
        positions[goal, j] = answer[j, lane]
    status[goal], counts[goal, 0], counts[goal, 1] = code, iterations, restart
    errors[goal, 0], errors[goal, 1] = position_error, orientation_error
    contacts[goal, 0], contacts[goal, 1], contacts[goal, 2] = contact[0], contact[1], contact[2]
    values[goal] = value
    nearer[goal, 0] = np.nan


@njit(cache=True, nogil=True, **kernel_cache.UNCOUNTED)
def _placed(chain, values, lane, one_q, work):
    """Copy a lane's configuration into ``one_q`` and write its frames into ``work``."""
    for j in range(len(one_q)):
        one_q[j] = values[j, lane]
    placed_frames(chain[0], chain[1], chain[2], chain[3], one_q, work[0], work[1], work[2])


@njit(cache=True, nogil=True, **kernel_cache.UNCOUNTED)
def attempt_ended(lane, code, chain, goal_positions, seeds, real, integer, limits, kind,
                  checking, collision, world, scratch, lanes, touches, q, attempt_q,
                  attempt_errors, progress, one, results):
    """
    Do what ``solve_goal`` does after an attempt of a lane's goal, for every preference.

    A converged answer is turned to its copy nearest the seed and polished (``nearest``,
    ``centered``, ``manipulability`` on a redundant chain), checked by the spheres, and
    weighed by the preference; one the spheres touch is pending for the exact check
    (``stop_at_contact``) or collided; an attempt that did not converge leaves its best
    as the fallback, if free. Then the goal's outcome (CONVERGED, CONTACT, COLLISION or
    the attempt's), or a restart. ``solve_goal``'s names, one lane's slice of each.

    :return: True when the lane goes on with a restart, False when its goal is done
    """
    goal, rotation, deadline, best_errors, fallback_cost, out, restart, total_iterations = \
        lanes[0], lanes[2], lanes[3], lanes[4], lanes[5], lanes[6], lanes[7], lanes[8]
    pairs, marks, pending_restart, pending_errors, pending_q, pending_score = \
        touches[0], touches[1], touches[2], touches[3], touches[4], touches[5]
    answers, first_answer_restart, chosen, chosen_value, answer_errors = \
        touches[6], touches[7], touches[8], touches[9], touches[10]
    one_q, work, one_errors, unpolished, unpolished_errors, found, start, low, high, \
        one_rotation, anchor, scale = one
    lower, upper, wrapped, chain_lower, chain_upper = limits[0], limits[1], limits[2], \
        limits[3], limits[4]
    axes, prismatic = chain[1], chain[2]
    method, max_restarts, random_seed, prefer = integer[0], integer[2], integer[3], integer[4]
    stop_at_contact = len(integer) > 6 and integer[6] != 0
    g = goal[lane]
    seed, nearer = seeds[g], results[6]
    dof = len(seed)
    polishing = prefer != FIRST and dof > GOAL_ROWS[kind]
    total_iterations[lane] += progress[2][lane]
    if attempt_errors[0, lane] < best_errors[0, lane]:
        for k in range(3):
            best_errors[k, lane] = attempt_errors[k, lane]
    if code == CONVERGED:
        # The frames of the converged q, as its last ``evaluate`` left them, where the
        # checks, the polish or the manipulability read them (``solve_goal`` has them
        # from the attempt; here they cost a goal a sixth of its batch time).
        if checking or polishing or prefer == MANIPULABILITY:
            _placed(chain, attempt_q, lane, one_q, work)
        else:
            for j in range(dof):
                one_q[j] = attempt_q[j, lane]
        for k in range(3):
            one_errors[k] = attempt_errors[k, lane]
        if prefer != FIRST:
            nearest_copy(one_q, seed, wrapped, chain_lower, chain_upper)
        if polishing:
            copy_vector(one_q, unpolished)
            copy_vector(one_errors, unpolished_errors)
            for i in range(3):
                for j in range(3):
                    one_rotation[i, j] = rotation[i, j, lane]
            polish_target(prefer, seed, chain_lower, chain_upper, anchor, scale)
            polish(chain, (lower, upper, wrapped, chain_lower, chain_upper), goal_positions[g],
                   one_rotation, kind, real, method, deadline[lane], prefer, anchor, scale,
                   one_q, work, one_errors)
        hit = checking and collision_contact(collision, world, work[0], scratch, found)
        if hit and polishing:
            # The polish moved into a collision: take the answer as it converged.
            copy_vector(unpolished, one_q)
            copy_vector(unpolished_errors, one_errors)
            placed_frames(chain[0], chain[1], chain[2], chain[3], one_q, work[0], work[1],
                          work[2])
            hit = collision_contact(collision, world, work[0], scratch, found)
        if hit and stop_at_contact and (answers[lane] == 0 or prefer == NEAREST) and \
                not sure_contact(collision, world, work[0], scratch, found):
            _, score = preference(prefer, one_q, seed, chain_lower, chain_upper, axes,
                                  prismatic, work[0], work[1], kind, work[8])
            if marks[1, lane] == 0 or (prefer == NEAREST and score > pending_score[lane]):
                marks[1, lane], pending_restart[lane], pending_score[lane] = 1, restart[lane], \
                    score
                for j in range(dof):
                    pending_q[j, lane] = one_q[j]
                for k in range(3):
                    pending_errors[k, lane] = one_errors[k]
                pairs[2, lane], pairs[3, lane] = found[0], found[1]
        elif hit:
            marks[0, lane] = 1
            pairs[0, lane], pairs[1, lane] = found[0], found[1]
        else:
            value, score = preference(prefer, one_q, seed, chain_lower, chain_upper, axes,
                                      prismatic, work[0], work[1], kind, work[8])
            if score > chosen[lane]:
                chosen[lane], chosen_value[lane] = score, value
                for j in range(dof):
                    out[j, lane] = one_q[j]
                for k in range(3):
                    answer_errors[k, lane] = one_errors[k]
            if answers[lane] == 0:
                first_answer_restart[lane] = restart[lane]
            answers[lane] += 1
    elif answers[lane] == 0 and attempt_errors[0, lane] < fallback_cost[lane]:
        if checking:
            _placed(chain, attempt_q, lane, one_q, work)
        if not checking or not collision_contact(collision, world, work[0], scratch, found):
            fallback_cost[lane] = attempt_errors[0, lane]
            for j in range(dof):
                out[j, lane] = attempt_q[j, lane]
            marks[2, lane] = 1
    done = answers[lane] > 0 and enough_answers(prefer, answers[lane], restart[lane],
                                                first_answer_restart[lane], chosen_value[lane])
    out_of_time = code == TIME_BUDGET or restart[lane] >= max_restarts
    if not done and marks[1, lane] and answers[lane] == 0 and (
            out_of_time or
            restart[lane] - pending_restart[lane] >= contact_patience(pairs[3, lane])):
        write_outcome(g, CONTACT, pending_q, lane, total_iterations[lane],
                      pending_restart[lane], pending_errors[1, lane], pending_errors[2, lane],
                      0.0, (pairs[2, lane], pairs[3, lane], marks[2, lane]), results)
        return False
    if done or out_of_time:
        if answers[lane]:
            write_outcome(g, CONVERGED, out, lane, total_iterations[lane], restart[lane],
                          answer_errors[1, lane], answer_errors[2, lane], chosen_value[lane],
                          (pairs[0, lane], pairs[1, lane], 1), results)
            if marks[1, lane] and pending_score[lane] > chosen[lane]:
                for j in range(dof):
                    nearer[g, j] = pending_q[j, lane]
                nearer[g, dof], nearer[g, dof + 1] = pending_errors[1, lane], \
                    pending_errors[2, lane]
            return False
        _placed(chain, out, lane, one_q, work)
        value, _ = preference(prefer, one_q, seed, chain_lower, chain_upper, axes, prismatic,
                              work[0], work[1], kind, work[8])
        write_outcome(g, COLLISION if marks[0, lane] else code, out, lane,
                      total_iterations[lane], restart[lane], best_errors[1, lane],
                      best_errors[2, lane], value, (pairs[0, lane], pairs[1, lane],
                                                    marks[2, lane]), results)
        return False
    restart[lane] += 1
    restart_start(prefer, random_seed, restart[lane], seed, limits[5], limits[6], answers[lane],
                  chosen_value[lane], low, high, start)
    begin_attempt(lane, start, limits, q, attempt_errors, progress)
    return True
