"""
Which answer a solve returns, and where its restarts look for it.

Nearest to the seed, centered in the limits, most manipulable; the polish of a
redundant chain's answer along its self-motion towards the preference; where restart k
starts (near the seed first for ``nearest``). Calls ``newton``, ``frames``,
``linalg``, ``joints`` and ``codes``.
"""

import math

from ik_node.core import kernel_cache
from ik_node.core.kernel.codes import CENTERED, CONVERGED, FIRST, MANIPULABILITY, NEAREST, POSE
from ik_node.core.kernel.frames import jacobian
from ik_node.core.kernel.joints import restart_configuration
from ik_node.core.kernel.linalg import cholesky_solve, gram_matrix
from ik_node.core.kernel.newton import attempt, evaluate, NO_KNOWN
from numba import njit
import numpy as np

kernel_cache.register()

# ``nearest``: restart k starts within _NEIGHBOURHOOD * 2^(k - 1) of the seed on every
# joint (doubled every restart until the whole range is covered), so the near branches
# are tried before the far ones (a long chain's far restarts may all stall). After the
# first answer, _NEAREST_CHECKS more restarts look for a nearer one, within the answer's
# own distance: from the seed Newton may head for a far branch (its basins are not the
# branches), on held-out UR5 goals for 5 in 200, by up to 3.7 rad more than a known
# answer (on the Panda, another part of its self-motion than the polish reaches). An
# answer within _NEAR_ENOUGH of the seed on every joint needs no look. The benchmark's
# offset goals, as near as the known answer: Panda 97.6 % -> 99.2 %, UR5 97.6 -> 99.4 %.
# The checks are restarts, whatever each meets (until issue 43 the look went on until
# one converged after the fourth, often many more), and a restart that comes within
# SAME_ANSWER [rad] of the answer already found, on every joint, is heading for that
# answer (Newton's basin around an answer is wider, and two answers of a 6R arm are far
# apart): it ends there, as stalled, without the iterations that would only meet it
# again; and so does one that, after its first steps (``newton.FAR_AFTER``), is farther
# from the seed on some joint than the answer's own joint change plus FARTHER [rad]: it
# heads for an answer no nearer. Five checks so, against four before, on 1,000 goals of the
# speed benchmark's sets (random and near seeds), Newton iterations a goal and the share
# as near as the known answer: UR5 46.0 -> 43.2 and 98.9 -> 99.6 %, 19.2 -> 14.9 and
# 99.1 -> 98.9 %; Panda 65.9 -> 54.2 and 97.4 -> 96.7 %, 17.4 -> 17.6 and 100 -> 99.5 %.
# (FARTHER 0.2: Panda 49.3 and 96.1 %; six checks: Panda 59.1 and 97.5 %, UR5 48.7.)
_NEIGHBOURHOOD = 0.25
SAME_ANSWER = 0.1
FARTHER = 0.5
_NEAREST_CHECKS = 5
_NEAR_ENOUGH = 0.25
# ``centered`` and ``manipulability`` compare this many answers (the first attempt's and
# those of restarts).
_CANDIDATES = 4
# On a redundant chain each answer is then moved along its self-motion towards the
# preference (``polish``): at most this many rounds of a null-space step and Newton
# iterations back onto the goal. The step of ``nearest`` and ``centered`` descends the
# p-norm of the (scaled) change, p = _POLISH_EXPONENT, a smooth stand-in for its largest
# joint; that of ``manipulability`` climbs log(manipulability), at most
# _MANIPULABILITY_STEP on any joint. On the Panda's offset goals 2 rounds met 96.4 % at
# 25 us, 4 rounds 96.6 % at 31 us, 1 round 92 % at 21 us (first: 16 us).
_POLISH_ROUNDS = 2
_POLISH_HALVINGS = 1
_POLISH_ITERATIONS = 10
_POLISH_EXPONENT = 64
_MANIPULABILITY_STEP = 0.2
_GOLDEN = 0.5 * (math.sqrt(5.0) - 1.0)


