"""
The Newton IK solver of the lecture, with a choice of Jacobian inverse, limits and restarts.

One engine serves single goals and batches: every iterate of every goal in a batch is
advanced by the same vectorized arithmetic, goals leave the batch as they finish, and a
single solve is a batch of one. So a batch gives exactly the answers of one-at-a-time
solves, and the time per goal falls with batch size.

Each goal runs attempts. An attempt iterates ``theta <- limits(theta + J^-1 (g - e))``
until the goal is met, ``max_iterations`` run out, or the error stops falling (stalls);
a failed attempt restarts from the next of a fixed, seeded list of random in-limit
configurations (the KDL-RR idea behind TRAC-IK), until the restart or time budget is
spent. The answer is the best configuration seen over all attempts.
"""

from dataclasses import dataclass
import time

from ik_node.core.errors import GoalError
from ik_node.core.kinematics import tool_and_jacobian_columns
from ik_node.core.limits import MAX_GOAL_MAGNITUDE, shorten
from ik_node.core.rotations import quaternion_to_matrix, rotation_error_and_angle
from ik_node.core.settings import SolverSettings
import numpy as np

try:
    # The gufunc behind numpy.linalg.solve, without its Python wrapper: the wrapper costs
    # three times the solve itself for the 6x6 systems here, on every iteration. Present
    # in numpy 1.x and 2.x; the public function is the fallback.
    from numpy.linalg._umath_linalg import solve as _solve
except ImportError:  # pragma: no cover
    _solve = np.linalg.solve

__all__ = ['BatchResult', 'IKResult', 'normalize_quaternions', 'REASONS', 'Solver']

#: Why a solve ended, with words for people.
REASONS = {
    'converged': 'converged',
    'iteration_limit': 'no solution: iteration limit reached on the last attempt',
    'stalled': 'no solution: every attempt stalled (goal unreachable or blocked by limits)',
    'time_budget': 'no solution within the time budget',
}

# An attempt has stalled once its cost has not fallen by this fraction for this many
# iterations: the Newton step then circles a local minimum or presses against a limit
# (99 % of the Panda's failed first attempts end with joints pinned at limits). Giving
# up after 5 iterations without 1 % progress, rather than 8 without 0.1 %, cut the
# Panda's mean solve time from random seeds by a fifth with no solve lost. The
# transpose method is gradient descent, whose steady but slow progress needs a longer
# and more lenient look before it counts as stalled.
_STALL_ITERATIONS = 5
_PROGRESS_FRACTION = 1e-2
_STALL_ITERATIONS_TRANSPOSE = 64
_PROGRESS_FRACTION_TRANSPOSE = 1e-3
# Restarts start in groups of this many, doubling with every group: in a single solve
# numpy's per-call cost dominates, so an iteration of eight rows costs about 1.6 times
# one row's, and a hopeless goal is given up after few rounds.
_RESTART_GROUP = 8
# lm's damping is _ERROR_DAMPING * E + damping^2 (Sugihara 2011 uses E + w): a tenth of
# E damps less far from the goal, which saved about a fifth of the iterations on the
# Panda and UR5 in the benchmark's goals without losing any solve.
_ERROR_DAMPING = 0.1


@dataclass(frozen=True, eq=False)
class IKResult:
    """
    The outcome of one IK solve: a value, never an exception.

    :param positions: (dof,) joint positions in [rad] or [m], the best found
    :param converged: True when both tolerances are met
    :param reason: a key of ``REASONS``
    :param iterations: Newton iterations over all attempts
    :param restarts: restarts used
    :param position_error: distance from the goal position in [m]
    :param orientation_error: angle from the goal orientation in [rad]; 0 for position goals
    """

    positions: np.ndarray
    converged: bool
    reason: str
    iterations: int
    restarts: int
    position_error: float
    orientation_error: float

    @property
    def message(self):
        """Return the reason in words."""
        return REASONS[self.reason]


