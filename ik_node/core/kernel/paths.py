"""
The points of a Cartesian path, solved in order and never jumping: ``solve_path_points``.

Calls ``newton``, ``collision``, ``packing``, ``goals``, ``joints``, ``clock`` and ``codes``.
"""

from ik_node.core import kernel_cache
from ik_node.core.kernel.clock import monotonic_seconds
from ik_node.core.kernel.codes import COLLISION, CONVERGED, GOAL_ROWS, JUMP, POSE, TIME_BUDGET
from ik_node.core.kernel.collision import collision_contact, collision_scratch
from ik_node.core.kernel.goals import quaternion_rotation
from ik_node.core.kernel.joints import restart_configuration
from ik_node.core.kernel.newton import attempt, NO_KNOWN, workspace
from ik_node.core.kernel.packing import model_views, world_views
from numba import njit
import numpy as np

kernel_cache.register()

# Restarts of a path point, near the previous answer. In the benchmark 3 of them lift
# the Panda's mean fraction from 0.58 to 0.66 and more gain nothing, while each costs a
# failing point a whole attempt.
_PATH_RESTARTS = 5


@njit(cache=True, nogil=True)
def solve_path_points(chain, limits, collision, world, goal_positions, goal_quaternions, kind,
                      seed, reach, real, integer, deadline, positions, contact):
    """
    Solve path points in order, each from the previous point's answer, never jumping.

    Point k starts from the answer of point k - 1 (the seed for k = 0); on a redundant
    chain its first attempt holds that answer's posture (``attempt``'s hold; restarts
    go without it, since near a singularity the damped inverse lets the hold pull
    against the step). Its answer must lie within ``reach`` of the previous one on
    every joint: a converged attempt beyond it is a jump and does not count. A failed
    attempt restarts from a seeded random configuration within half of ``reach`` around
    the previous answer, never from far away, whose answer would jump; at most
    ``_PATH_RESTARTS`` times. An answer in collision does not count either.
    The first point no attempt meets within reach, free, ends the path.

    :param limits: (lower, upper, wrapped, wrap_lower, wrap_upper, sample_low, sample_high)
        as ``solve_goal`` takes them; for paths nothing should wrap (a turn by 2 pi is a
        jump to a controller)
    :param goal_positions: (count, 3) points in [m], or (count, 2) for PLANAR points
    :param goal_quaternions: (count, 4) orientations, checked by the caller (POSE only)
    :param seed: (n,) configuration the path starts from
    :param reach: (n,) largest change of each joint between consecutive points, in [rad]
        or [m]
    :param deadline: ``monotonic_seconds()`` by which the path must be solved
    :param positions: (count, n) result: the answers of the points solved
    :param contact: (2,) result: the pair of the last collision met
    :return: (status, solved, iterations, position error [m], orientation error [rad]):
        status CONVERGED when every point was solved, else the status of point
        ``solved``, the first unsolved one -- COLLISION when an attempt met it within
        reach but in collision, JUMP when one met it only beyond reach, otherwise its
        last attempt's status; the errors are those of that point's closest
        configuration
    """
    dof = len(seed)
    lower, upper = limits[0], limits[1]
    bounds = (lower, upper, limits[2], limits[3], limits[4])
    method, max_iterations, max_restarts, random_seed = (integer[0], integer[1], integer[2],
                                                         integer[3])
    work = workspace(dof, kind)
    goal_rotation = np.empty((3, 3))
    previous, q, best = seed.copy(), np.empty(dof), np.empty(dof)
    low, high = np.empty(dof), np.empty(dof)
    best_errors = np.empty(3)
    hold = dof > GOAL_ROWS[kind]
    max_restarts = min(max_restarts, _PATH_RESTARTS)
    checking = len(collision[0]) > 0
    collision, world = model_views(collision), world_views(world)
    scratch = collision_scratch(collision)
    iterations = 0
    for point in range(len(goal_positions)):
        if kind == POSE:
            quaternion_rotation(goal_quaternions[point], goal_rotation)
        point_deadline = min(deadline, monotonic_seconds() + real[6])
        for j in range(dof):
            low[j] = max(previous[j] - 0.5 * reach[j], lower[j])
            high[j] = min(previous[j] + 0.5 * reach[j], upper[j])
        best_errors[0] = np.inf
        jumped, met, collided = False, False, False
        q[:] = previous
        restart = 0
        while True:
            status, count = attempt(
                chain, bounds, goal_positions[point], goal_rotation, kind, real, method,
                max_iterations, point_deadline, previous, hold and restart == 0, q, work, best,
                best_errors, q, NO_KNOWN, np.inf)
            iterations += count
            if status == CONVERGED:
                met = True
                for j in range(dof):
                    if abs(q[j] - previous[j]) > reach[j]:
                        met = False
                if met and checking and collision_contact(collision, world, work[0], scratch,
                                                          contact):
                    met, collided = False, True
                elif met:
                    break
                else:
                    jumped = True
            if status == TIME_BUDGET or restart >= max_restarts:
                break
            restart += 1
            # Numbered by point too, so every point draws its own configurations.
            restart_configuration(random_seed, point * (max_restarts + 1) + restart, low, high,
                                  q)
        if not met:
            if collided and status != TIME_BUDGET:
                status = COLLISION
            elif jumped and status != TIME_BUDGET:
                status = JUMP
            return status, point, iterations, best_errors[1], best_errors[2]
        positions[point, :] = q
        previous[:] = q
    return CONVERGED, len(goal_positions), iterations, 0.0, 0.0