@njit(cache=True, nogil=True, **kernel_cache.UNCOUNTED)
def manipulability(axes, prismatic, frames, tip, kind, pulling):
    """
    Return Yoshikawa's manipulability sqrt(det(J J^T)) over a goal's rows, at ``frames``.

    J is the geometric Jacobian, unweighted: the position rows for POSITION and PLANAR
    goals, all six for POSE. Leaves J in ``pulling[0]``, J J^T in ``pulling[1]`` and its
    Cholesky factor in ``pulling[2]`` for ``_manipulability_gradient``.

    :return: the manipulability, 0 at a singularity
    """
    geometric, gram, factor, column, solved = (pulling[0], pulling[1], pulling[2],
                                               pulling[3], pulling[4][0])
    jacobian(axes, prismatic, frames, tip, POSE, 1.0, geometric)
    rows = len(column)
    gram_matrix(geometric, rows, gram)
    column[:] = 0.0
    if not cholesky_solve(gram, column, factor, solved):
        return 0.0
    value = 1.0
    for a in range(rows):
        value *= factor[a, a]
    return value


@njit(cache=True, nogil=True, inline='always')
def _cross_dot(weight, a, b, ak, bk):
    """Return weight . (a[:, ak] x b[:, bk]) over the first three rows of a and b."""
    return (weight[0] * (a[1, ak] * b[2, bk] - a[2, ak] * b[1, bk])
            + weight[1] * (a[2, ak] * b[0, bk] - a[0, ak] * b[2, bk])
            + weight[2] * (a[0, ak] * b[1, bk] - a[1, ak] * b[0, bk]))


@njit(cache=True, nogil=True, **kernel_cache.UNCOUNTED)
def _manipulability_gradient(axes, prismatic, frames, tip, kind, pulling):
    """
    Write the gradient of log(manipulability) into ``pulling[5]`` (zeros at a singularity).

    d log m / dq_k = trace((J J^T)^-1 (dJ/dq_k) J^T) = sum over a, c of B[a, c] H[a, c, k]
    with B = (J J^T)^-1 J and H the kinematic Hessian, whose columns follow from J alone
    (Haviland and Corke 2020): for k <= c, dJ_c/dq_k = (w_k x v_c, w_k x w_c); for k > c,
    (w_c x v_k, 0), where v and w are a column's linear and angular rows (w = 0 for a
    slide). O(n^2) cross products, no finite differences.
    """
    geometric, gram, factor, column, inverse_rows, gradient, weight = pulling
    for k in range(len(gradient)):
        gradient[k] = 0.0
    if manipulability(axes, prismatic, frames, tip, kind, pulling) == 0.0:
        return
    rows, dof = len(column), len(axes)
    for c in range(dof):
        for a in range(rows):
            column[a] = geometric[a, c]
        cholesky_solve(gram, column, factor, inverse_rows[c])
    # Row views: linear rows 0-2 and angular rows 3-5 of J; B's rows likewise.
    linear, angular = geometric[:3], geometric[3:]
    for k in range(dof):
        total = 0.0
        for c in range(dof):
            weight[0], weight[1], weight[2] = 0.0, 0.0, 0.0
            for a in range(min(rows, 3)):
                weight[a] = inverse_rows[c, a]
            if k <= c:
                total += _cross_dot(weight, angular, linear, k, c)
                if rows == 6:
                    for a in range(3):
                        weight[a] = inverse_rows[c, 3 + a]
                    total += _cross_dot(weight, angular, angular, k, c)
            else:
                total += _cross_dot(weight, angular, linear, c, k)
        gradient[k] = total


@njit(cache=True, nogil=True, **kernel_cache.UNCOUNTED)
def preference(prefer, q, seed, lower, upper, axes, prismatic, frames, tip, kind, pulling):
    """
    Return (value, score) of an answer q under a preference; a higher score is preferred.

    The value is what a status reports: ``joint_change``, the largest change of any joint
    from the seed (``first`` and ``nearest``, whose ties the sum of the changes breaks);
    ``limit_margin``, the smallest distance of a joint from its nearer limit relative to
    its range (``centered``: 0.5 in the middle of every range, 0 on a limit); or
    ``manipulability`` (its value at ``frames``, the frames of q).
    """
    if prefer == CENTERED:
        margin = 0.5
        for j in range(len(q)):
            span = upper[j] - lower[j]
            if math.isfinite(span) and span > 0.0:
                margin = min(margin, min(q[j] - lower[j], upper[j] - q[j]) / span)
        return margin, margin
    if prefer == MANIPULABILITY:
        value = manipulability(axes, prismatic, frames, tip, kind, pulling)
        return value, value
    largest, total = 0.0, 0.0
    for j in range(len(q)):
        change = abs(q[j] - seed[j])
        largest, total = max(largest, change), total + change
    return largest, -(largest + total * 1e-6 / len(q))