@dataclass(frozen=True, eq=False)
class BatchResult:
    """
    The outcomes of a batch solve, one row per goal, in goal order.

    :param positions: (count, dof) joint positions
    :param converged: (count,) booleans
    :param reasons: (count,) keys of ``REASONS``
    :param iterations: (count,) Newton iterations
    :param restarts: (count,) restarts used
    :param position_error: (count,) position errors in [m]
    :param orientation_error: (count,) orientation errors in [rad]
    """

    positions: np.ndarray
    converged: np.ndarray
    reasons: np.ndarray
    iterations: np.ndarray
    restarts: np.ndarray
    position_error: np.ndarray
    orientation_error: np.ndarray

    def __len__(self):
        """Return the number of goals."""
        return len(self.converged)

    def __getitem__(self, index):
        """Return goal ``index`` as an ``IKResult``."""
        return IKResult(self.positions[index].copy(), bool(self.converged[index]),
                        str(self.reasons[index]), int(self.iterations[index]),
                        int(self.restarts[index]), float(self.position_error[index]),
                        float(self.orientation_error[index]))


class Solver:
    """Solve IK goals for one chain with one set of settings."""

    def __init__(self, chain, settings=None):
        """
        Bind a chain and settings, and draw the seeded restart configurations.

        :param chain: ``Chain``
        :param settings: ``SolverSettings``; default ``SolverSettings()``
        """
        self.chain = chain
        self.settings = SolverSettings() if settings is None else settings
        rng = np.random.default_rng(self.settings.random_seed)
        self.restart_configurations = chain.random_configurations(rng, self.settings.max_restarts)
        # A revolute joint whose range spans a full turn can reach every angle within its
        # limits: past a limit it is turned back by 2 pi (the same pose) instead of
        # clipped, which would pin it there. This lifts first-attempt success on the UR5
        # (+-2 pi) from about half to the unconstrained rate.
        span = chain.upper - chain.lower
        self._wrapped = chain.revolute & np.isfinite(span) & (span >= 2 * np.pi) & \
            self.settings.respect_limits
        self._any_wrapped = bool(self._wrapped.any())
        if self.settings.respect_limits:
            self._lower = np.where(self._wrapped, -np.inf, chain.lower)
            self._upper = np.where(self._wrapped, np.inf, chain.upper)
        else:
            self._lower = np.full(chain.dof, -np.inf)
            self._upper = np.full(chain.dof, np.inf)
        self._step = getattr(self, f'_step_{self.settings.method}')
        if self.settings.method == 'transpose':
            self._stall = (_STALL_ITERATIONS_TRANSPOSE, _PROGRESS_FRACTION_TRANSPOSE)
        else:
            self._stall = (_STALL_ITERATIONS, _PROGRESS_FRACTION)

    def solve(self, position, orientation=None, seed=None):
        """
        Solve one goal.

        :param position: goal position in [m]: (2,) for planar chains, else (3,)
        :param orientation: optional goal quaternion (x, y, z, w); need not be normalized
        :param seed: (dof,) start configuration; default the middle of the joint ranges
        :return: ``IKResult``
        :raises GoalError: a goal or seed of the wrong size, NaN or inf, a zero quaternion
        """
        start = time.perf_counter()
        positions = np.asarray(position, dtype=float)[None]
        orientations = None if orientation is None else np.asarray(orientation, dtype=float)[None]
        seeds = None if seed is None else np.asarray(seed, dtype=float)[None]
        goal_positions, goal_rotations = self._check_goals(positions, orientations)
        initial = self._check_seeds(seeds, 1)
        deadline = start + self.settings.timeout
        first = self._first_attempt(goal_positions, goal_rotations, initial, deadline)
        if isinstance(first, IKResult):
            return first
        return self._run(goal_positions, goal_rotations, initial, deadline, first)[0]

    def _first_attempt(self, goal_p, goal_r, q, deadline):
        """
        Run a single goal's attempt from its seed, keeping the books in plain Python.

        This is the engine's arithmetic on the same (1, ...) arrays, so it takes exactly
        the steps ``_run`` takes for that row; only the bookkeeping, which dominates a
        single solve that converges in a few iterations (a warm-started stream), is
        cheaper. It returns the ``IKResult`` when the solve ends with this attempt, or
        the failed attempt's state for ``_run`` to carry on from with restarts.
        """
        settings = self.settings
        best_cost = attempt_best = np.inf
        best = None
        since_progress = iterations = 0
        while True:
            residual, jacobian_t, cost, position_error, orientation_error = self._evaluate(
                q, goal_p, goal_r)
            errors = (float(position_error[0]), float(orientation_error[0]))
            value = float(cost[0])
            if value < best_cost:
                best_cost, best = value, (q[0].copy(), errors)
            if errors[0] < settings.position_tolerance and (
                    goal_r is None or errors[1] < settings.orientation_tolerance):
                return IKResult(q[0].copy(), True, 'converged', iterations, 0, *errors)
            progress = value < attempt_best * (1.0 - self._stall[1])
            attempt_best = min(attempt_best, value)
            since_progress = 0 if progress else since_progress + 1
            exhausted = iterations >= settings.max_iterations
            timed_out = time.perf_counter() > deadline
            if exhausted or since_progress >= self._stall[0] or timed_out:
                if settings.max_restarts > 0 and not timed_out:
                    return _FailedAttempt(best_cost, best[0], best[1], iterations)
                reason = 'time_budget' if timed_out else (
                    'iteration_limit' if exhausted else 'stalled')
                return IKResult(best[0], False, reason, iterations, 0, *best[1])
            q = self._advance(q, jacobian_t, residual, cost)
            iterations += 1

    def solve_batch(self, positions, orientations=None, seeds=None):
        """
        Solve many goals in one vectorized run; answers equal one-at-a-time solves.

        :param positions: (count, 2) or (count, 3) goal positions in [m]
        :param orientations: optional (count, 4) goal quaternions (x, y, z, w)
        :param seeds: optional (count, dof) start configurations, or (dof,) for all goals
        :return: ``BatchResult``; the time budget is ``timeout`` per goal for the batch
        :raises GoalError: see ``solve``; the message names the offending goal's row
        """
        start = time.perf_counter()
        goal_positions, goal_rotations = self._check_goals(positions, orientations)
        count = len(goal_positions)
        initial = self._check_seeds(seeds, count)
        deadline = start + self.settings.timeout * max(count, 1)
        return self._run(goal_positions, goal_rotations, initial, deadline)

    def _check_goals(self, positions, orientations):
        size = self.chain.goal_size
        goal_positions = np.asarray(positions, dtype=float)
        if goal_positions.ndim != 2 or goal_positions.shape[1] != size:
            kind = 'planar' if self.chain.planar else 'spatial'
            shape = goal_positions.shape[1:] if goal_positions.ndim == 2 else goal_positions.shape
            raise GoalError(f'a {kind} chain takes {size}-D position goals, got shape {shape}')
        _require_finite(goal_positions, 'goal position', MAX_GOAL_MAGNITUDE)
        if orientations is None:
            return goal_positions, None
        if self.chain.planar:
            raise GoalError('a planar chain takes position goals only, got an orientation')
        quaternions = np.asarray(orientations, dtype=float)
        if quaternions.shape != (len(goal_positions), 4):
            raise GoalError(f'orientations must be one quaternion (x, y, z, w) per goal, shape '
                            f'({len(goal_positions)}, 4); got {quaternions.shape}')
        _require_finite(quaternions, 'goal orientation')
        return goal_positions, quaternion_to_matrix(normalize_quaternions(quaternions))

    def _check_seeds(self, seeds, count):
        dof = self.chain.dof
        if seeds is None:
            return np.tile(self.chain.middle_configuration(), (count, 1))
        initial = np.asarray(seeds, dtype=float)
        if initial.ndim == 1:
            initial = np.tile(initial, (count, 1))
        if initial.shape != (count, dof):
            raise GoalError(f'seeds must have {dof} joint positions per goal '
                            f'({", ".join(self.chain.joint_names)}), got shape {initial.shape}')
        _require_finite(initial, 'seed', MAX_GOAL_MAGNITUDE)
        # A seed a little outside the limits (a measured joint state) is clipped, not refused.
        return self._project(initial)

    def _project(self, q):
        """Return q within limits: clipped, or turned by 2 pi for full-turn joints."""
        q = np.minimum(np.maximum(q, self._lower), self._upper)
        if self._any_wrapped:
            lower, upper = self.chain.lower, self.chain.upper
            outside = self._wrapped & ((q < lower) | (q > upper))
            if np.count_nonzero(outside):
                q = np.where(outside, lower + np.mod(q - lower, 2 * np.pi), q)
        return q

    def _run(self, goal_positions, goal_rotations, initial, deadline, failed_seed=None):
        """
        Advance every goal's attempts in lockstep until each goal is solved or out of budget.

        ``failed_seed``, from ``_first_attempt`` for a single goal, starts the run where
        that attempt ended: with the goal's first restart group.

        Rows are attempts: a goal starts with one row (its seed); when all of a goal's rows
        have ended unsolved, its next group of restart configurations starts together
        (``_RESTART_GROUP``, then twice as many each time), so in single solves, where
        numpy's per-call cost dominates, a group of restarts costs little more than one.
        The first row to converge wins, ties going to the lower restart index; the order
        of rows in memory never changes an answer.
        """
        settings = self.settings
        count = len(initial)
        out = BatchResult(initial.copy(), np.zeros(count, bool),
                          np.full(count, 'iteration_limit', dtype=object), np.zeros(count, int),
                          np.zeros(count, int), np.zeros(count), np.zeros(count))
        goal_best = np.full(count, np.inf)
        goal_exhausted = np.zeros(count, bool)
        next_restart = np.zeros(count, int)
        groups = np.zeros(count, int)
        work = np.zeros(count, int)
        live = np.ones(count, int)
        rows = _Rows(np.arange(count), np.full(count, -1), initial.copy())
        if failed_seed is not None:
            # As if the seed's row had just ended unsolved: its books, then the first group.
            goal_best[0] = failed_seed.best_cost
            out.positions[0] = failed_seed.best_q
            out.position_error[0], out.orientation_error[0] = failed_seed.best_errors
            work[0] = failed_seed.iterations
            size = min(settings.max_restarts, _RESTART_GROUP)
            rows = _Rows(np.zeros(size, int), np.arange(size),
                         self.restart_configurations[:size].copy())
            next_restart[0], groups[0], live[0] = size, 1, size
        unfinished = count
        fresh = 0
        while rows.goal.size:
            residual, jacobian_t, cost, position_error, orientation_error = self._evaluate(
                rows.q, goal_positions[rows.goal],
                None if goal_rotations is None else goal_rotations[rows.goal])
            rows.remember_best(cost, position_error, orientation_error)
            converged = position_error < settings.position_tolerance
            if goal_rotations is not None:
                converged &= orientation_error < settings.orientation_tolerance
            exhausted = rows.attempt_iterations >= settings.max_iterations
            ended = converged | exhausted | rows.stalled(cost, *self._stall)
            timed_out = time.perf_counter() > deadline
            if timed_out:
                ended[:] = True
            if np.count_nonzero(ended):
                solved = np.zeros(count, bool)
                # With one row per unfinished goal (no restart group in flight), rows and
                # goals correspond one to one and the per-goal reductions are plain indexing.
                one_row_each = rows.goal.size == unfinished
                if np.count_nonzero(converged):
                    winners = np.flatnonzero(converged)
                    if not one_row_each:
                        winners = _first_per_goal(winners, rows.goal, rows.restart)
                    goals = rows.goal[winners]
                    solved[goals] = True
                    out.positions[goals] = rows.q[winners]
                    out.converged[goals] = True
                    out.reasons[goals] = 'converged'
                    out.position_error[goals] = position_error[winners]
                    out.orientation_error[goals] = orientation_error[winners]
                dead = np.flatnonzero(ended & ~solved[rows.goal])
                if dead.size:
                    best = dead if one_row_each else _first_per_goal(
                        dead, rows.goal, rows.restart, rows.best_cost)
                    goals = rows.goal[best]
                    better = rows.best_cost[best] < goal_best[goals]
                    goals, best = goals[better], best[better]
                    goal_best[goals] = rows.best_cost[best]
                    out.positions[goals] = rows.best_q[best]
                    out.position_error[goals] = rows.best_position_error[best]
                    out.orientation_error[goals] = rows.best_orientation_error[best]
                    np.subtract.at(live, rows.goal[dead], 1)
                    np.logical_or.at(goal_exhausted, rows.goal[dead], exhausted[dead])
                emptied = rows.goal[dead] if one_row_each else np.unique(rows.goal[dead])
                emptied = emptied[live[emptied] == 0]
                removed = ended | solved[rows.goal]
                np.add.at(work, rows.goal[removed], rows.attempt_iterations[removed])
                unfinished -= int(np.count_nonzero(solved))
                out.iterations[solved] = work[solved]
                out.restarts[solved] = next_restart[solved]
                rows = rows.select(~removed)
                fresh = 0
                if emptied.size:
                    spare = settings.max_restarts - next_restart[emptied]
                    restart = (spare > 0) & (not timed_out)
                    finished = emptied[~restart]
                    unfinished -= finished.size
                    out.iterations[finished] = work[finished]
                    out.restarts[finished] = next_restart[finished]
                    out.reasons[finished] = 'time_budget' if timed_out else np.where(
                        goal_exhausted[finished], 'iteration_limit', 'stalled')
                    if restart.any():
                        goals = emptied[restart]
                        sizes = np.minimum(spare[restart], _RESTART_GROUP << groups[goals])
                        groups[goals] += 1
                        new_goal = np.repeat(goals, sizes)
                        group_starts = np.repeat(np.cumsum(sizes) - sizes, sizes)
                        offsets = np.arange(new_goal.size) - group_starts
                        new_restart = next_restart[new_goal] + offsets
                        next_restart[goals] += sizes
                        live[goals] = sizes
                        goal_exhausted[goals] = False
                        fresh = new_goal.size
                        rows = rows.extend(new_goal, new_restart,
                                           self.restart_configurations[new_restart])
                if not rows.goal.size:
                    break
                stepping = slice(0, rows.goal.size - fresh)
                kept = ~removed
                jacobian_t, residual, cost = jacobian_t[kept], residual[kept], cost[kept]
            else:
                stepping = slice(None)
            rows.q[stepping] = self._advance(rows.q[stepping], jacobian_t, residual, cost)
            rows.attempt_iterations[stepping] += 1
        return out

    def _advance(self, q, jacobian_t, residual, cost):
        """Return q after one Newton step: inverted, limit-aware, bounded, within limits."""
        delta = self._step(jacobian_t, residual, cost)
        if self.settings.respect_limits:
            delta = self._respect_active_limits(q, jacobian_t, residual, cost, delta)
        largest = np.maximum.reduce(np.abs(delta), axis=1)
        scale = np.minimum(1.0, self.settings.max_joint_step / np.maximum(largest, 1e-300))
        return self._project(q + delta * scale[:, None])

    def _respect_active_limits(self, q, jacobian_t, residual, cost, delta):
        """
        Re-solve the step without the joints that sit on a limit and are pushed past it.

        Clipping alone would leave such a step pointing where the arm cannot go; taking
        the blocked joints out of the Jacobian gives the best step of the free joints
        (an active-set step), which lifts first-attempt success on arms with tight limits.
        """
        at_lower, at_upper = q <= self._lower, q >= self._upper
        if not np.count_nonzero(at_lower | at_upper):
            return delta
        blocked = (at_lower & (delta < 0.0)) | (at_upper & (delta > 0.0))
        if not np.count_nonzero(blocked):
            return delta
        return self._step(np.where(blocked[:, :, None], 0.0, jacobian_t), residual, cost)

    def _evaluate(self, q, goal_p, goal_r):
        """
        Return the residual g - e, J^T in the same rows, the cost |g - e|^2 / 2, and both errors.

        Planar chains use rows x, y; position goals rows x, y, z; pose goals add the
        rotation vector, weighted by ``orientation_weight`` like J's angular rows.
        """
        weight = self.settings.orientation_weight
        tool, columns = tool_and_jacobian_columns(self.chain, q,
                                                  1.0 if goal_r is None else weight)
        size = self.chain.goal_size
        position_residual = goal_p - tool[:, :size, 3]
        squared = _dot_rows(position_residual, position_residual)
        position_error = np.sqrt(squared)
        if goal_r is None:
            return (position_residual, columns[..., :size], 0.5 * squared, position_error,
                    np.zeros(len(goal_p)))
        rotation_residual, orientation_error = rotation_error_and_angle(tool[:, :3, :3], goal_r)
        residual = np.concatenate([position_residual, weight * rotation_residual], axis=1)
        cost = 0.5 * (squared + (weight * orientation_error) ** 2)
        return residual, columns, cost, position_error, orientation_error

    def _damped_step(self, jacobian_t, residual, damping_squared):
        """Return J^T (J J^T + lambda^2 I)^-1 e, solved in the small task space."""
        gram = np.swapaxes(jacobian_t, 1, 2) @ jacobian_t
        size = gram.shape[1]
        gram.reshape(len(gram), size * size)[:, ::size + 1] += damping_squared[:, None]
        return (jacobian_t @ _solve(gram, residual[..., None]))[..., 0]

    def _step_lm(self, jacobian_t, residual, cost):
        # Sugihara (2011): damping that shrinks with the error keeps Newton's quadratic
        # convergence near a solution and stays bounded at singularities.
        damping_squared = _ERROR_DAMPING * cost + self.settings.damping ** 2
        return self._damped_step(jacobian_t, residual, damping_squared)

    def _step_dls(self, jacobian_t, residual, cost):
        damping_squared = np.full(len(residual), self.settings.damping ** 2)
        return self._damped_step(jacobian_t, residual, damping_squared)

    def _step_pinv(self, jacobian_t, residual, cost):
        return (np.linalg.pinv(np.swapaxes(jacobian_t, 1, 2)) @ residual[..., None])[..., 0]

    def _step_svd(self, jacobian_t, residual, cost):
        left, singular, right_t = np.linalg.svd(np.swapaxes(jacobian_t, 1, 2),
                                                full_matrices=False)
        cutoff = self.settings.singular_value_cutoff * singular[:, :1]
        inverse = np.where(singular > cutoff, 1.0 / np.where(singular > 0.0, singular, 1.0), 0.0)
        projected = (residual[:, None, :] @ left)[:, 0, :] * inverse
        return (projected[:, None, :] @ right_t)[:, 0, :]

    def _step_transpose(self, jacobian_t, residual, cost):
        # Buss (2004): alpha = <e, J J^T e> / |J J^T e|^2 is the best step along J^T e.
        gradient = (jacobian_t @ residual[..., None])[..., 0]
        image = (gradient[:, None, :] @ jacobian_t)[:, 0, :]
        denominator = _dot_rows(image, image)
        alpha = _dot_rows(residual, image) / np.where(denominator > 0.0, denominator, np.inf)
        return gradient * alpha[:, None]


