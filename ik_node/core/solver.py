"""
The Newton IK solver of the lecture, with a choice of Jacobian inverse, limits and restarts.

This is the Python face of the compiled kernels (the ``kernel`` package): it validates
goals and seeds, turns settings into the kernel's arrays, and turns the kernel's status
codes into ``IKResult``, ``BatchResult`` and ``Solutions`` values (``results.py``). One
engine serves single goals and batches: every goal, alone or in a batch of any size on
any number of threads, is solved by the same ``kernel.solve_goal``, so a batch gives bit
for bit the answers of one-at-a-time solves.

Each goal runs attempts. An attempt iterates ``theta <- limits(theta + J^-1 (g - e))``
until the goal is met, ``max_iterations`` run out, or the error stops falling (stalls);
a failed attempt restarts, first from the middle of the joint ranges, then from the
next of a seeded sequence of random in-limit configurations (the KDL-RR idea behind
TRAC-IK), until the restart or time budget is spent. The answer is the best
configuration seen over all attempts.
"""

from concurrent.futures import ThreadPoolExecutor
import itertools
import math
import threading
import time

from ik_node.core import kernel
from ik_node.core.errors import GoalError
from ik_node.core.limits import MAX_GOAL_MAGNITUDE, shorten
from ik_node.core.results import BatchResult, IKResult, REASONS, Solutions
from ik_node.core.settings import METHODS, PREFERENCES, SolverSettings
import numba
import numpy as np

__all__ = ['BatchResult', 'IKResult', 'NO_COLLISION', 'NO_WORLD', 'REASONS', 'Solutions',
           'Solver']

# solve_all's share of its budget for the search when an exact check decides the answers
# whose spheres touch afterwards (0.1-0.6 ms each). A family whose every answer the spheres
# touch (the Panda's hand beside its own links) is found only by those checks: with 0.9,
# 0 to 2 checks fitted and 2 of 50 Panda goals missed such a family; with 0.8, none.
_SEARCH_SHARE = 0.8
# ... and the share by which those checks end: the rest is for ordering the answers and
# for a machine that holds the process up (on a shared machine, where a kernel call held
# up ran 1.5 ms past its search share, 1 to 2 Panda goals in 50 ended 0.2 ms past a 20 ms
# budget when the checks could use all of it).
_CHECKS_SHARE = 0.95
_STATUS_REASONS = ('converged', 'iteration_limit', 'stalled', 'time_budget', '', '', '', '',
                   'not_started', '', 'collision', 'collision')
assert [kernel.CONVERGED, kernel.ITERATION_LIMIT, kernel.STALLED, kernel.TIME_BUDGET] == \
    list(range(4)) and kernel.NOT_STARTED == 8 and kernel.COLLISION == 10
# Whether this process has loaded kernel.solve_goal (``Solver._load_single_goal_kernel``).
_SINGLE_GOAL_LOADED = False
# Whether solve_all's kernel has run in this process: its first call may compile or load
# it, which is no part of that goal's budget.
_SOLVE_ALL_LOADED = False
_SINGLE_GOAL_LOCK = threading.Lock()
#: The arrays of a collision model with no sphere and of an empty world: nothing checked.
NO_COLLISION = (np.zeros((0, 4)), np.zeros((0, 4)), np.zeros(9, dtype=np.int64))
#: A cloud point this share of the cloud's resolution from a link's surface touches it:
#: a surface sampled every centimetre hides a link that grazes it between two samples
#: (seen: a Panda forearm 0.5 mm into a shelf board between samples 3 mm apart). At a
#: tenth, 400 Panda configurations near its shelf are judged as the boxes judge them.
CLOUD_MARGIN = 0.1
NO_WORLD = (np.zeros((0, 5, 4)), *kernel.empty_cloud())

# A batch runs in slices of at least _SLICE_GOALS goals on numba.get_num_threads()
# threads, up to 4 slices a thread so that a slow slice does not hold up the others; a
# batch smaller than two slices (PARALLEL_BATCH) is not worth a thread. Any split gives
# the same answers.
_SLICE_GOALS = 8
PARALLEL_BATCH = 2 * _SLICE_GOALS
_SLICES_PER_THREAD = 4
# ... and only when the batch's first slice says that the rest is at least
# _PARALLEL_SECONDS of work: handing a node's batch of 30 planar goals (0.1 ms) to a second
# thread took a fifth of the busy node's time, and the core its client needed.
_PARALLEL_SECONDS = 2e-4
_NO_ORIENTATION = np.zeros(4)
_POSE = kernel.GOAL_KINDS['pose']
_DIAGNOSIS_RESTARTS = 20
_POOL = None
_POOL_LOCK = threading.Lock()