@njit(cache=True, nogil=True, **kernel_cache.UNCOUNTED)
def _largest_scaled(q, anchor, scale):
    """Return max_j scale_j |q_j - anchor_j|: ``nearest``'s and ``centered``'s objective."""
    largest = 0.0
    for j in range(len(q)):
        largest = max(largest, scale[j] * abs(q[j] - anchor[j]))
    return largest


@njit(cache=True, nogil=True, **kernel_cache.UNCOUNTED)
def _null_projection(jacobian_rows, direction, pulling, out):
    """
    Write (I - J^T (J J^T)^-1 J) direction: its part in J's null space.

    Exact, whatever the solve's method (``transpose`` has no pseudo-inverse to project
    with). :return: False at a singularity (J J^T not positive definite)
    """
    gram, factor, column, solved = pulling[1], pulling[2], pulling[3], pulling[4][0]
    rows, dof = jacobian_rows.shape
    gram_matrix(jacobian_rows, rows, gram)
    for a in range(rows):
        total = 0.0
        for c in range(dof):
            total += jacobian_rows[a, c] * direction[c]
        column[a] = total
    if not cholesky_solve(gram, column, factor, solved):
        return False
    for c in range(dof):
        total = direction[c]
        for a in range(rows):
            total -= jacobian_rows[a, c] * solved[a]
        out[c] = total
    return True


@njit(cache=True, nogil=True, **kernel_cache.UNCOUNTED)
def _line_minimum(q, anchor, scale, direction, longest):
    """
    Return the t in [0, longest] that minimizes max_j scale_j |q_j + t d_j - anchor_j|.

    The function is convex in t (a maximum of absolute values of lines), so a golden-
    section search finds its minimum; 30 sections narrow it to 1e-6 of ``longest``.
    """
    low, high = 0.0, longest
    for _ in range(30):
        left = high - _GOLDEN * (high - low)
        right = low + _GOLDEN * (high - low)
        value_left, value_right = 0.0, 0.0
        for j in range(len(q)):
            value_left = max(value_left, scale[j] * abs(q[j] + left * direction[j] - anchor[j]))
            value_right = max(value_right,
                              scale[j] * abs(q[j] + right * direction[j] - anchor[j]))
        if value_left <= value_right:
            high = right
        else:
            low = left
    return 0.5 * (low + high)


@njit(cache=True, nogil=True, **kernel_cache.UNCOUNTED)
def polish(chain, bounds, goal_position, goal_rotation, kind, real, method, deadline,
           prefer, anchor, scale, q, work, q_errors):
    """
    Move a converged answer q along its self-motion towards the preference, in place.

    A redundant chain meets a goal with a whole family of configurations. Each round
    takes a step z in J's null space -- the Newton step dq = z + J^-1 (r - J z) with the
    residual r already met -- towards the preference: down the largest scaled change
    from ``anchor`` (``nearest``: from the seed; ``centered``: from the middle of each
    range, relative to it), or up log(manipulability); then Newton iterations bring the
    tool back onto the goal, which the step's curvature left. A round that does not
    improve the preference's measure, or does not return to the goal, is undone and
    ends the polish. Starting from an answer rather than from the seed keeps the pull
    from fighting the attempt's convergence (it cost the Panda 12 % of first attempts).

    :param anchor, scale: (n,) of ``_largest_scaled`` (unused for ``manipulability``)
    :param q: (n,) converged answer; ``work``'s frames are those of q on entry and on
        return (J is computed here: a converged ``attempt`` leaves none)
    :param q_errors: (3,) cost, position and orientation errors of q, on entry and on
        return
    """
    frames, tip, local, jacobian_rows, pulling = work[0], work[1], work[2], work[4], work[8]
    axes, prismatic = chain[1], chain[2]
    dof = len(q)
    saved, direction, projected, best, errors = work[9]
    upward = prefer == MANIPULABILITY
    if upward:
        current = -manipulability(axes, prismatic, frames, tip, kind, pulling)
    else:
        current = _largest_scaled(q, anchor, scale)
    for _ in range(_POLISH_ROUNDS):
        if upward:
            _manipulability_gradient(axes, prismatic, frames, tip, kind, pulling)
            for j in range(dof):
                direction[j] = pulling[5][j]
        elif current <= 0.0:
            return
        else:
            for j in range(dof):
                change = scale[j] * (q[j] - anchor[j])
                direction[j] = -scale[j] * math.copysign(
                    (abs(change) / current) ** (_POLISH_EXPONENT - 1), change)
        jacobian(axes, prismatic, frames, tip, kind, real[2], jacobian_rows)
        if not _null_projection(jacobian_rows, direction, pulling, projected):
            return
        largest = 0.0
        for j in range(dof):
            largest = max(largest, abs(projected[j]))
        if largest < 1e-12:
            return
        if upward:
            step = _MANIPULABILITY_STEP / largest
        else:
            step = _line_minimum(q, anchor, scale, projected, real[5] / largest)
        for j in range(dof):
            saved[j] = q[j]
        improved = False
        # The step was chosen on the tangent; where the self-motion curves away from it,
        # a shorter one may still gain.
        for _ in range(_POLISH_HALVINGS + 1):
            for j in range(dof):
                q[j] = saved[j] + step * projected[j]
            errors[0] = np.inf
            status, _ = attempt(chain, bounds, goal_position, goal_rotation, kind, real,
                                method, np.int64(_POLISH_ITERATIONS), deadline, q, dof < 0, q,
                                work, best, errors, q, NO_KNOWN, math.inf)
            if status == CONVERGED:
                if upward:
                    value = -manipulability(axes, prismatic, frames, tip, kind, pulling)
                else:
                    value = _largest_scaled(q, anchor, scale)
                if value < current - 1e-9 * max(1.0, abs(current)):
                    current, improved = value, True
                    for k in range(3):
                        q_errors[k] = errors[k]
                    break
            step *= 0.5
        if not improved:
            for j in range(dof):
                q[j] = saved[j]
            evaluate(chain, q, goal_position, goal_rotation, kind, real[2], frames, tip,
                     local, jacobian_rows, work[5])
            return


