"""
Compile the kernels, or load them from numba's on-disk cache, before the first goal.

Beside the kernels it warms, above the solver and the paths, which it exercises: the
node and the offline commands call it before their first goal.

A first compile takes minutes on one core, and two kernels are most of it: the single
solve (``solve_goal``) and the lm batch in lanes (``solve_lanes``), which never call each
other. So with an empty cache and a second core, a helper process (this module run as
``__main__``) compiles the batches, the servo, the clouds and the sphere fit while this
one compiles the single solves, the paths and the checks; then this one runs the whole
warm-up, the helper's part loaded from the cache. ``kernel_cache`` serializes the two
processes' writes to the cache's index, so neither's entry is lost.
"""

import os
from pathlib import Path
import subprocess
import sys

from ik_node.core import kernel
from ik_node.core.chain import Chain, Joint
from ik_node.core.cloud import Cloud
from ik_node.core.collision import model_from_spheres, obstacle, World
from ik_node.core.kinematics import joint_frames, kinematics
from ik_node.core.path import solve_path
from ik_node.core.servo import JointJog, PoseTarget, servo_tick, ServoLimits, ServoState, Twist
from ik_node.core.settings import PathSettings, SolverSettings
from ik_node.core.solver import PARALLEL_BATCH, Solver
from ik_node.core.spheres import fit_spheres
import numpy as np

__all__ = ['kernels_cached', 'warm_up']

# Whether warm_up has run in this process.
_warm = False
#: How long the warm-up waits for its helper, in [s] (a loaded 2-core machine compiled
#: everything in 580 s in one process); after that it compiles the rest itself.
HELPER_SECONDS = 1800


def kernels_cached():
    """
    Tell whether the compiled cache holds the solve kernel for these sources.

    The cache is keyed by a digest of the kernel sources (``kernel_cache``), so a first
    install of new sources, an edit or a numba upgrade finds none and compiles. Reads
    numba's cache index by numba's own name for it; should that ever change, this says
    False and the node only announces a compile.
    """
    from ik_node.core import kernel
    try:
        return os.path.exists(kernel.solve_goal._cache._cache_file._index_path)
    except AttributeError:
        return False


def warm_up():
    """
    Compile the kernels, or load them from numba's on-disk cache, before the first goal.

    A solve of each kind, a batch of each kind, and a path of each kind, on a two-joint
    chain, with and without collision checks: after this, a first goal costs what every
    later one does. Only the first call in a process works; later ones return at once.
    """
    global _warm
    if _warm:
        return
    _warm = True
    helper = _start_helper()
    try:
        _warm_solves(_Rig())
        if helper is not None:
            helper.wait(timeout=HELPER_SECONDS)
    except subprocess.TimeoutExpired:
        pass  # this process compiles what the helper has not
    finally:
        if helper is not None and helper.poll() is None:
            helper.kill()  # an interrupted warm-up, or a helper past its time
            helper.wait()
    rig = _Rig()
    _warm_solves(rig)  # loaded, now: the helper may have compiled some of them first
    _warm_batches_servo_clouds(rig)


def _start_helper():
    """
    Start the process that compiles the other half, if the cache is empty and a core is free.

    ``IK_NODE_WARM_HELPER=0`` compiles everything in this process (as the start-up
    benchmark does, to time each kernel's compile).

    :return: its ``Popen``, or None (the kernels are cached, one core, no process, or off)
    """
    if kernels_cached() or len(os.sched_getaffinity(0)) < 2 or \
            os.environ.get('IK_NODE_WARM_HELPER', '1') == '0':
        return None
    try:
        # Its output is not shown: should it fail, this process compiles its part itself,
        # and says what failed. These very sources first on its path: it compiles into
        # the cache of their digest.
        root = str(Path(__file__).resolve().parents[2])
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(
            [root, *filter(None, [os.environ.get('PYTHONPATH')])]))
        return subprocess.Popen([sys.executable, '-m', 'ik_node.core.warm'], env=env,
                                stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL)
    except OSError:
        return None


class _Rig:
    """A two-joint chain (a turn and a slide), its solvers, spheres, a box and goals."""

    def __init__(self):
        joints = [Joint('turn', 'revolute', np.eye(4), np.array([0.0, 0.0, 1.0]), -3.0, 3.0),
                  Joint('slide', 'prismatic', np.eye(4), np.array([1.0, 0.0, 0.0]), 0.0, 1.0)]
        self.chain = Chain(joints)
        self.solver = Solver(self.chain)
        self.goals = np.tile([0.5, 0.1, 0.0], (PARALLEL_BATCH, 1))
        # A sphere on the base, each joint frame and the tool (the base and the slide make
        # a pair, so the sampling of always-colliding pairs runs), a box.
        spheres = {name: np.array([[0.0, 0.0, 0.0, 0.05]])
                   for name in ('base_link', 'turn', 'slide', 'tool')}
        self.model = model_from_spheres(None, self.chain, spheres, source='warm-up')
        self.box = obstacle('warm/0', 'box', [2.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0],
                            [0.1, 0.1, 0.1])
        self.checked = Solver(self.chain, collision=self.model, world=World([self.box]))
        # A box mesh: the exact cloud check and the sphere fit.
        self.corners = np.array([[x, y, z] for x in (0.0, 0.1) for y in (0.0, 0.05)
                                 for z in (0.0, 0.02)])
        self.faces = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5],
                               [0, 5, 1], [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4],
                               [1, 5, 7], [1, 7, 3]])


