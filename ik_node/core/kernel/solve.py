"""
One goal's whole solve in one compiled call: ``solve_goal``.

The first attempt from the seed, then restarts; the collision check of every answer
met; the preference among them. Newton's method ``theta <- theta + J^-1 (g - e)`` with
a choice of what J^-1 means. Calls ``preferences``, ``newton``, ``collision``,
``packing``, ``goals``, ``joints``, ``frames``, ``clock`` and ``codes``.
"""

from ik_node.core import kernel_cache
from ik_node.core.kernel.clock import monotonic_seconds
from ik_node.core.kernel.codes import (COLLISION, CONTACT, CONVERGED, FIRST, GOAL_ROWS,
                                       MANIPULABILITY, NEAREST, POSE, TIME_BUDGET)
from ik_node.core.kernel.collision import (carved_collision_scratch, collision_contact,
                                           packed_scratch_sizes, sure_contact)
from ik_node.core.kernel.frames import placed_frames
from ik_node.core.kernel.goals import check_goal
from ik_node.core.kernel.joints import copy_vector, nearest_copy, projected
from ik_node.core.kernel.newton import (attempt, carve, carved_workspace, goal_residual,
                                        NO_KNOWN, workspace_size)
from ik_node.core.kernel.packing import inlined_model_views, inlined_world_views
from ik_node.core.kernel.preferences import (enough_answers, FARTHER, polish, polish_target,
                                             preference, restart_start, SAME_ANSWER)
from numba import njit
import numpy as np

kernel_cache.register()

# With ``stop_at_contact``: restarts tried after the first answer whose spheres touch,
# for one they find free, before that answer goes to the exact check (an exact check
# costs about three attempts). Where two of the robot's links touch, one: a pair whose
# spheres touch in most postures (a UR arm's base and upper arm without an SRDF) touches
# after each restart too (measured, UR3: 45 -> 25 iterations a goal at the same 1.1
# exact checks). Where a link touches an obstacle, three: another posture is often clear
# of it (UR5 table: 0.29 -> 0.21 exact checks a goal for 0.9 more iterations).
SELF_CONTACT_PATIENCE = 1
WORLD_CONTACT_PATIENCE = 3


@njit(cache=True, nogil=True, inline='always', **kernel_cache.UNCOUNTED)
def contact_patience(other):
    """Return the restarts for a free answer after a touching one with ``other`` (a link >= 0)."""
    return SELF_CONTACT_PATIENCE if other >= 0 else WORLD_CONTACT_PATIENCE


@njit(cache=True, nogil=True, **kernel_cache.UNCOUNTED)
def _chain_frames(chain, q, work):
    """Write the frames of q into ``workspace`` arrays (``placed_frames``)."""
    origins, axes, prismatic, tool = chain
    placed_frames(origins, axes, prismatic, tool, q, work[0], work[1], work[2])


@njit(cache=True, nogil=True)
def goal_scratch(collision, dof):
    """
    Return ``solve_goal``'s working memory for a chain of ``dof`` joints and a packed model.

    (floats, flags, integers): allocated by its caller, once a thread or a batch, so that
    ``solve_goal`` allocates nothing and runs without reference counts; any goal kind.
    """
    floats, flags = packed_scratch_sizes(collision)
    return (np.empty(floats + _search_floats(dof, POSE)), np.zeros(flags, np.bool_),
            np.zeros(4, np.int64))


@njit(cache=True, nogil=True, inline='always')
def _search_floats(dof, kind):
    """Return the floats ``_search`` carves: the goal's rotation, its vectors, ``attempt``'s."""
    return 9 + 8 * dof + 15 + workspace_size(dof, kind)


