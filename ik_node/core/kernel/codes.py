"""
Status codes, goal kinds, methods and preferences: the numbers the kernels speak in.

What a solve reports, what a goal constrains, which inverse and which answer, and the
layout of the two settings arrays a solve takes. Numbers only. Calls nothing.
"""

# How a solve ended; the INVALID_* codes refuse a goal before any iteration.
CONVERGED, ITERATION_LIMIT, STALLED, TIME_BUDGET = 0, 1, 2, 3
INVALID_POSITION, INVALID_ORIENTATION, ZERO_QUATERNION, INVALID_SEED = 4, 5, 6, 7
# A batch goal left alone because the batch's start-by time had passed.
NOT_STARTED = 8
# A path point met only by answers that jump beyond the threshold.
JUMP = 9
# Every answer met collided (with the robot itself or the world), and no free one was met.
COLLISION = 10
# With ``stop_at_contact`` set: the first answer met touches by the spheres, and is in
# ``out`` for the exact check to decide (``restarts`` says which restart met it).
CONTACT = 11
# What a goal constrains: x, y (planar chains); x, y, z; or x, y, z and the orientation.
PLANAR, POSITION, POSE = 0, 1, 2
GOAL_KINDS = {'planar': PLANAR, 'position': POSITION, 'pose': POSE}
GOAL_ROWS = (2, 3, 6)
# The methods, in the order of settings.METHODS.
LM, DLS, PINV, SVD, TRANSPOSE = 0, 1, 2, 3, 4
# Which answer a solve returns, in the order of settings.PREFERENCES.
FIRST, NEAREST, CENTERED, MANIPULABILITY = 0, 1, 2, 3

# Layout of the two settings arrays a solve takes.
REAL_SETTINGS = ('position_tolerance', 'orientation_tolerance', 'orientation_weight',
                 'damping', 'singular_value_cutoff', 'max_joint_step', 'timeout')
INTEGER_SETTINGS = ('method', 'max_iterations', 'max_restarts', 'random_seed', 'prefer',
                    'first_restart', 'stop_at_contact')