@njit(cache=True, nogil=True, **kernel_cache.UNCOUNTED)
def enough_answers(prefer, answers, restart, first_answer_restart, chosen_value):
    """Tell whether a solve has compared enough answers to stop, given its preference."""
    if prefer == FIRST:
        return True
    if prefer == NEAREST:
        if first_answer_restart == 0 and chosen_value <= _NEAR_ENOUGH:
            return True
        return restart - first_answer_restart >= _NEAREST_CHECKS
    return answers >= _CANDIDATES


@njit(cache=True, nogil=True, **kernel_cache.UNCOUNTED)
def polish_target(prefer, seed, lower, upper, anchor, scale):
    """
    Write what ``polish`` moves an answer towards: ``anchor`` and ``scale`` (n,).

    The seed, or for ``centered`` the middle of each range, relative to the range (a
    joint without limits has no middle and counts for nothing).
    """
    for j in range(len(seed)):
        if prefer != CENTERED:
            anchor[j], scale[j] = seed[j], 1.0
            continue
        span = upper[j] - lower[j]
        finite = math.isfinite(span) and span > 0.0
        anchor[j] = 0.5 * (lower[j] + upper[j]) if finite else 0.0
        scale[j] = 1.0 / span if finite else 0.0


@njit(cache=True, nogil=True, **kernel_cache.UNCOUNTED)
def restart_start(prefer, random_seed, restart, seed, sample_low, sample_high, answers,
                  chosen_value, low, high, q):
    """
    Write restart ``restart``'s start into q: near the seed first for ``nearest``.

    Else the first restart starts from the middle of the sampled ranges, unless the seed
    was there: restarts are the same configurations for every goal (a hash of the
    restart's number), and a random one can be a poor start for most goals (near a
    limit or a singularity); from the middle, most goals that a random seed missed
    converge (a Panda's random seeds: restarts 1.34 a goal before). The later ones are
    random.
    """
    if prefer == NEAREST:
        radius = _NEIGHBOURHOOD * 2.0 ** (restart - 1)
        if answers:
            radius = min(radius, chosen_value)  # nearest's value: the joint change
        for j in range(len(seed)):
            low[j] = max(sample_low[j], seed[j] - radius)
            high[j] = min(sample_high[j], seed[j] + radius)
        restart_configuration(random_seed, restart, low, high, q)
        return
    away = False
    if restart == 1:
        for j in range(len(seed)):
            q[j] = 0.5 * (sample_low[j] + sample_high[j])
            away = away or abs(q[j] - seed[j]) > 1e-9
    if not away:
        restart_configuration(random_seed, restart, sample_low, sample_high, q)