@njit(cache=True, nogil=True, **kernel_cache.UNCOUNTED)
def solve_goal(chain, limits, collision, world, goal_position, goal_quaternion, kind, seed,
               real, integer, out, contact, nearer, scratch):
    """
    Solve one goal by Newton's method with restarts; write the preferred configuration.

    Attempts (``attempt``) run from the seed, then from seeded random configurations,
    until the preference has its answer, ``max_restarts`` are used or the time budget
    ends. ``first`` takes the first answer met. ``nearest`` restarts near the seed
    before far from it (``_NEIGHBOURHOOD``) and compares the first answer, unless it is
    near the seed already, with a few more (``enough_answers``); ``centered`` and
    ``manipulability`` compare ``_CANDIDATES`` answers. On a redundant chain every
    answer but ``first``'s is first moved along its self-motion towards the preference
    (``polish``). Unconverged, the answer is the lowest-cost configuration seen.

    With a collision model, an attempt that converges into a collision is no answer: the
    solve goes on with the next restart. Unconverged, the answer is then the lowest-cost
    end of an attempt that is free, and ``contact[2]`` says whether there was one.
    With ``stop_at_contact`` (the model has exact geometry), an answer whose spheres touch
    is the exact check's to decide: with no free answer met, the solve returns CONTACT
    with it (after ``contact_patience`` more restarts); ``nearest`` with a free answer
    returns that, and in ``nearer`` the nearest touching answer when it is nearer still.

    :param chain: (origins, axes, prismatic, tool) arrays of the chain
    :param limits: (lower, upper, wrapped, wrap_lower, wrap_upper, sample_low,
        sample_high): the clipping bounds, the full-turn joints and the chain's limits,
        and the range restarts are drawn from
    :param goal_position: (3,) goal in [m], or (2,) for PLANAR goals
    :param goal_quaternion: (4,) goal orientation (x, y, z, w), any finite size; used
        for POSE goals only
    :param collision: the collision model's packed arrays (see the collision section); a
        model with no sphere checks nothing
    :param world: the world's packed array
    :param kind: PLANAR, POSITION or POSE
    :param seed: (n,) start configuration
    :param real: float settings in the order of ``REAL_SETTINGS``
    :param integer: integer settings in the order of ``INTEGER_SETTINGS``
    :param out: (n,) result: the answer
    :param contact: (3,) result: the pair of the last collision met (link, link or -1 -
        obstacle), and 1 when ``out`` is free (converged, checked, or nothing to check)
    :param nearer: (n + 2,) result: with ``nearest`` and ``stop_at_contact``, an answer
        nearer the seed than ``out`` whose spheres touch, then its position and
        orientation errors; NaN first when there is none
    :param scratch: ``goal_scratch(collision, n)``, of this thread alone
    :return: (status, iterations, restarts, position error [m], orientation error [rad],
        preference value of the answer, see ``preference``); status is an INVALID_*
        code, and nothing else is set, for a goal ``check_goal`` refuses; COLLISION when
        every converged attempt collided; unconverged, the errors are those of the
        lowest-cost configuration seen
    """
    # No allocation and no reference counts: a solve whose seed already meets its goal
    # took 2.8 us inside this call, a quarter of it in the atomic counts of the arrays
    # passed on, and its call from Python 2.4 us, most of it making and freeing a counted
    # record of each of the 26 arrays (0.7 us uncounted). The working memory is the
    # caller's (``goal_scratch``); the goal's rotation first in the search's part, then
    # what ``_search`` carves.
    floats, flags, pairs = scratch
    collision_floats, _ = packed_scratch_sizes(collision)
    buffer = floats[collision_floats:collision_floats + _search_floats(len(seed), kind)]
    goal_rotation = buffer[:9].reshape((3, 3))
    code = check_goal(goal_position, goal_quaternion, kind, seed, goal_rotation)
    if code:
        return code, 0, 0, 0.0, 0.0, 0.0
    checking = len(collision[0]) > 0
    prefer, first_restart = integer[4], integer[5] if len(integer) > 5 else 0
    if not checking and first_restart == 0 and (prefer == FIRST or prefer == NEAREST):
        # ``_search`` would meet the goal at a seed that meets it in its first evaluation,
        # and for ``first`` and ``nearest`` take that answer (0 from the seed: nearer
        # there is none) with no check to make: the same outcome, without its set-up
        # (the search's views, the polish's target), a third of a 0-iteration solve.
        met, position_error, orientation_error = _seed_meets_goal(
            chain, limits, goal_position, goal_rotation, kind, seed, real, buffer[9:])
        if met:
            copy_vector(seed, out)
            contact[0], contact[1], contact[2] = 0, 0, 1
            nearer[0] = np.nan
            return CONVERGED, 0, 0, position_error, orientation_error, 0.0
    for index in range(len(pairs)):
        pairs[index] = 0
    # The model and world go on packed: their views are made in the search
    # (``inlined_model_views``).
    return _search(chain, limits, collision, world, checking,
                   carved_collision_scratch(collision, floats, flags), goal_position,
                   goal_rotation, kind, seed, real, integer, out, contact, nearer, pairs,
                   buffer)