@dataclass(frozen=True)
class _FailedAttempt:
    """What ``_run`` needs of a single goal's failed first attempt to carry on."""

    best_cost: float
    best_q: np.ndarray
    best_errors: tuple
    iterations: int


class _Rows:
    """The attempts in flight: which goal and restart each is, its iterate and its best."""

    def __init__(self, goal, restart, q):
        self.goal = goal
        self.restart = restart
        self.q = q
        size = len(goal)
        self.attempt_iterations = np.zeros(size, int)
        self.since_progress = np.zeros(size, int)
        self.attempt_best = np.full(size, np.inf)
        self.best_cost = np.full(size, np.inf)
        self.best_q = q.copy()
        self.best_position_error = np.zeros(size)
        self.best_orientation_error = np.zeros(size)

    _FIELDS = ('goal', 'restart', 'q', 'attempt_iterations', 'since_progress', 'attempt_best',
               'best_cost', 'best_q', 'best_position_error', 'best_orientation_error')

    def remember_best(self, cost, position_error, orientation_error):
        """Keep each row's lowest-cost iterate: the answer if the goal is never met."""
        better = cost < self.best_cost
        np.copyto(self.best_cost, cost, where=better)
        np.copyto(self.best_q, self.q, where=better[:, None])
        np.copyto(self.best_position_error, position_error, where=better)
        np.copyto(self.best_orientation_error, orientation_error, where=better)

    def stalled(self, cost, window, fraction):
        """Tell which rows have not cut their cost by ``fraction`` in ``window`` iterations."""
        progress = cost < self.attempt_best * (1.0 - fraction)
        np.minimum(self.attempt_best, cost, out=self.attempt_best)
        self.since_progress += 1
        self.since_progress[progress] = 0
        return self.since_progress >= window

    def select(self, keep):
        """Return the rows where ``keep`` is True."""
        chosen = _Rows.__new__(_Rows)
        for name in self._FIELDS:
            setattr(chosen, name, getattr(self, name)[keep])
        return chosen

    def extend(self, goal, restart, q):
        """Return these rows followed by new attempts starting at ``q``."""
        new = _Rows(goal, restart, q)
        joined = _Rows.__new__(_Rows)
        for name in self._FIELDS:
            setattr(joined, name, np.concatenate([getattr(self, name), getattr(new, name)]))
        return joined