def _compiled(dispatcher, arguments):
    """
    Return the dispatcher's compiled function for these arguments' types.

    Called directly it skips numba's type dispatch, a microsecond of a single solve's few
    (26 arrays' types looked up on every call; they never change for a solver, and the
    call's own arrays are contiguous float64 vectors by construction). Where numba's
    objects are not as this numba's are, the dispatcher itself.
    """
    try:
        return dispatcher.overloads[tuple(numba.typeof(a) for a in arguments)].entry_point
    except (AttributeError, KeyError, TypeError, ValueError):
        return dispatcher


def _run_in_slices(solve_slice, count):
    """
    Call ``solve_slice(start, stop)`` over [0, count) in slices on several threads.

    The kernel releases the GIL, so Python threads run it in parallel. A thread pool of
    our own rather than numba's ``parallel=True``: its parfor compile took 5-10 s of the
    kernels' first compile, for the same speed. The first slice runs on this thread
    alone and says whether the rest is worth the other threads (``_PARALLEL_SECONDS``).
    """
    global _POOL
    threads = numba.get_num_threads()
    if threads < 2 or count < PARALLEL_BATCH:
        solve_slice(0, count)
        return
    # The first slice on this thread alone measures what the rest will cost.
    began = time.perf_counter()
    solve_slice(0, _SLICE_GOALS)
    rest = count - _SLICE_GOALS
    slices = min(threads * _SLICES_PER_THREAD, rest // _SLICE_GOALS)
    if slices < 2 or (time.perf_counter() - began) * rest < _PARALLEL_SECONDS * _SLICE_GOALS:
        solve_slice(_SLICE_GOALS, count)
        return
    with _POOL_LOCK:
        if _POOL is None:
            _POOL = ThreadPoolExecutor(numba.config.NUMBA_NUM_THREADS,
                                       thread_name_prefix='ik_node_batch')
        pool = _POOL
    edges = np.linspace(_SLICE_GOALS, count, slices + 1).astype(int)
    taken = itertools.count()  # next() on it is atomic under the GIL

    def take_slices():
        index = next(taken)
        while index < slices:
            solve_slice(edges[index], edges[index + 1])
            index = next(taken)
    # The caller is one of the get_num_threads() threads; the pool's others stay idle.
    waiting = [pool.submit(take_slices) for _ in range(threads - 1)]
    take_slices()
    for future in waiting:
        future.result()


class Solver:
    """Solve IK goals for one chain with one set of settings, and a collision model."""

    def __init__(self, chain, settings=None, collision=None, world=None):
        """
        Bind a chain, settings and what answers must not collide with.

        :param chain: ``Chain``
        :param settings: ``SolverSettings``; default ``SolverSettings()``
        :param collision: ``collision.CollisionModel`` of the robot, or None: answers are
            then not checked
        :param world: ``collision.World`` of obstacles, or None for none (checked only
            with a collision model)
        """
        self.chain = chain
        self.collision = collision
        self.world = world
        self._model = (NO_COLLISION if collision is None else collision.kernel_arrays,
                       NO_WORLD if world is None or collision is None else world.kernel_arrays)
        self.settings = SolverSettings() if settings is None else settings
        settings = self.settings
        # A revolute joint whose range spans a full turn can reach every angle within its
        # limits: past a limit it is turned back by 2 pi instead of clipped, which would
        # pin it there. This lifts first-attempt success on the UR5 (+-2 pi) from about
        # half to the unconstrained rate.
        span = chain.upper - chain.lower
        wrapped = chain.revolute & np.isfinite(span) & (span >= 2 * np.pi) & \
            settings.respect_limits
        if settings.respect_limits:
            lower = np.where(wrapped, -np.inf, chain.lower)
            upper = np.where(wrapped, np.inf, chain.upper)
        else:
            lower, upper = np.full(chain.dof, -np.inf), np.full(chain.dof, np.inf)
        sample_low = np.where(chain.limited, chain.lower, -np.pi)
        sample_high = np.where(chain.limited, chain.upper, np.pi)
        self._limits = tuple(np.ascontiguousarray(a) for a in (
            lower, upper, wrapped, chain.lower, chain.upper, sample_low, sample_high))
        # A path clips and never wraps: a turn by 2 pi is the same pose but a jump to
        # the controller that runs the path.
        if settings.respect_limits:
            lower, upper = chain.lower, chain.upper
        no_wrap = np.zeros(chain.dof, dtype=bool)
        self._path_limits = tuple(np.ascontiguousarray(a) for a in (
            lower, upper, no_wrap, chain.lower, chain.upper, sample_low, sample_high))
        free = np.full(chain.dof, np.inf)
        self._free_limits = (-free, free, no_wrap, chain.lower, chain.upper, sample_low,
                             sample_high)
        self._real = np.array([float(getattr(settings, name))
                               for name in kernel.REAL_SETTINGS])
        self._integer = np.array([METHODS.index(settings.method), settings.max_iterations,
                                  settings.max_restarts, settings.random_seed,
                                  tuple(PREFERENCES).index(settings.prefer)], dtype=np.int64)
        # Telling a jump from an unreachable point is worth a few restarts, not the
        # whole budget of a goal, and any answer will do.
        self._diagnosis_integer = self._integer.copy()
        self._diagnosis_integer[2] = min(settings.max_restarts, _DIAGNOSIS_RESTARTS)
        self._diagnosis_integer[4] = kernel.FIRST
        self._middle = chain.middle_configuration()
        # Where the spheres touch, the real geometry decides (``_decide_contacts``): the
        # kernel stops at such an answer instead of going on to the next restart.
        self._exact = None if collision is None else collision.exact
        # solve_all's estimate of one exact check, in [s] (see there).
        self._longest_exact_check = 0.0
        self._goal_integer = np.concatenate([self._integer, [0, int(self._exact is not None)]])
        self._planar = chain.planar
        self._position_kind = kernel.GOAL_KINDS['planar' if chain.planar else 'position']
        # What every single solve needs, looked up once.
        self._chain_arrays, self._goal_shape = chain.kernel_arrays, (chain.goal_size,)
        self._prefer = settings.prefer
        self._solve_goal = None  # kernel.solve_goal's compiled function (``_compiled``)
        # A solve's own output arrays beside the answer and its working memory, one set a
        # thread (``_thread_scratch``): nothing of them outlives the call, and the kernel
        # that allocates nothing runs without reference counts (``kernel.solve_goal``).
        self._scratch = threading.local()

    def solve(self, position, orientation=None, seed=None):
        """
        Solve one goal.

        :param position: goal position in [m]: (2,) for planar chains, else (3,)
        :param orientation: optional goal quaternion (x, y, z, w); need not be normalized
        :param seed: (dof,) start configuration; default the middle of the joint ranges
        :return: ``IKResult``
        :raises GoalError: a goal or seed of the wrong size, NaN, inf or beyond
            ``MAX_GOAL_MAGNITUDE``, or a zero quaternion
        """
        # The kernel checks values; only shapes are checked here, and what a call needs
        # of the chain and settings was looked up once (``__init__``), so that a solve
        # whose seed already meets its goal costs a few microseconds of Python.
        # Contiguous arrays only: any other layout would make numba compile anew.
        target = np.ascontiguousarray(position, dtype=float)
        if target.shape != self._goal_shape:
            self._goal_arrays(target[None] if target.ndim == 1 else target, None)
        if orientation is None:
            quaternion, kind = _NO_ORIENTATION, self._position_kind
        else:
            quaternion = np.ascontiguousarray(orientation, dtype=float)
            if self._planar or quaternion.shape != (4,):
                self._goal_arrays(target[None], quaternion.reshape(1, -1))
            kind = _POSE
        if seed is None:
            start = self._middle
        else:
            start = np.ascontiguousarray(seed, dtype=float)
            if start.shape != self._middle.shape:
                self._seed_array(start.reshape(1, -1), 1)
        answer = np.empty(len(start))
        try:
            contact, nearer, scratch = self._scratch.arrays
        except AttributeError:
            contact, nearer, scratch = self._thread_scratch()
        collision, world = self._model
        arguments = (self._chain_arrays, self._limits, collision, world, target, quaternion,
                     kind, start, self._real, self._goal_integer, answer, contact, nearer,
                     scratch)
        if self._solve_goal is None:
            outcome = kernel.solve_goal(*arguments)
            self._solve_goal = _compiled(kernel.solve_goal, arguments)
        else:
            outcome = self._solve_goal(*arguments)
        status = outcome[0]
        if status != kernel.CONVERGED:
            if kernel.INVALID_POSITION <= status <= kernel.INVALID_SEED:
                raise self._invalid(0, status, target[None], quaternion[None], start[None])
            if status == kernel.CONTACT:
                outcome = self._decide_contacts(outcome, target, quaternion, kind, start,
                                                answer, contact, nearer)
        if self._exact is not None and outcome[0] == kernel.CONVERGED and \
                math.isfinite(nearer[0]):
            outcome = self._take_nearer(outcome, nearer, answer, start, kind)
        status, iterations, restarts, position_error, orientation_error, value = outcome
        return IKResult.of(answer, status == kernel.CONVERGED, _STATUS_REASONS[status],
                           iterations, restarts, position_error, orientation_error,
                           self.contact_names(contact) if status == kernel.COLLISION else (),
                           bool(contact[2]), self._prefer, value)

    def _thread_scratch(self):
        """Return this thread's (contact, nearer, ``kernel.goal_scratch``) of single solves."""
        try:
            return self._scratch.arrays
        except AttributeError:
            dof = self.chain.dof
            self._scratch.arrays = (np.empty(3, dtype=np.int64), np.empty(dof + 2),
                                    kernel.goal_scratch(self._model[0], dof))
            return self._scratch.arrays

    def _take_nearer(self, outcome, nearer, answer, seed, kind):
        """
        Take the kernel's nearer answer whose spheres touch, if the real geometry frees it.

        ``nearest`` weighs the answers whose spheres touch against the free ones: the
        kernel returns the nearest free answer, and in ``nearer`` a touching one nearer
        still (``kernel.solve_goal``). Called only for a converged outcome with a nearer
        answer (``nearer[0]`` finite): its callers pick those out, the batch all its rows
        at once. :return: the outcome, of whichever answer is taken
        """
        dof = self.chain.dof
        if not self.exactly_free(nearer[:dof]):
            return outcome
        answer[:] = nearer[:dof]
        return (outcome[0], outcome[1], outcome[2], float(nearer[dof]), float(nearer[dof + 1]),
                self._preference_value(answer, seed, kind))

    def _decide_contacts(self, outcome, target, quaternion, kind, seed, answer, contact, nearer):
        """
        Let the real geometry decide the answers whose spheres touch; return the outcome.

        The kernel stops at the first answer whose spheres touch (``kernel.CONTACT``).
        When the links and obstacles themselves are apart (``exactly_free``), that is the
        answer; else the solve goes on from the next restart, with what is left of the
        time budget, until an answer is free, or every one met collides.
        """
        status, iterations, restarts = outcome[0], outcome[1], outcome[2]
        self._load_single_goal_kernel(target, quaternion, kind, seed)
        # The budget counts the kernel's time, as when it alone decides, not the exact
        # checks' (a few per goal, bounded by the restarts), so that a busy machine's
        # slower Python does not change answers more than it changes the kernel's.
        left = self.settings.timeout
        integer, real = self._goal_integer.copy(), self._real.copy()
        while status == kernel.CONTACT:
            if self.exactly_free(answer):
                contact[:] = (0, 0, 1)
                return (kernel.CONVERGED, iterations, restarts, *outcome[3:5],
                        self._preference_value(answer, seed, kind))
            met = contact[:2].copy()  # an answer that collides, truly
            if restarts >= self.settings.max_restarts or left <= 0.0:
                contact[:] = (*met, 0)
                return (kernel.COLLISION, iterations, restarts, *outcome[3:6])
            integer[5], real[6] = restarts + 1, left
            began = time.monotonic()
            outcome = kernel.solve_goal(self.chain.kernel_arrays, self._limits, *self._model,
                                        target, quaternion, kind, seed, real, integer, answer,
                                        contact, nearer, self._thread_scratch()[2])
            left -= time.monotonic() - began
            status, restarts = outcome[0], outcome[2]
            iterations += outcome[1]
            if status not in (kernel.CONVERGED, kernel.CONTACT):
                # Every later answer collided, none was met, or the time ran out: the
                # answers met collide (as the kernel says when it alone decides).
                contact[:2] = met if status != kernel.COLLISION else contact[:2]
                status = kernel.COLLISION
        return (status, iterations, restarts, *outcome[3:6])

    def _load_single_goal_kernel(self, target, quaternion, kind, seed):
        """
        Load the single-goal kernel from the cache, once a process, outside any budget.

        A batch runs another kernel; the first continuation of a batch goal would else
        spend its time budget loading this one (and two threads would each wait on it).
        A goal the kernel refuses at once (NaN) loads it for these argument types.
        """
        global _SINGLE_GOAL_LOADED
        if _SINGLE_GOAL_LOADED:
            return
        with _SINGLE_GOAL_LOCK:
            if not _SINGLE_GOAL_LOADED:
                kernel.solve_goal(self.chain.kernel_arrays, self._limits, *self._model,
                                  np.full_like(target, np.nan), quaternion, kind, seed,
                                  self._real, self._goal_integer, np.empty(self.chain.dof),
                                  np.empty(3, dtype=np.int64), np.empty(self.chain.dof + 2),
                                  self._thread_scratch()[2])
                _SINGLE_GOAL_LOADED = True

    def _preference_value(self, answer, seed, kind):
        """Return the preference's value of one answer (``IKResult.preference_value``)."""
        values, scores = np.empty(1), np.empty(1)
        kernel.preference_values(self.chain.kernel_arrays, self._limits, int(self._integer[4]),
                                 kind, np.ascontiguousarray(seed, dtype=float),
                                 np.ascontiguousarray(answer, dtype=float)[None], values, scores)
        return float(values[0])

    def touching(self, positions):
        """
        Return where the spheres touch at a configuration: the exact check's candidates.

        :param positions: (dof,) configuration
        :return: ((dof, 4, 4) joint frames, (P,) True per checked pair whose spheres touch,
            (links, obstacles + 1) True per link whose spheres touch an obstacle, the cloud
            last)
        """
        model = self.collision
        packed, packed_world = self._model
        frames = np.empty((self.chain.dof, 4, 4))
        pairs = np.empty(len(model.pairs), dtype=np.bool_)
        obstacles = np.empty((len(model.link_frames), len(packed_world[0]) + 1), dtype=np.bool_)
        kernel.sphere_contacts(self.chain.kernel_arrays, packed, packed_world,
                               np.ascontiguousarray(positions, dtype=float), frames, pairs,
                               obstacles)
        return frames, pairs, obstacles

    def exactly_free(self, positions):
        """
        Tell whether a configuration is free by the real geometry (``exact.py``).

        Only where the spheres touch (``kernel.sphere_contacts``): the checked pairs
        whose spheres touch, and each link whose spheres touch an obstacle against that
        obstacle. Spheres hold their link, so where they are apart the link is too. With
        ``collision_padding``, each link is grown by it, as its spheres are: two links
        nearer than twice the padding touch, a link nearer an obstacle than it. A link
        whose spheres caught cloud points is asked by its own shapes (``_touches_cloud``).

        :param positions: (dof,) configuration
        :raises ValueError: the model has no exact geometry
        """
        model = self.collision
        if model is None or model.exact is None:
            raise ValueError('the collision model has no exact geometry')
        frames, pairs, obstacles = self.touching(positions)
        exact = model.exact
        placed = set()

        def place(link):
            # One link's pose at a time, and only the few links the spheres name: numpy's
            # cost a call, not its arithmetic, is what a check of a pair or two takes.
            if link not in placed:
                exact.place(link, model.link_pose(frames, link))
                placed.add(link)

        # The padding, as the spheres have it: each link grown by it (two links: twice).
        padding = model.padding
        with exact.lock:
            for a, b in model.pairs[np.flatnonzero(pairs)]:
                place(a)
                place(b)
                if exact.touch(a, b, 2.0 * padding):
                    return False
            for link, index in np.argwhere(obstacles[:, :-1]):
                place(link)
                if exact.touches_obstacle(link, self.world.obstacles[index], padding):
                    return False
            clouded = np.flatnonzero(obstacles[:, -1])
            if len(clouded) and self._touches_cloud(positions, frames, clouded):
                return False
        return True

    def _touches_cloud(self, positions, frames, links):
        """
        Tell whether any of ``links`` really touches the cloud where its spheres caught points.

        The cloud's own points (not the voxel centres the spheres ask, which stand
        for them within half a voxel's diagonal) that each link's spheres hold go to the
        link's own geometry (``ExactGeometry.touches_points``): a point nearer it than
        the padding plus ``CLOUD_MARGIN`` of the cloud's resolution, or inside it, is a
        contact.
        """
        model = self.collision
        header = self.world.cloud.kernel_arrays[2]
        points, starts = self.world.cloud.exact_arrays
        spheres = self.placed_spheres(positions)
        caught = np.empty((len(points), 3))
        margin = CLOUD_MARGIN * self.world.cloud.resolution
        for link in links:
            own = np.ascontiguousarray(spheres[model.sphere_start[link]:
                                               model.sphere_start[link + 1]])
            count = kernel.cloud_points_within(points, starts, header, own, 0.0, caught)
            if count and model.exact.touches_points(link, model.link_pose(frames, link),
                                                    caught[:count], model.padding + margin):
                return True
        return False

    def solve_all(self, position, orientation=None, seed=None, budget=0.02, distinct=1e-2,
                  limit=64):
        """
        Find the distinct answers of one goal within a time budget, the preferred first.

        Attempts from the seed and from the seeded random restarts, as many as the budget
        allows (or until 256 in a row find nothing new); two answers are the same when
        every joint differs by less than ``distinct``, a full-turn joint modulo 2 pi, and
        of such copies the one nearest the seed is kept. ``max_restarts`` and
        ``timeout`` do not apply. The budget is the whole call's: with exact geometry
        the search takes 80 % of it, and the exact checks of new answers whose spheres
        touch stop by 95 % (where one more, as long as the longest yet, would pass it).
        On a redundant chain the answers are samples of continuous families, as many as
        ``limit``, kept spread over them: once ``limit`` are found, a new answer farther
        from all of them than the two closest are from each other takes the place of
        one of those two.

        :param position: goal position, see ``solve``
        :param orientation: optional goal quaternion (x, y, z, w)
        :param seed: (dof,) start configuration and reference of ``nearest``; default the
            middle of the joint ranges
        :param budget: time in [s]
        :param distinct: joint difference in [rad] or [m] that makes two answers two
        :param limit: most answers returned
        :return: ``Solutions`` ordered by the settings' ``prefer`` (``first``: in the
            order found)
        :raises GoalError: see ``solve``; or a budget, distinct or limit that is not a
            positive number
        """
        for name, value in (('budget', budget), ('distinct', distinct), ('limit', limit)):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or \
                    not np.isfinite(value) or value <= 0:
                raise GoalError(f'{name} must be a positive number, got {value!r}')
        goal_positions, quaternions, kind = self._goal_arrays(
            np.atleast_2d(np.asarray(position, dtype=float)),
            None if orientation is None else np.atleast_2d(np.asarray(orientation, dtype=float)))
        if len(goal_positions) != 1:
            raise GoalError(f'solve_all takes one goal, got {len(goal_positions)}')
        start = self._seed_array(None if seed is None else np.asarray(seed, dtype=float), 1)[0]
        answers = np.empty((int(limit), self.chain.dof))
        errors = np.empty((int(limit), 2))
        # Answers whose spheres touch: the real geometry decides, when the model has it.
        room = int(limit) if self._exact is not None else 0
        if room:
            # The meshes' trees, built at the first call (tens of ms): no part of a goal's
            # budget, nor of the checks' estimate below (``warm.warm_up`` loads the kernels).
            self._exact.build()
        touching, touching_errors = np.empty((room, self.chain.dof)), np.empty((room, 2))
        search = float(budget) * (_SEARCH_SHARE if room else 1.0)
        called = time.monotonic()
        code, count, attempts, touched = kernel.solve_all_goal(
            self.chain.kernel_arrays, self._limits, *self._model, goal_positions[0],
            quaternions[0], kind, start, self._real, self._integer, search, float(distinct),
            answers, errors, touching, touching_errors)
        # The kernel keeps its search within its share. The budget counts from the call,
        # so that a process the machine held up still returns in time, but for the
        # first call in a process, whose loading or compiling of the kernel is no part
        # of the goal's budget.
        global _SOLVE_ALL_LOADED
        returned = time.monotonic()
        began = called if _SOLVE_ALL_LOADED else returned - min(returned - called, search)
        _SOLVE_ALL_LOADED = True
        if code:
            raise self._invalid(0, code, goal_positions, quaternions, start[None])
        # ``before``: the longest check of the last call that ran one, halved for each call
        # since that ran none, so that one check the machine held up (or the first, which
        # built the meshes' trees, before they were built ahead) cannot stop the checks of
        # every later call, as it did.
        longest, before = 0.0, self._longest_exact_check
        self._longest_exact_check = before / 2.0
        for index in range(touched):
            # The exact check only for an answer that would be new (a sample a little
            # farther out on a family already found is not worth its check), and only
            # while the budget lasts.
            _, new = kernel.answer_place(touching[index], start, self._limits[2],
                                         float(distinct), answers, count)
            if not new:
                continue
            checked = time.monotonic()
            if checked - began + max(longest, before) > budget * _CHECKS_SHARE:
                break
            free = self.exactly_free(touching[index])
            longest = max(longest, time.monotonic() - checked)
            self._longest_exact_check = longest
            if free:
                count, _ = kernel.keep_answer(
                    touching[index], np.r_[0.0, touching_errors[index]], start,
                    self._limits[2], float(distinct), answers, errors, count)
        answers, errors = answers[:count], errors[:count]
        values, scores = np.empty(count), np.empty(count)
        kernel.preference_values(self.chain.kernel_arrays, self._limits,
                                 int(self._integer[4]), kind, start, answers, values, scores)
        order = np.arange(count) if self.settings.prefer == 'first' else \
            np.argsort(-scores, kind='stable')
        return Solutions(answers[order], errors[order, 0], errors[order, 1],
                         self.settings.prefer, values[order], int(attempts))

    @property
    def kernel_model(self):
        """Return the packed collision model and world, as the kernels take them."""
        return self._model

    @property
    def checking(self):
        """Return True when answers are collision-checked."""
        return self.collision is not None and self.collision.sphere_count > 0

    def contact_names(self, contact):
        """Return the names of a kernel contact (link, link or -1 - obstacle)."""
        names = self.collision.link_names
        other = int(contact[1])
        return (names[int(contact[0])],
                names[other] if other >= 0 else self.world.names()[-1 - other])

    def placed_spheres(self, positions):
        """
        Return the robot's spheres at a configuration, in the base frame.

        :param positions: (dof,) joint positions
        :return: (S, 4) centres [m] and radii [m], padding included
        """
        out = np.zeros((self.collision.sphere_count if self.collision else 0, 4))
        if len(out):
            kernel.placed_spheres(self.chain.kernel_arrays, self._model[0],
                                  np.ascontiguousarray(positions, dtype=float), out)
        return out

    def collisions(self, positions):
        """
        Check configurations against the collision model and the world.

        :param positions: (count, dof) joint positions
        :return: list of the colliding pair's names per row, None where the row is free
        """
        q = np.ascontiguousarray(np.asarray(positions, dtype=float).reshape(-1, self.chain.dof))
        contacts = np.zeros((len(q), 3), dtype=np.int64)
        if self.checking:
            kernel.configuration_contacts(self.chain.kernel_arrays, self._model[0],
                                          self._model[1], q, contacts)
        return [self.contact_names(row) if row[2] else None for row in contacts]

    def solve_batch(self, positions, orientations=None, seeds=None, start_within=None):
        """
        Solve many goals on every core; answers equal one-at-a-time solves bit for bit.

        :param positions: (count, 2) or (count, 3) goal positions in [m]
        :param orientations: optional (count, 4) goal quaternions (x, y, z, w)
        :param seeds: optional (count, dof) start configurations, or (dof,) for all goals
        :param start_within: optional time in [s]: goals not begun this long after the
            call are left alone, with reason ``not_started`` (a caller that must stay
            responsive solves them later); the first goal always begins, and the answers
            of begun goals are unaffected
        :return: ``BatchResult``; each goal has the time budget ``timeout`` of its own
        :raises GoalError: see ``solve``; the message names the offending goal's row, and
            no goal is solved
        """
        start_by = np.inf if start_within is None else \
            kernel.monotonic_seconds() + float(start_within)
        goal_positions, quaternions, kind = self._goal_arrays(
            np.asarray(positions, dtype=float),
            None if orientations is None else np.asarray(orientations, dtype=float))
        count = len(goal_positions)
        initial = self._seed_array(None if seeds is None else np.asarray(seeds, dtype=float),
                                   count)
        row, code = kernel.first_invalid_goal(goal_positions, quaternions, kind, initial)
        if code:
            raise self._invalid(row, code, goal_positions, quaternions, initial)
        answers = np.empty((count, self.chain.dof))
        status = np.empty(count, dtype=np.int64)
        counts = np.empty((count, 2), dtype=np.int64)
        errors = np.empty((count, 2))
        contacts = np.empty((count, 3), dtype=np.int64)
        values = np.empty(count)
        nearer = np.empty((count, self.chain.dof + 2))
        model = (self.chain.kernel_arrays, self._limits, *self._model)
        rows = (goal_positions, quaternions, initial)
        results = (answers, status, counts, errors, contacts, values, nearer)

        in_lanes = kernel.lanes_apply(self._goal_integer)

        def solve_slice(start, stop):
            arguments = (*model, *(a[start:stop] for a in rows[:2]), kind, initial[start:stop],
                         self._real, self._goal_integer, start_by, start == 0)
            if in_lanes:
                kernel.solve_lanes(*arguments, tuple(a[start:stop] for a in results))
            else:
                kernel.solve_goals(*arguments, *(a[start:stop] for a in results))
            # The exact checks of the slice's answers whose spheres touch, in Python, while
            # the other threads' kernels run without the GIL (after the whole batch they
            # were a quarter of a 2-core Panda batch's time). Each row's outcome depends on
            # the row alone, so the order changes nothing.
            for row in start + np.flatnonzero(status[start:stop] == kernel.CONTACT):
                outcome = self._decide_contacts(
                    (status[row], *counts[row], *errors[row], values[row]), goal_positions[row],
                    quaternions[row], kind, initial[row],
                    answers[row], contacts[row], nearer[row])
                status[row], counts[row], errors[row], values[row] = \
                    outcome[0], outcome[1:3], outcome[3:5], outcome[5]
            for row in start + np.flatnonzero(np.isfinite(nearer[start:stop, 0]) &
                                              (status[start:stop] == kernel.CONVERGED)):
                outcome = self._take_nearer(
                    (status[row], *counts[row], *errors[row], values[row]), nearer[row],
                    answers[row], initial[row], kind)
                errors[row], values[row] = outcome[3:5], outcome[5]
        _run_in_slices(solve_slice, count)
        # Names only where an answer collides: a loop over every goal cost 0.6 us a goal.
        collided = [()] * count
        for row in np.flatnonzero(status == kernel.COLLISION):
            collided[row] = self.contact_names(contacts[row])
        return BatchResult(answers, status == kernel.CONVERGED,
                           np.array(_STATUS_REASONS, dtype=object)[status],
                           counts[:, 0].copy(), counts[:, 1].copy(), errors[:, 0].copy(),
                           errors[:, 1].copy(), tuple(collided), contacts[:, 2] == 1,
                           self.settings.prefer, values)

    def path_arrays(self, positions, orientations=None, seed=None):
        """
        Check a path's waypoints and seed; return them as the kernel takes them.

        :param positions: (count, 2) or (count, 3) waypoints in [m], count >= 1
        :param orientations: optional (count, 4) quaternions (x, y, z, w)
        :param seed: (dof,) start configuration; default the middle of the joint ranges;
            brought within the limits when ``respect_limits``
        :return: (positions, quaternions, goal kind, seed)
        :raises GoalError: as ``solve_batch``, naming the waypoint; no waypoint
        """
        goal_positions, quaternions, kind = self._goal_arrays(
            np.asarray(positions, dtype=float),
            None if orientations is None else np.asarray(orientations, dtype=float))
        if not len(goal_positions):
            raise GoalError('a path needs at least one waypoint')
        seeds = self._seed_array(None if seed is None else np.asarray(seed, dtype=float),
                                 len(goal_positions))
        row, code = kernel.first_invalid_goal(goal_positions, quaternions, kind, seeds)
        if code:
            raise self._invalid(row, code, goal_positions, quaternions, seeds, 'waypoint')
        start = np.clip(seeds[0], self._path_limits[0], self._path_limits[1])
        return goal_positions, quaternions, kind, np.ascontiguousarray(start)

    def follow(self, positions, quaternions, kind, seed, reach, deadline, respect_limits=True):
        """
        Solve checked path points in order without a jump: ``kernel.solve_path_points``.

        :param positions: (count, 2 or 3) points from ``path_arrays`` or interpolated
            between them
        :param quaternions: (count, 4) their orientations
        :param kind: the goal kind of ``path_arrays``
        :param seed: (dof,) start configuration
        :param reach: (dof,) largest step of each joint between points, [rad] or [m]
        :param deadline: ``kernel.monotonic_seconds()`` by which to finish
        :param respect_limits: False: solve as if the joints had no limits
        :return: (answers (solved, dof), status code, iterations, position error [m],
            orientation error [rad], contact names), the errors those of the first point
            not solved, the names those of its collision (status COLLISION)
        """
        answers = np.empty((len(positions), self.chain.dof))
        contact = np.zeros(2, dtype=np.int64)
        limits = self._path_limits if respect_limits else self._free_limits
        status, solved, iterations, position_error, orientation_error = \
            kernel.solve_path_points(self.chain.kernel_arrays, limits, *self._model, positions,
                                     quaternions, kind, seed, reach, self._real, self._integer,
                                     deadline, answers, contact)
        names = self.contact_names(contact) if status == kernel.COLLISION else ()
        return answers[:solved], status, iterations, position_error, orientation_error, names

    def reachable(self, position, quaternion, kind, seed):
        """
        Tell whether a goal of a path can be met at all, by a solve with a few restarts.

        :param position: (2,) or (3,) checked point in [m]
        :param quaternion: (4,) its orientation (POSE points)
        :param kind: the goal kind of ``path_arrays``
        :param seed: (dof,) start configuration
        :return: (met, answer)
        """
        answer = np.empty(self.chain.dof)
        contact = np.empty(3, dtype=np.int64)
        status = kernel.solve_goal(self.chain.kernel_arrays, self._limits, *self._model, position,
                                   quaternion, kind, seed, self._real, self._diagnosis_integer,
                                   answer, contact, np.empty(self.chain.dof + 2),
                                   self._thread_scratch()[2])[0]
        return status == kernel.CONVERGED, answer

    def _goal_arrays(self, positions, orientations):
        """Return (count, 2 or 3) positions, (count, 4) quaternions and the goal kind."""
        size = self.chain.goal_size
        if positions.ndim != 2 or positions.shape[1] != size:
            kind = 'planar' if self.chain.planar else 'spatial'
            shape = positions.shape[1:] if positions.ndim == 2 else positions.shape
            raise GoalError(f'a {kind} chain takes {size}-D position goals, got shape {shape}')
        count = len(positions)
        if orientations is None:
            return np.ascontiguousarray(positions), np.zeros((count, 4)), self._position_kind
        if self.chain.planar:
            raise GoalError('a planar chain takes position goals only, got an orientation')
        if orientations.shape != (count, 4):
            raise GoalError(f'orientations must be one quaternion (x, y, z, w) per goal, shape '
                            f'({count}, 4); got {orientations.shape}')
        return (np.ascontiguousarray(positions), np.ascontiguousarray(orientations),
                kernel.GOAL_KINDS['pose'])

    def _seed_array(self, seeds, count):
        dof = self.chain.dof
        if seeds is None:
            return np.tile(self._middle, (count, 1))
        if seeds.ndim == 1:
            seeds = np.tile(seeds, (count, 1))
        if seeds.shape != (count, dof):
            raise GoalError(f'seeds must have {dof} joint positions per goal '
                            f'({shorten(", ".join(self.chain.joint_names))}), got shape '
                            f'{seeds.shape}')
        # A seed a little outside the limits (a measured joint state) is brought within
        # them by the kernel, not refused.
        return np.ascontiguousarray(seeds)

    def _invalid(self, row, code, positions, quaternions, seeds, what='goal'):
        """
        Return the ``GoalError`` for goal ``row``, which the kernel refused with ``code``.

        :param what: what the rows are, for the message: 'goal' or 'waypoint'
        """
        size = self.chain.goal_size
        if code == kernel.INVALID_POSITION:
            return _bad_values(positions[row, :size], f'{what} position {row}',
                               MAX_GOAL_MAGNITUDE)
        if code == kernel.INVALID_ORIENTATION:
            return _bad_values(quaternions[row], f'{what} orientation {row}', np.inf)
        if code == kernel.ZERO_QUATERNION:
            return GoalError(f'{what} {row} has a zero quaternion; the identity is (x, y, z, w) '
                             f'= (0, 0, 0, 1)')
        return _bad_values(seeds[row], f'seed {row}', MAX_GOAL_MAGNITUDE)


def _bad_values(values, what, magnitude):
    """Return the GoalError for values that are not finite or beyond ``magnitude``."""
    if not np.all(np.isfinite(values)):
        return GoalError(f'{what} is not finite: {shorten(values.tolist())}')
    return GoalError(f'{what} is out of range: {shorten(values.tolist())}; coordinates are '
                     f'limited to +-{magnitude:g}')