@njit(cache=True, nogil=True, **kernel_cache.UNCOUNTED)
def _seed_meets_goal(chain, limits, goal_position, goal_rotation, kind, seed, real, buffer):
    """
    Return (met, position error, orientation error) of the seed as it stands.

    Met when the seed lies within the clipping bounds (``attempt`` would not move it
    before its first evaluation) and meets both tolerances there, as ``attempt`` judges
    it. ``buffer`` holds the frames and residual of the evaluation.
    """
    for j in range(len(seed)):
        if projected(seed[j], limits[0][j], limits[1][j], limits[2][j], limits[3][j],
                     limits[4][j]) != seed[j]:
            return False, 0.0, 0.0
    dof = len(seed)
    frames, at = carve(buffer, 0, 16 * dof)
    tip, at = carve(buffer, at, 16)
    local, at = carve(buffer, at, 16)
    residual, at = carve(buffer, at, GOAL_ROWS[kind])
    _, position_error, orientation_error = goal_residual(
        chain, seed, goal_position, goal_rotation, kind, real[2], frames.reshape((dof, 4, 4)),
        tip.reshape((4, 4)), local.reshape((4, 4)), residual)
    met = position_error < real[0] and (kind != POSE or orientation_error < real[1])
    return met, position_error, orientation_error


