"""
Collision-free IK, judged by an exact mesh check: pinocchio + coal on the same meshes.

Scenes: the Panda alone (self-collision, its SRDF), the UR5 on a table, the Panda before
a shelf. Goals are tool poses of random in-limit configurations that the exact check
finds free, so every goal has a free answer; seeds are random in the limits. Each
answer is judged by our own FK and limits (``chains.check``) and by the exact check,
never by the solver's own flag. The peer is MoveIt's way: TRAC-IK (pytracik) re-seeded
until the exact check passes or its 5 ms pass.
"""

from pathlib import Path
import tempfile
import time

from bench.chains import alternating_best, BenchChain, check, Goals, path_only_urdf
from bench.peers import TRAC_IK_TIMEOUT, TracIK
from ik_node.core import forward_kinematics, matrix_to_quaternion
from ik_node.core.pairs import ALWAYS_FRACTION
from ik_node.core.warm import warm_up
from ik_node.params import build_config, read_parameter_file
import numba
import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
EXAMPLES = ROOT / 'msg_examples'
SCENES = (('Panda alone', 'panda.yaml'), ('UR5 on a table', 'ur5_table.yaml'),
          ('Panda before a shelf', 'panda_shelf.yaml'))
# The shelf's compartment (objects_shelf_panda.yaml): goals of that scene put the hand
# inside it, [x, y, z] low and high in [m].
_COMPARTMENT = (np.array([0.57, -0.38, 0.22]), np.array([0.93, 0.38, 0.58]))


def pinocchio_configuration(pin, model, joint_names):
    """
    Return a function from the chain's joint positions to pinocchio's configuration vector.

    An unbounded revolute joint (a URDF ``continuous`` joint) takes two entries of
    pinocchio's ``q``, its angle's cosine and sine, not the angle.
    """
    joints = [model.joints[model.getJointId(name)] for name in joint_names]
    plain = np.array([index for index, joint in enumerate(joints) if joint.nq == 1], dtype=int)
    circle = np.array([index for index, joint in enumerate(joints) if joint.nq == 2], dtype=int)
    plain_q = np.array([joints[index].idx_q for index in plain], dtype=int)
    circle_q = np.array([joints[index].idx_q for index in circle], dtype=int)

    def configuration(positions):
        q = pin.neutral(model)
        q[plain_q] = positions[plain]
        q[circle_q] = np.cos(positions[circle])
        q[circle_q + 1] = np.sin(positions[circle])
        return q
    return configuration


class ExactCheck:
    """pinocchio + coal on the URDF's collision meshes, with the same SRDF and obstacles."""

    def __init__(self, config, srdf_path):
        """Load the robot's meshes and the world; disable the SRDF's and always-on pairs."""
        import coal
        import pinocchio as pin
        self._pin = pin
        text = config.urdf_text.replace('package://ik_node/', f'{ROOT}/')
        with tempfile.NamedTemporaryFile('w', suffix='.urdf', delete=False) as stream:
            stream.write(text)
        self.model = pin.buildModelFromUrdf(stream.name)
        self.geometry = pin.buildGeomFromUrdf(self.model, stream.name,
                                              pin.GeometryType.COLLISION, package_dirs=[])
        self.geometry.addAllCollisionPairs()
        pin.removeCollisionPairs(self.model, self.geometry, str(srdf_path))
        robot_objects = list(range(len(self.geometry.geometryObjects)))
        for item in (config.solver.world.obstacles if config.solver.world else ()):
            half = item.size / 2
            shape = {'box': lambda: coal.Box(*item.size),
                     'sphere': lambda: coal.Sphere(half[0]),
                     'cylinder': lambda: coal.Cylinder(half[0], item.size[2])}[item.kind]()
            placement = pin.SE3(item.pose[:3, :3].copy(), item.pose[:3, 3].copy())
            index = self.geometry.addGeometryObject(pin.GeometryObject(item.name, 0, 0,
                                                                       placement, shape))
            for other in robot_objects:
                # Links no chain joint moves are never checked against the world.
                if self.geometry.geometryObjects[other].parentJoint != 0:
                    self.geometry.addCollisionPair(pin.CollisionPair(other, index))
        self.data = self.model.createData()
        self.geometry_data = pin.GeometryData(self.geometry)
        self._q = pinocchio_configuration(pin, self.model, config.chain.joint_names)
        self._drop_always_colliding(config)

    def _drop_always_colliding(self, config):
        """Drop pairs in collision in 95 % of samples, as the sphere model does (MoveIt's rule)."""
        pin = self._pin
        rng = np.random.default_rng(0)
        samples = config.chain.random_configurations(rng, 300)
        counts = np.zeros(len(self.geometry.collisionPairs))
        for positions in samples:
            pin.computeCollisions(self.model, self.data, self.geometry, self.geometry_data,
                                  self._q(positions), False)
            counts += [result.isCollision() for result in self.geometry_data.collisionResults]
        for index in sorted(np.flatnonzero(counts >= ALWAYS_FRACTION * len(samples)),
                            reverse=True):
            self.geometry.removeCollisionPair(self.geometry.collisionPairs[int(index)])
        self.geometry_data = pin.GeometryData(self.geometry)

    def collides(self, positions):
        """Tell whether a configuration collides, exactly."""
        return self._pin.computeCollisions(self.model, self.data, self.geometry,
                                           self.geometry_data, self._q(positions), True)


