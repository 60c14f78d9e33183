"""
Many goals in one call: ``solve_goals``, and the preference values of answers.

The Python layer runs one call per thread over a slice of the goals; each goal is the
same ``solve_goal`` call a single goal makes, or with lm the same arithmetic in lanes of
several goals at once: then it calls ``lanes.solve_lanes`` instead, itself. The two
never call each other, so that the two largest kernels compile in two processes at once
(``warm``). Calls ``solve``, ``preferences``, ``newton``, ``frames``, ``clock`` and
``codes``.
"""

import math

from ik_node.core import kernel_cache
from ik_node.core.kernel.clock import monotonic_seconds
from ik_node.core.kernel.codes import NOT_STARTED
from ik_node.core.kernel.frames import placed_frames
from ik_node.core.kernel.newton import workspace
from ik_node.core.kernel.preferences import preference
from ik_node.core.kernel.solve import goal_scratch, solve_goal
from numba import njit
import numpy as np

kernel_cache.register()


@njit(cache=True, nogil=True)
def preference_values(chain, limits, prefer, kind, seed, positions, values, scores):
    """Write ``preference``'s (value, score) of each configuration, at its own frames."""
    origins, axes, prismatic, tool = chain
    work = workspace(len(seed), kind)
    for row in range(len(positions)):
        placed_frames(origins, axes, prismatic, tool, positions[row], work[0], work[1],
                      work[2])
        values[row], scores[row] = preference(prefer, positions[row], seed, limits[3],
                                              limits[4], axes, prismatic, work[0], work[1],
                                              kind, work[8])


@njit(cache=True, nogil=True)
def solve_goals(chain, limits, collision, world, goal_positions, goal_quaternions, kind,
                seeds, real, integer, start_by, first_begins, positions, status, counts,
                errors, contacts, values, nearer):
    """
    Solve goals one after another, each by the same ``solve_goal`` call.

    The solver calls ``solve_lanes`` (same parameters, the results in a tuple) instead
    where ``lanes_apply`` says it solves these settings as ``solve_goal`` does.

    Without the GIL: the solver runs slices of a batch on several threads at once, and
    since each goal's answer depends on nothing but the goal, answers never depend on
    the number of threads or on which goals share a batch.

    :param goal_positions: (count, 3) goals in [m], or (count, 2) for PLANAR goals
    :param goal_quaternions: (count, 4) goal orientations (POSE goals only)
    :param seeds: (count, n) start configurations
    :param start_by: ``monotonic_seconds()`` after which no goal is begun (status
        NOT_STARTED), so a caller can bound a batch's time and still make progress;
        ``inf`` for none
    :param first_begins: whether the first goal begins even after ``start_by``
    :param positions: (count, n) result: answers
    :param status: (count,) result: status codes
    :param counts: (count, 2) result: iterations and restarts
    :param errors: (count, 2) result: position [m] and orientation [rad] errors
    :param contacts: (count, 3) result: ``solve_goal``'s contact of each goal
    :param values: (count,) result: the preference value of each answer
    :param nearer: (count, n + 2) result: ``solve_goal``'s nearer touching answer of each
    """
    scratch = goal_scratch(collision, seeds.shape[1])
    for goal in range(len(seeds)):
        if (goal > 0 or not first_begins) and start_by < math.inf and \
                monotonic_seconds() > start_by:
            status[goal], counts[goal, 0], counts[goal, 1] = NOT_STARTED, 0, 0
            errors[goal, 0], errors[goal, 1] = 0.0, 0.0
            positions[goal, :] = seeds[goal]
            contacts[goal, 0], contacts[goal, 1], contacts[goal, 2] = 0, 0, 0
            values[goal] = 0.0
            nearer[goal, 0] = np.nan
            continue
        outcome = solve_goal(chain, limits, collision, world, goal_positions[goal],
                             goal_quaternions[goal], kind, seeds[goal], real, integer,
                             positions[goal], contacts[goal], nearer[goal], scratch)
        status[goal], counts[goal, 0], counts[goal, 1] = outcome[0], outcome[1], outcome[2]
        errors[goal, 0], errors[goal, 1] = outcome[3], outcome[4]
        values[goal] = outcome[5]