@njit(cache=True, nogil=True, **kernel_cache.UNCOUNTED)
def _search(chain, limits, collision, world, checking, scratch, goal_position, goal_rotation,
            kind, seed, real, integer, out, contact, nearer, pairs, buffer):
    """Run ``solve_goal``'s attempts in its working memory; return its outcome."""
    collision, world = inlined_model_views(collision), inlined_world_views(world)
    bounds = (limits[0], limits[1], limits[2], limits[3], limits[4])
    wrapped, chain_lower, chain_upper = limits[2], limits[3], limits[4]
    sample_low, sample_high = limits[5], limits[6]
    method, max_iterations, max_restarts, random_seed, prefer = (
        integer[0], integer[1], integer[2], integer[3], integer[4])
    first_restart = integer[5] if len(integer) > 5 else 0
    stop_at_contact = len(integer) > 6 and integer[6] != 0
    deadline = monotonic_seconds() + real[6]
    dof = len(seed)
    axes, prismatic = chain[1], chain[2]
    found, pending_pair = pairs[:2], pairs[2:]
    best_errors, at = carve(buffer, 9, 3)  # after the goal's rotation (``solve_goal``)
    best_errors[0], best_errors[1], best_errors[2] = np.inf, 0.0, 0.0
    attempt_best, at = carve(buffer, at, dof)
    attempt_errors, at = carve(buffer, at, 3)
    answer_errors, at = carve(buffer, at, 3)
    low, at = carve(buffer, at, dof)
    high, at = carve(buffer, at, dof)
    anchor, at = carve(buffer, at, dof)
    scale, at = carve(buffer, at, dof)
    unpolished, at = carve(buffer, at, dof)
    unpolished_errors, at = carve(buffer, at, 3)
    pending_errors, at = carve(buffer, at, 3)
    pending_q, at = carve(buffer, at, dof)
    q, at = carve(buffer, at, dof)
    work, at = carved_workspace(buffer, at, dof, kind)
    frames, tip, pulling = work[0], work[1], work[8]
    copy_vector(seed, q)
    polishing = prefer != FIRST and dof > GOAL_ROWS[kind]
    polish_target(prefer, seed, chain_lower, chain_upper, anchor, scale)
    copy_vector(seed, out)
    contact[0], contact[1], contact[2] = 0, 0, 0 if checking else 1
    iterations, restart = 0, first_restart
    answers, first_answer_restart = 0, -1
    chosen, chosen_value, fallback_cost = -np.inf, 0.0, np.inf
    collided = False
    pending, pending_restart, pending_score = False, 0, -np.inf
    nearer[0] = np.nan
    if restart > 0:  # a solve taken up again where the exact check turned an answer down
        restart_start(prefer, random_seed, restart, seed, sample_low, sample_high, 0, 0.0,
                      low, high, q)
    while True:
        attempt_errors[0] = np.inf
        status, attempt_iterations = attempt(
            chain, bounds, goal_position, goal_rotation, kind, real, method, max_iterations,
            deadline, seed, dof < 0, q, work, attempt_best, attempt_errors, out,
            SAME_ANSWER if prefer == NEAREST and answers else NO_KNOWN,
            chosen_value + FARTHER if prefer == NEAREST and answers else np.inf)
        iterations += attempt_iterations
        if attempt_errors[0] < best_errors[0]:
            copy_vector(attempt_errors, best_errors)
        if status == CONVERGED:
            if prefer != FIRST:
                nearest_copy(q, seed, wrapped, chain_lower, chain_upper)
            if polishing:
                copy_vector(q, unpolished)
                copy_vector(attempt_errors, unpolished_errors)
                polish(chain, bounds, goal_position, goal_rotation, kind, real, method,
                       deadline, prefer, anchor, scale, q, work, attempt_errors)
            # frames hold the joint frames of q, the converged (or polished) configuration.
            hit = checking and collision_contact(collision, world, frames, scratch, found)
            if hit and polishing:
                # The polish moved into a collision: take the answer as it converged.
                copy_vector(unpolished, q)
                copy_vector(unpolished_errors, attempt_errors)
                _chain_frames(chain, q, work)
                hit = collision_contact(collision, world, frames, scratch, found)
            if hit and stop_at_contact and (answers == 0 or prefer == NEAREST) and \
                    not sure_contact(collision, world, frames, scratch, found):
                # Spheres hold their links with some excess: the real geometry decides.
                # First ``contact_patience`` more restarts: an answer the spheres find free
                # needs no exact check, which costs more than an attempt. ``nearest``
                # keeps the nearest such answer, to weigh against the free ones.
                _, score = preference(prefer, q, seed, chain_lower, chain_upper, axes,
                                      prismatic, frames, tip, kind, pulling)
                if not pending or (prefer == NEAREST and score > pending_score):
                    pending, pending_restart, pending_score = True, restart, score
                    copy_vector(q, pending_q)
                    copy_vector(attempt_errors, pending_errors)
                    pending_pair[0], pending_pair[1] = found[0], found[1]
            elif hit:
                collided = True
                contact[0], contact[1] = found[0], found[1]
            else:
                value, score = preference(prefer, q, seed, chain_lower, chain_upper, axes,
                                          prismatic, frames, tip, kind, pulling)
                if score > chosen:
                    chosen, chosen_value = score, value
                    copy_vector(q, out)
                    copy_vector(attempt_errors, answer_errors)
                if answers == 0:
                    first_answer_restart = restart
                answers += 1
        elif answers == 0 and attempt_errors[0] < fallback_cost:
            # No answer yet: keep the closest configuration of this attempt, if free.
            if checking:
                _chain_frames(chain, attempt_best, work)
            if not checking or not collision_contact(collision, world, frames, scratch,
                                                     found):
                fallback_cost = attempt_errors[0]
                copy_vector(attempt_best, out)
                contact[2] = 1
        # After an answer, whatever this attempt met: nearest's checks count restarts.
        if answers and enough_answers(prefer, answers, restart, first_answer_restart,
                                      chosen_value):
            break
        if pending and answers == 0 and (
                status == TIME_BUDGET or restart >= max_restarts or
                restart - pending_restart >= contact_patience(pending_pair[1])):
            # Taken up again, the solve goes on after the touching answer's restart, so
            # that a later one the spheres touch gets its exact check too.
            copy_vector(pending_q, out)
            contact[0], contact[1] = pending_pair[0], pending_pair[1]
            return CONTACT, iterations, pending_restart, pending_errors[1], pending_errors[2], \
                0.0
        if status == TIME_BUDGET or restart >= max_restarts:
            break
        restart += 1
        restart_start(prefer, random_seed, restart, seed, sample_low, sample_high, answers,
                      chosen_value, low, high, q)
    if answers:
        contact[2] = 1
        if pending and pending_score > chosen:
            copy_vector(pending_q, nearer)
            nearer[dof], nearer[dof + 1] = pending_errors[1], pending_errors[2]
        return CONVERGED, iterations, restart, answer_errors[1], answer_errors[2], chosen_value
    if collided:
        status = COLLISION
    if prefer == MANIPULABILITY:  # the one preference that reads the frames
        _chain_frames(chain, out, work)
    value, _ = preference(prefer, out, seed, chain_lower, chain_upper, axes, prismatic, frames,
                          tip, kind, pulling)
    return status, iterations, restart, best_errors[1], best_errors[2], value