def _warm_solves(rig):
    """Warm the single solves, every solution, paths, the checks called from Python."""
    chain, solver, checked, goals = rig.chain, rig.solver, rig.checked, rig.goals
    solver.solve(goals[0], [0.0, 0.0, 0.0, 1.0])
    solver.solve_all(goals[0], budget=1e-3)
    solver.solve_all(goals[0], [0.0, 0.0, 0.0, 1.0], budget=1e-3)
    # A batch of a method that the lanes do not solve: solve_goal, goal after goal.
    Solver(chain, SolverSettings(method='dls')).solve_batch(goals[:2])
    # A budget no compile can spend, so that the paths reach their timing.
    unhurried = PathSettings(timeout=600.0)
    solve_path(solver, goals[:1], None, None, unhurried)
    solve_path(solver, goals[:1], [[0.0, 0.0, 0.0, 1.0]], None, unhurried)
    joint_frames(chain, np.zeros(2))
    kinematics(chain, np.zeros(2))
    checked.solve(goals[0], [0.0, 0.0, 0.0, 1.0])
    checked.solve_all(goals[0], budget=1e-3)
    # An answer of solve_all whose spheres touch joins the others once the exact check
    # frees it: called from Python, not only from the kernel.
    kernel.answer_place(np.zeros(2), np.zeros(2), np.zeros(2, dtype=np.bool_), 1e-2,
                        np.empty((1, 2)), 0)
    kernel.keep_answer(np.zeros(2), np.zeros(3), np.zeros(2), np.zeros(2, dtype=np.bool_), 1e-2,
                       np.empty((1, 2)), np.empty((1, 2)), 0)
    solve_path(checked, goals[:1], None, None, unhurried)
    checked.collisions(np.zeros((1, 2)))
    # The exact check's candidates and a new robot's sampled pair rules: kernels called
    # from Python only for a robot with meshes or without an SRDF (a new workspace's node
    # otherwise compiled sphere_contacts at its first answer whose spheres touch: 7 s).
    checked.touching(np.zeros(2))
    kernel.pair_contacts(chain.kernel_arrays, rig.model.kernel_arrays, np.zeros((1, 2)),
                         np.zeros((1, len(rig.model.pairs)), dtype=np.bool_))
    checked.placed_spheres(np.zeros(2))


def _warm_batches_servo_clouds(rig, helper=False):
    """Warm the batches in lanes, the servo, clouds, the sphere fit, rows: the helper's half."""
    chain, solver, checked, goals = rig.chain, rig.solver, rig.checked, rig.goals
    # First what the single solves do not call: the other half meanwhile compiles the
    # Newton attempt, the polish and the collision checks, which the batches below then
    # load from the cache instead of compiling them a second time (the batches first, the
    # helper alone took 136 s; the whole warm-up, two runs each way in turn: 77 -> 72 s,
    # 131 -> 100 s).
    # The sphere fit of a new robot's meshes: a box, in one corner of its own.
    fit_spheres(rig.corners, rig.faces)
    # The offline solve command's rows, written and read.
    kernel.write_answer_rows(np.zeros(1, dtype=np.bool_), np.zeros(1, dtype=np.int64),
                             np.zeros((1, 1)).view(np.uint64), np.empty(64, dtype=np.uint8))
    kernel.read_decimal_rows(np.frombuffer(b'1.5', dtype=np.uint8),
                             np.empty((1, 1), dtype=np.uint64))
    # A point cloud: its reading (float32 and float64 coordinates), its build, and the
    # exact check of a link against its own points: the points its spheres caught, then
    # a mesh's triangles or a primitive's surface.
    for kind in (np.float32, np.float64):
        for writeable in (False, True):  # a message's bytes, or a deserialized array
            view = np.zeros((1, 4), dtype=kind)[:, ::2]
            view.flags.writeable = writeable
            kernel.gather_points(view, view, view, 1.0, np.empty((2, 3)))
    cloud = Cloud.build(np.array([[2.0, 0.0, 0.0], [0.3, 0.3, 0.0]]), checked, np.zeros(2))
    points, starts = cloud.exact_arrays
    kernel.cloud_points_within(points, starts, cloud.kernel_arrays[2], np.zeros((1, 4)), 0.0,
                               np.empty((len(points), 3)))
    kernel.points_touch_mesh(rig.corners, rig.faces, np.zeros((1, 3)), 1, 0.0)
    kernel.points_touch_primitive(0, np.ones(3), np.zeros((1, 3)), 1, 0.0)
    # A servo tick of each command, with and without collision checking.
    limits, rest = ServoLimits.for_chain(chain), ServoState(np.zeros(2), np.zeros(2))
    for command in (None, PoseTarget(goals[0], np.eye(3)), Twist(np.ones(3), np.zeros(3)),
                    JointJog(np.ones(2))):
        servo_tick(solver, rest, command, limits)
        servo_tick(checked, rest, command, limits)
    # The batches, alone, checked and before the cloud.
    solver.solve_batch(goals)
    checked.solve_batch(goals)
    clouded = Solver(chain, collision=rig.model, world=World([rig.box], cloud))
    clouded.solve_batch(goals)
    if not helper:  # a single solve: the other half compiles solve_goal
        clouded.solve(goals[0], [0.0, 0.0, 0.0, 1.0])


if __name__ == '__main__':
    # The helper (``_start_helper``): its half only, into the shared cache.
    _warm_batches_servo_clouds(_Rig(), helper=True)
