"""
All the distinct answers of one goal, each converged and free: ``solve_all_goal``.

Calls ``newton``, ``collision``, ``packing``, ``goals``, ``joints``, ``clock`` and ``codes``.
"""

import math

from ik_node.core import kernel_cache
from ik_node.core.kernel.clock import monotonic_seconds
from ik_node.core.kernel.codes import CONVERGED, TIME_BUDGET
from ik_node.core.kernel.collision import collision_contact, collision_scratch, sure_contact
from ik_node.core.kernel.goals import check_goal
from ik_node.core.kernel.joints import nearest_copy, restart_configuration, TWO_PI
from ik_node.core.kernel.newton import attempt, NO_KNOWN, workspace
from ik_node.core.kernel.packing import model_views, world_views
from numba import njit
import numpy as np

kernel_cache.register()

# ``solve_all_goal`` ends once this many attempts in a row found no new answer.
_ALL_PATIENCE = 256
# Once the answers are full, an answer is new when it lies this many times farther from
# every kept answer than the two closest kept ones from each other (new ground, not a
# finer spread over ground already covered).
_NEW_GROUND = 2.0


@njit(cache=True, nogil=True, **kernel_cache.UNCOUNTED)
def _distance(a, b, wrapped):
    """Return the largest difference of any joint of two answers (full turns aside)."""
    largest = 0.0
    for j in range(len(a)):
        difference = a[j] - b[j]
        if wrapped[j]:
            difference = (difference + math.pi) % TWO_PI - math.pi
        largest = max(largest, abs(difference))
    return largest


@njit(cache=True, nogil=True, **kernel_cache.UNCOUNTED)
def _change(q, seed):
    """Return the largest change of any joint from the seed."""
    largest = 0.0
    for j in range(len(q)):
        largest = max(largest, abs(q[j] - seed[j]))
    return largest


@njit(cache=True, nogil=True, **kernel_cache.UNCOUNTED)
def answer_place(q, seed, wrapped, distinct, kept, count):
    """
    Return where ``keep_answer`` puts q among the first ``count`` rows of ``kept``.

    Two answers are the same when every joint differs by less than ``distinct``; of two
    same answers the one nearer the seed stays. When ``kept`` is full, q takes the place
    of one of the two closest kept answers if it lies farther from every kept answer than
    they lie from each other: a redundant chain's samples then spread over all its
    families of answers instead of filling up with the first family found.

    :return: (row, or -1 for none; whether q is new: a row added, or a place taken
        more than _NEW_GROUND times farther from the others than the closest two)
    """
    nearest, gap = -1, np.inf
    for other in range(count):
        distance = _distance(q, kept[other], wrapped)
        if distance < gap:
            nearest, gap = other, distance
    if gap < distinct:
        return (nearest if _change(q, seed) < _change(kept[nearest], seed) else -1), False
    if count < len(kept):
        return count, True
    closest, place = np.inf, -1
    for first in range(count):
        for second in range(first + 1, count):
            distance = _distance(kept[first], kept[second], wrapped)
            if distance < closest:
                closest, place = distance, second
    if gap <= closest:
        return -1, False
    return place, gap > _NEW_GROUND * closest


@njit(cache=True, nogil=True)
def keep_answer(q, q_errors, seed, wrapped, distinct, kept, kept_errors, count):
    """
    Keep q among the first ``count`` rows of ``kept`` where ``answer_place`` says.

    :return: (the new count, whether q is new, see ``answer_place``)
    """
    place, new = answer_place(q, seed, wrapped, distinct, kept, count)
    if place >= 0:
        kept[place] = q
        kept_errors[place, 0], kept_errors[place, 1] = q_errors[1], q_errors[2]
    return max(count, place + 1), new


@njit(cache=True, nogil=True)
def solve_all_goal(chain, limits, collision, world, goal_position, goal_quaternion, kind, seed,
                   real, integer, budget, distinct, answers, errors, touching, touching_errors):
    """
    Find the distinct answers of one goal by many attempts, within a time budget.

    Attempts run from the seed, then from the seeded random restarts of ``solve_goal``,
    until ``budget`` seconds have passed or _ALL_PATIENCE attempts in a row found nothing
    new. Each converged, collision-free answer is turned to the copy of its full-turn
    joints nearest the seed, and kept unless an answer already kept is the same, in
    which case the nearer of the two to the seed stays; a full ``answers`` keeps its
    answers spread (``keep_answer``). Converged answers whose spheres touch are kept apart in
    ``touching`` the same way, since the spheres' excess over the links makes some free
    branches touch: the caller's exact check decides them. Answers are not polished: on a
    redundant chain they are samples of the self-motion, as many as fit.

    :param budget: time in [s]; ``timeout`` and ``max_restarts`` do not apply
    :param distinct: two answers are one when every joint differs by less than this
        (full-turn joints modulo 2 pi), in [rad] or [m]
    :param answers: (capacity, n) result: the answers, in the order found
    :param errors: (capacity, 2) result: their position [m] and orientation [rad] errors
    :param touching: (room, n) result: distinct converged answers whose spheres touch,
        for an exact check to decide (room 0: such answers collide)
    :param touching_errors: (room, 2) result: their errors
    :return: (code, count, attempts, touching count): code 0, or the INVALID_* code of
        ``check_goal``
    """
    goal_rotation = np.empty((3, 3))
    code = check_goal(goal_position, goal_quaternion, kind, seed, goal_rotation)
    if code:
        return code, 0, 0, 0
    bounds = (limits[0], limits[1], limits[2], limits[3], limits[4])
    wrapped, chain_lower, chain_upper = limits[2], limits[3], limits[4]
    method, max_iterations, random_seed = integer[0], integer[1], integer[3]
    deadline = monotonic_seconds() + budget
    dof = len(seed)
    work = workspace(dof, kind)
    checking = len(collision[0]) > 0
    collision, world = model_views(collision), world_views(world)
    scratch = collision_scratch(collision)
    found = np.zeros(2, dtype=np.int64)
    best, attempt_errors = np.empty(dof), np.empty(3)
    q = seed.copy()
    count, attempts, stale, touched = 0, 0, 0, 0
    while stale < _ALL_PATIENCE:
        attempt_errors[0] = np.inf
        status, _ = attempt(chain, bounds, goal_position, goal_rotation, kind, real, method,
                            max_iterations, deadline, seed, dof < 0, q, work, best,
                            attempt_errors, q, NO_KNOWN, math.inf)
        attempts += 1
        stale += 1
        if status == CONVERGED:
            hit = checking and collision_contact(collision, world, work[0], scratch, found)
            nearest_copy(q, seed, wrapped, chain_lower, chain_upper)
            if not hit:
                count, fresh = keep_answer(q, attempt_errors, seed, wrapped, distinct, answers,
                                           errors, count)
            elif sure_contact(collision, world, work[0], scratch, found):
                fresh = False  # a link in a box: no exact check would find it free
            else:
                touched, fresh = keep_answer(q, attempt_errors, seed, wrapped, distinct,
                                             touching, touching_errors, touched)
            if fresh:
                stale = 0
        if status == TIME_BUDGET or monotonic_seconds() > deadline:
            break
        restart_configuration(random_seed, attempts, limits[5], limits[6], q)
    return 0, count, attempts, touched
