"""
The compiled arithmetic of ik_node, one module per purpose.

Every function here is plain loops over small arrays, compiled by numba in nopython
mode, so that one goal's whole solve -- every iteration, restart and time check -- runs
without touching the interpreter. ``solver.py`` validates input and builds the arrays;
these functions trust them. No Python objects, strings or exceptions live here: a solve
reports a status code, which the Python layer turns into a reason.

The rooms, each calling only those below it (a test checks it):

=============== ==========================================================================
``batch``       many goals in one call (``solve_goals``), preference values of answers
``lanes``       an lm batch in lanes: one iteration of several goals at once
``lane_ends``   a lane's goal between attempts: solve_goal's bookkeeping, lane by lane
``lane_math``   the lanes' arithmetic: evaluate and the damped step, lane last
``simd``        eight lanes as one value: 8-tuples that become vector instructions
``solutions``   all the distinct answers of one goal (``solve_all_goal``)
``paths``       the points of a Cartesian path in order, never jumping
``servo``       one servo tick: a damped step within every limit, collisions looked ahead
``solve``       one goal's whole solve (``solve_goal``): attempts, restarts, checks
``preferences`` which answer (nearest, centered, manipulability), where restarts look
``newton``      one Newton attempt: ``theta <- theta + J^-1 (g - e)`` iterated
``steps``       what J^-1 means: the steps of lm, dls, pinv, svd and transpose
``linalg``      Cholesky, the Jacobi SVD, the Gram matrix
``collision``   the spheres against each other and the world's primitives and cloud
``hulls``       two links' convex hulls (GJK): apart, or meeting
``obstacles``   the world's primitives: a point's gap, a link's outline beside a box
``clouds``      point clouds: downsampled, the robot filtered out, gridded, queried
``points``      a cloud's points against a link's own mesh or primitive
``packing``     the packed collision model and world, and their views
``goals``       a goal's checks before any iteration, a quaternion's rotation
``frames``      forward kinematics (eq. 2-4), the Jacobian (eq. 17-25), the log map
``joints``      limits, full turns, restart configurations, blocked joints
``timing``      a joint path's timing: its grid, the quintic check, the added points
``topp``        TOPP-RA on the natural spline through a path's points, on a grid
``clock``       CLOCK_MONOTONIC in nopython mode
``codes``       status codes, goal kinds, methods, preferences, settings layout
``fitting``     the sphere fit's loops (``spheres.py`` calls it), apart from the solve
``decimals``    text as numbers, as ``float`` reads it (Eisel-Lemire): goal files
``text``        numbers as ``repr`` writes them (Ryu): the offline solve command's rows
=============== ==========================================================================

Functions that allocate nothing (and call only such functions) are compiled with
``kernel_cache.UNCOUNTED`` (``_nrt=False``): without numba's reference counts, which
cost an atomic increment and decrement for every array a function names (a tuple's
member, a row taken as a view). Those counts were 40 % of a self-collision check's time;
single solves with a collision model ran 10-20 % faster without them. The flag also
passes to what such a function calls, so one that allocates (``np.empty``, a slice copy
``a[:] = b``) keeps the counts, and the compile says so. The single solve's entry
(``solve_goal``) is one of them, its working memory allocated by its caller
(``goal_scratch``): called from Python, an uncounted function also skips making and
freeing a counted record of each array it is given (26 of them: 2.4 us counted, 0.7 us
not).

The public names the rest of ik_node uses are importable from here. With
``NUMBA_DISABLE_JIT=1`` the same source runs as plain Python (slowly), for debugging;
only the clock then comes from ``time.monotonic``. The compiled cache is keyed by a
digest of every file of this package and of what it imports (``kernel_cache``), so an
edit to any room recompiles every kernel that calls it.
"""

from ik_node.core.kernel.batch import preference_values, solve_goals
from ik_node.core.kernel.clock import monotonic_seconds
from ik_node.core.kernel.clouds import build_cloud, cloud_points_within, empty_cloud, gather_points
from ik_node.core.kernel.codes import (COLLISION, CONTACT, CONVERGED, FIRST, GOAL_KINDS,
                                       INTEGER_SETTINGS, INVALID_ORIENTATION, INVALID_POSITION,
                                       INVALID_SEED, ITERATION_LIMIT, JUMP, NOT_STARTED, POSITION,
                                       REAL_SETTINGS, STALLED, TIME_BUDGET, ZERO_QUATERNION)
from ik_node.core.kernel.collision import (collision_contact, collision_scratch,
                                           configuration_contacts, pair_contacts, pair_hulls,
                                           placed_spheres, sphere_contacts)
from ik_node.core.kernel.decimals import read_decimal_rows
from ik_node.core.kernel.frames import (chain_frames, chain_kinematics, forward_kinematics,
                                        jacobian, log_map)
from ik_node.core.kernel.goals import check_goal, first_invalid_goal, quaternion_rotation
from ik_node.core.kernel.hulls import APART, MEET, UNDECIDED
from ik_node.core.kernel.joints import (nearest_copy, project, release_blocked,
                                        restart_configuration)
from ik_node.core.kernel.lanes import lanes_apply, solve_lanes
from ik_node.core.kernel.linalg import cholesky_solve, singular_value_decomposition
from ik_node.core.kernel.paths import solve_path_points
from ik_node.core.kernel.points import points_touch_mesh, points_touch_primitive
from ik_node.core.kernel.preferences import manipulability, preference
from ik_node.core.kernel.servo import SERVO_LIMITS, servo_step
from ik_node.core.kernel.solutions import answer_place, keep_answer, solve_all_goal
from ik_node.core.kernel.solve import goal_scratch, solve_goal
from ik_node.core.kernel.steps import newton_step
from ik_node.core.kernel.text import row_bytes, write_answer_rows
from ik_node.core.kernel.timing import time_path

__all__ = ['answer_place', 'APART', 'build_cloud', 'chain_frames', 'chain_kinematics',
           'check_goal', 'cholesky_solve', 'cloud_points_within', 'COLLISION', 'collision_contact',
           'collision_scratch', 'configuration_contacts', 'CONTACT', 'CONVERGED', 'empty_cloud',
           'FIRST',
           'first_invalid_goal', 'forward_kinematics', 'gather_points', 'GOAL_KINDS',
           'goal_scratch',
           'INTEGER_SETTINGS', 'INVALID_ORIENTATION', 'INVALID_POSITION', 'INVALID_SEED',
           'ITERATION_LIMIT', 'jacobian', 'JUMP', 'keep_answer', 'lanes_apply', 'log_map',
           'manipulability',
           'MEET', 'monotonic_seconds', 'nearest_copy', 'newton_step', 'NOT_STARTED',
           'pair_contacts', 'pair_hulls', 'placed_spheres', 'points_touch_mesh',
           'points_touch_primitive', 'POSITION', 'preference',
           'preference_values', 'project', 'quaternion_rotation', 'REAL_SETTINGS',
           'read_decimal_rows', 'release_blocked', 'restart_configuration', 'row_bytes',
           'SERVO_LIMITS', 'servo_step',
           'singular_value_decomposition',
           'solve_all_goal', 'solve_goal', 'solve_goals', 'solve_lanes', 'solve_path_points',
           'sphere_contacts',
           'STALLED', 'TIME_BUDGET', 'time_path', 'UNDECIDED', 'write_answer_rows',
           'ZERO_QUATERNION']