def _goals(config, exact, count, rng, inside=None):
    """Return goals from configurations the exact check finds free (the tool ``inside``)."""
    chain = config.chain
    free = []
    while len(free) < count:
        draws = chain.random_configurations(rng, 20 * count)
        if inside is not None:
            tool = forward_kinematics(chain, draws)[:, :3, 3]
            draws = draws[np.all((tool >= inside[0]) & (tool <= inside[1]), axis=1)]
        free += [positions for positions in draws if not exact.collides(positions)]
    free = np.array(free[:count])
    tool = forward_kinematics(chain, free)
    return Goals(tool[:, :3, 3], matrix_to_quaternion(tool[:, :3, :3]), tool[:, :3, :3],
                 {'random': chain.random_configurations(rng, count)})


def _judge(bench_chain, goals, exact, answers):
    """Return (met, in collision) per goal: met = meets the goal by our FK and limits."""
    met = np.array([check(bench_chain, goals, index, answer)
                    for index, answer in enumerate(answers)])
    colliding = np.array([answer is not None and exact.collides(np.asarray(answer))
                          for answer in answers])
    return met, colliding


def _row(name, met, colliding, times):
    times = np.array(times) * 1e6
    called = met.sum()
    share = 100 * np.mean(colliding & met) / max(np.mean(met), 1e-12)
    return (f'| {name} | {share:.2f} % ({int(np.sum(colliding & met))} of {called}) | '
            f'{100 * np.mean(met & ~colliding):.1f} % | {times.mean():.0f} | '
            f'{np.percentile(times, 95):.0f} |')


def _trac_ik_rejection(peer, chain, exact, position, quaternion, seed, rng):
    """Re-seed TRAC-IK until the exact check passes or TRAC_IK_TIMEOUT passes in all."""
    deadline = time.perf_counter() + TRAC_IK_TIMEOUT
    while True:
        answer = peer.solve(position, quaternion, seed)
        if answer is not None and not exact.collides(np.asarray(answer)):
            return answer
        if time.perf_counter() > deadline:
            return None
        seed = chain.random_configurations(rng, 1)[0]


def run(count=500, log=print):
    """Run the collision benchmark; return its Markdown section."""
    warm_up()
    sections = []
    for title, file in SCENES:
        # The first answer met, as TRAC-IK's Speed mode returns (see ik_bench).
        values = {**read_parameter_file(EXAMPLES / file), 'prefer': 'first'}
        config = build_config(values, base_dir=EXAMPLES)
        unchecked = build_config({**values, 'collision_check': False}, base_dir=EXAMPLES)
        srdf = (ROOT / values['srdf_file'].replace('package://ik_node/', ''))
        exact = ExactCheck(config, srdf)
        rng = np.random.default_rng(2013)
        goals = _goals(config, exact, count, rng,
                       _COMPARTMENT if file == 'panda_shelf.yaml' else None)
        chain = config.chain
        base, tip = chain.base_frame, chain.tip_frame
        urdf = path_only_urdf(config.urdf_text, base, tip)
        bench_chain = BenchChain(title, chain, urdf, base, tip)
        seeds = goals.seeds['random']
        log(f'{title}: {count} goals')
        lines = [f'### {title}', '',
                 f'{count} goals, tool poses of random configurations the exact check finds '
                 f'free' + (' with the hand inside the shelf' if file == 'panda_shelf.yaml'
                            else '') + f'; random seeds. {config.describe_collision()}.', '',
                 '| solver | answers the exact check finds in collision | goals answered '
                 'collision-free | mean [us] | p95 [us] |', '| --- | ---: | ---: | ---: | ---: |']
        for name, solver_config in (('ik_node, collision_check off', unchecked),
                                    ('ik_node, collision_check on', config)):
            # One untimed goal first: the meshes' FCL trees are built at the first exact
            # check (the robot benchmark times that first start), not in every goal.
            model = solver_config.collision
            if model is not None and model.exact is not None:
                model.exact.build()
            solver_config.solver.solve(goals.positions[0], goals.quaternions[0], seeds[0])
            answers, times = [], []
            for index in range(count):
                start = time.perf_counter()
                result = solver_config.solver.solve(goals.positions[index],
                                                    goals.quaternions[index], seeds[index])
                times.append(time.perf_counter() - start)
                answers.append(result.positions if result.converged else None)
            met, colliding = _judge(bench_chain, goals, exact, answers)
            lines.append(_row(name, met, colliding, times))
        peer = TracIK(bench_chain)
        _trac_ik_rejection(peer, chain, exact, goals.positions[0], goals.quaternions[0],
                           seeds[0], np.random.default_rng(0))  # untimed, as above
        peer_rng = np.random.default_rng(7)
        answers, times = [], []
        for index in range(count):
            start = time.perf_counter()
            answers.append(_trac_ik_rejection(peer, chain, exact, goals.positions[index],
                                              goals.quaternions[index], seeds[index],
                                              peer_rng))
            times.append(time.perf_counter() - start)
        met, colliding = _judge(bench_chain, goals, exact, answers)
        lines.append(_row('TRAC-IK + exact check, re-seeded until free (5 ms)', met,
                          colliding, times))
        sections.append('\n'.join(lines))
        if file == 'panda.yaml':
            sections.append(_check_costs(config, exact))
            sections.append(_batches(config, unchecked, goals))
    return '\n\n'.join(sections)