def _first_per_goal(candidates, goal, restart, cost=None):
    """
    Return, for each goal among ``candidates``, its row with the lowest (cost,) restart.

    Sorting on goal, then cost, then restart index makes the choice independent of the
    order rows happen to be stored in, so batch answers equal single answers.
    """
    keys = (restart[candidates],) if cost is None else (restart[candidates], cost[candidates])
    ordered = candidates[np.lexsort(keys + (goal[candidates],))]
    first = np.unique(goal[ordered], return_index=True)[1]
    return ordered[first]


def _dot_rows(a, b):
    """Return the row-wise dot products of two (count, size) arrays."""
    return (a[:, None, :] @ b[:, :, None])[:, 0, 0]


def normalize_quaternions(quaternions):
    """
    Return unit quaternions, whatever the size of the finite input.

    Dividing by the largest component first keeps the norm from overflowing (a component
    of 1e200) or underflowing (1e-200), so such a quaternion means its direction.

    :param quaternions: (count, 4) finite quaternions (x, y, z, w)
    :return: (count, 4) unit quaternions
    :raises GoalError: a quaternion whose components are all 0
    """
    largest = np.max(np.abs(quaternions), axis=1)
    if np.any(largest == 0.0):
        row = int(np.argmin(largest))
        raise GoalError(f'goal {row} has a zero quaternion; the identity is (x, y, z, w) = '
                        f'(0, 0, 0, 1)')
    scaled = quaternions / largest[:, None]
    return scaled / np.sqrt(_dot_rows(scaled, scaled))[:, None]


def _require_finite(array, what, magnitude=np.inf):
    finite = np.all(np.isfinite(array), axis=1)
    if not finite.all():
        row = int(np.argmin(finite))
        raise GoalError(f'{what} {row} is not finite: {shorten(array[row].tolist())}')
    small = np.all(np.abs(array) <= magnitude, axis=1)
    if not small.all():
        row = int(np.argmin(small))
        raise GoalError(f'{what} {row} is out of range: {shorten(array[row].tolist())}; '
                        f'coordinates are limited to +-{magnitude:g}')