def _check_costs(config, exact):
    """Time the check itself: the sphere model (FK included) and the exact mesh check."""
    from ik_node.core import kernel
    chain = config.chain
    positions = chain.random_configurations(np.random.default_rng(5), 20000)
    contacts = np.zeros((len(positions), 3), dtype=np.int64)
    arguments = (chain.kernel_arrays, *config.solver._model, positions, contacts)
    kernel.configuration_contacts(*arguments)
    best = np.inf
    for _ in range(5):
        start = time.perf_counter()
        kernel.configuration_contacts(*arguments)
        best = min(best, time.perf_counter() - start)
    sphere_us = best / len(positions) * 1e6
    start = time.perf_counter()
    exact_hits = np.array([exact.collides(q) for q in positions[:2000]])
    exact_us = (time.perf_counter() - start) / 2000 * 1e6
    sphere_hits = contacts[:2000, 2] == 1
    counts = config.collision.sphere_counts()
    lines = ['### The check itself (Panda, self-collision)', '',
             '| check | us per configuration | in collision (2000 random configurations) |',
             '| --- | ---: | ---: |',
             f'| ik_node spheres ({config.collision.sphere_count} spheres, '
             f'{len(config.collision.pairs)} link pairs; the hulls where they touch; FK '
             f'included) | {sphere_us:.2f} | '
             f'{100 * sphere_hits.mean():.1f} % |',
             f'| pinocchio + coal on the meshes | {exact_us:.1f} | '
             f'{100 * exact_hits.mean():.1f} % |', '',
             f'Exact-free configurations the spheres and hulls call colliding (the '
             f"model's conservatism): {100 * np.mean(sphere_hits & ~exact_hits):.1f} %; "
             f'exact collisions they miss: {int(np.sum(exact_hits & ~sphere_hits))}.', '',
             'Spheres per link: ' + ', '.join(f'{name} {count}'
                                              for name, count in counts.items()) + '.']
    return '\n'.join(lines)


def _batches(config, unchecked, goals):
    """Batch throughput, collision-free and plain, on 1 thread and on every core."""
    count = len(goals.positions)
    repeats = max(1, 20000 // count)
    positions = np.tile(goals.positions, (repeats, 1))
    quaternions = np.tile(goals.quaternions, (repeats, 1))
    seeds = np.tile(goals.seeds['random'], (repeats, 1))
    lines = ['### Batches (Panda alone)', '',
             '| solve | threads | solves/s (best of 5, on and off in turn) | converged |',
             '| --- | ---: | ---: | ---: |']
    cores = numba.config.NUMBA_NUM_THREADS
    solvers = (('collision_check on', config.solver), ('collision_check off', unchecked.solver))
    for threads in sorted({1, cores}):
        numba.set_num_threads(threads)
        batches = {}
        for name, solver in solvers:
            batches[name] = solver.solve_batch(positions, quaternions, seeds)  # untimed
        # On and off in turn, the shortest of each (``alternating_best``).
        seconds = alternating_best([lambda solver=solver: solver.solve_batch(
            positions, quaternions, seeds) for _, solver in solvers])
        for (name, _), elapsed in zip(solvers, seconds):
            lines.append(f'| {name} | {threads} | {len(positions) / elapsed:,.0f} | '
                         f'{100 * batches[name].converged.mean():.1f} % |')
    numba.set_num_threads(cores)
    return '\n'.join(lines)
