"""
Your robot: arms the package never saw, tried as a new user would, without an SRDF.

The shipped two without their SRDFs, and arms of example-robot-data (its URDFs and
meshes, DAE included; package:// paths rewritten to its install). Per robot:

- the first start from an empty fit cache, in a process of its own: seconds from
  import to the first answer with collision checking on, peak RSS, the slowest link's
  fit;
- the link pairs each rule removes, ours against the same rules (MoveIt Setup
  Assistant's default / always / never over the same 10,000 configurations) run with
  pinocchio + coal on the same meshes, and the pairs the two decide differently;
- goals: tool poses of random configurations that pinocchio + coal find free (every
  pair checked but those the setup assistant drops whatever the sample: adjacent, on
  one rigid body, default, always); per solver the share answered and the answers in
  collision by that check; ik_node against TRAC-IK re-seeded until coal finds its
  answer free (5 ms), MoveIt's way; one goal's time, and a batch with collision
  checking on against off.
"""

import json
import os
from pathlib import Path
import subprocess
import sys
import sysconfig
import tempfile
import time

from bench.chains import alternating_best, BenchChain, check, Goals, path_only_urdf
from bench.collision_bench import _trac_ik_rejection, pinocchio_configuration
from bench.peers import TracIK
from ik_node.core import forward_kinematics, matrix_to_quaternion
from ik_node.core import pairs as pair_rules
from ik_node.params import build_config
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
# (name, URDF: shipped, or under example-robot-data's robots/, base, tip)
ROBOTS = (
    ('UR5 (shipped)', 'ik_node:robots/ur5_robot.urdf', 'base_link', 'tool0'),
    ('Panda (shipped)', 'ik_node:robots/panda.urdf', 'panda_link0', 'panda_hand'),
    ('UR10', 'ur_description/urdf/ur10_robot.urdf', 'base_link', 'tool0'),
    ('UR3', 'ur_description/urdf/ur3_robot.urdf', 'base_link', 'tool0'),
    ('SO-101', 'so_arm_description/urdf/so101.urdf', 'base_link', 'gripper_frame_link'),
    ('Unitree Z1', 'z1_description/urdf/z1.urdf', 'link00', 'link06'),
    ('Kinova Jaco2 (DAE)', 'kinova_description/robots/kinova.urdf', 'j2s6s200_link_base',
     'j2s6s200_end_effector'),
)
_STRUCTURAL = ('adjacent', 'on one rigid body')
_DROPPED = (*_STRUCTURAL, pair_rules.RULES[1], pair_rules.RULES[2])

# The first start, in a fresh process with an empty cache: the user's first minute.
_FIRST_START = r"""
import json, os, resource, sys, time
start = time.perf_counter()
from ik_node.core import forward_kinematics
from ik_node.params import build_config
urdf, base, tip = sys.argv[1:4]
config = build_config({'urdf_file': urdf, 'base_link': base, 'tip_link': tip})
middle = config.chain.middle_configuration()
answer = config.solver.solve(forward_kinematics(config.chain, middle)[:3, 3])
seconds = time.perf_counter() - start
from ik_node.core import spheres
slowest = 0.0
for shapes in config.collision.exact.link_shapes:
    for shape in shapes:
        if shape.kind == 'mesh':
            began = time.perf_counter()
            spheres.fit_spheres(*shape.data)
            slowest = max(slowest, time.perf_counter() - began)
print(json.dumps({'seconds': seconds, 'converged': bool(answer.converged),
                  'rss': resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6,
                  'slowest_fit': slowest}))
"""


def _robots_folder():
    folder = Path(sysconfig.get_paths()['purelib']) / 'cmeel.prefix/share/example-robot-data'
    if not folder.exists():
        raise SystemExit('robot benchmark: pip install example-robot-data (the bench extra)')
    return folder


def _urdf(where, folder, scratch):
    """Write the URDF with every mesh path absolute; return its path."""
    if where.startswith('ik_node:'):
        path = ROOT / where.split(':', 1)[1]
        text = path.read_text().replace('package://ik_node/', f'file://{ROOT}/')
    else:
        path = folder / 'robots' / where
        text = path.read_text().replace('package://example-robot-data/',
                                        f'file://{folder}/')
    out = Path(scratch) / f'{path.stem}.urdf'
    out.write_text(text)
    return out


class CoalRobot:
    """pinocchio + coal on the URDF's collision meshes, checked per link pair."""

    def __init__(self, urdf, config):
        """Load the meshes; map each geometry object to its link."""
        import pinocchio as pin
        self._pin = pin
        self.model = pin.buildModelFromUrdf(str(urdf))
        self.geometry = pin.buildGeomFromUrdf(self.model, str(urdf), pin.GeometryType.COLLISION,
                                              package_dirs=[])
        self.geometry.addAllCollisionPairs()
        self.data = self.model.createData()
        self.geometry_data = pin.GeometryData(self.geometry)
        frames = self.model.frames
        self.links = [frames[item.parentFrame].name for item in self.geometry.geometryObjects]
        self.pair_links = [frozenset((self.links[pair.first], self.links[pair.second]))
                           for pair in self.geometry.collisionPairs]
        self._q = pinocchio_configuration(pin, self.model, config.chain.joint_names)

    def contacts(self, positions):
        """Return the link pairs in contact at a chain configuration."""
        self._pin.computeCollisions(self.model, self.data, self.geometry, self.geometry_data,
                                    self._q(np.asarray(positions)), False)
        return {link_pair for link_pair, result in zip(self.pair_links,
                                                       self.geometry_data.collisionResults)
                if result.isCollision() and len(link_pair) == 2}

    def rules(self, chain, candidates):
        """Run the setup assistant's rules on ``candidates``: {pair: rule or None}."""
        standing = self.contacts(pair_rules.standing_configuration(chain))
        samples = chain.random_configurations(np.random.default_rng(0),
                                              pair_rules.NEVER_SAMPLES)
        counts = dict.fromkeys(candidates, 0)
        for index, q in enumerate(samples):
            for pair in self.contacts(q) & counts.keys():
                counts[pair] += 1
            if index + 1 == pair_rules.ALWAYS_SAMPLES:
                always = {pair for pair, count in counts.items()
                          if count >= pair_rules.ALWAYS_FRACTION * pair_rules.ALWAYS_SAMPLES}
        decided = {}
        for pair in candidates:
            if pair in standing:
                decided[pair] = pair_rules.RULES[1]
            elif pair in always:
                decided[pair] = pair_rules.RULES[2]
            elif counts[pair] == 0:
                decided[pair] = pair_rules.RULES[3]
            else:
                decided[pair] = None
        return decided


def _first_start(urdf, base, tip):
    with tempfile.TemporaryDirectory() as cache:
        done = subprocess.run([sys.executable, '-c', _FIRST_START, str(urdf), base, tip],
                              capture_output=True, text=True, cwd=ROOT, timeout=600,
                              env=dict(os.environ, IK_NODE_CACHE=cache))
    if done.returncode:
        raise RuntimeError(done.stderr[-2000:])
    return json.loads(done.stdout.strip().splitlines()[-1])


def _goals(config, truth, count, rng):
    free = []
    while len(free) < count:
        for q in config.chain.random_configurations(rng, count):
            if not truth(q):
                free.append(q)
    tool = forward_kinematics(config.chain, np.array(free[:count]))
    return Goals(tool[:, :3, 3], matrix_to_quaternion(tool[:, :3, :3]), tool[:, :3, :3],
                 {'random': config.chain.random_configurations(rng, count)})


def run(count=200, log=print):
    """Run the robot benchmark; return its Markdown section."""
    folder = _robots_folder()
    starts = ['| robot | triangles | first answer [s] | peak RSS [GB] | slowest link fit [s] |',
              '| --- | ---: | ---: | ---: | ---: |']
    rules = ['| robot | pairs | adjacent + rigid | default (ours / coal) | always (ours / coal) '
             '| never (ours / coal) | decided differently |',
             '| --- | ---: | ---: | ---: | ---: | ---: | ---: |']
    answers = ['| robot | solver | answered | in collision (coal) | mean [us] | p95 [us] |',
               '| --- | --- | ---: | ---: | ---: | ---: |']
    batches = ['| robot | batch, collision on / off [us a goal, best of 5 in turn] | on/off |',
               '| --- | ---: | ---: |']
    with tempfile.TemporaryDirectory() as scratch:
        for name, where, base, tip in ROBOTS:
            log(f'{name}: first start')
            urdf = _urdf(where, folder, scratch)
            first = _first_start(urdf, base, tip)
            config = build_config({'urdf_file': str(urdf), 'base_link': base, 'tip_link': tip,
                                   'prefer': 'first'})
            model = config.collision
            triangles = sum(len(shape.data[1]) for shapes in model.exact.link_shapes
                            for shape in shapes if shape.kind == 'mesh')
            starts.append(f'| {name} | {triangles} | {first["seconds"]:.1f} | '
                          f'{first["rss"]:.2f} | {first["slowest_fit"]:.2f} |')
            log(f'{name}: pairs by pinocchio + coal')
            coal = CoalRobot(urdf, config)
            ours = {frozenset(item[:2]): item[2] for item in model.skipped}
            ours.update({frozenset((model.link_names[a], model.link_names[b])): None
                         for a, b in model.pairs})
            candidates = [pair for pair, reason in ours.items() if reason not in _STRUCTURAL]
            theirs = coal.rules(config.chain, candidates)
            counts = [(sum(ours[pair] == rule for pair in candidates),
                       sum(theirs[pair] == rule for pair in candidates))
                      for rule in pair_rules.RULES[1:]]
            differ = sum(ours[pair] != theirs[pair] for pair in candidates)
            rules.append(f'| {name} | {len(ours)} | {len(ours) - len(candidates)} | ' + ' | '.join(
                f'{a} / {b}' for a, b in counts) + f' | {differ} |')
            dropped = {pair for pair, rule in theirs.items() if rule in _DROPPED[2:]}

            def truth(q, coal=coal, dropped=dropped):
                return bool(coal.contacts(q) - dropped - {
                    pair for pair, reason in ours.items() if reason in _STRUCTURAL})
            log(f'{name}: {count} goals')
            goals = _goals(config, truth, count, np.random.default_rng(2013))
            bench_chain = BenchChain(name, config.chain, path_only_urdf(
                urdf.read_text(), base, tip), base, tip)
            seeds = goals.seeds['random']
            # Untimed: the meshes' trees (``exact.py``), else built by the first exact check,
            # which may come late in the loop (only answers whose spheres touch need one).
            if config.collision is not None and config.collision.exact is not None:
                config.collision.exact.build()
            config.solver.solve(goals.positions[0], goals.quaternions[0], seeds[0])
            found, times = [], []
            for index in range(count):
                began = time.perf_counter()
                result = config.solver.solve(goals.positions[index], goals.quaternions[index],
                                             seeds[index])
                times.append(time.perf_counter() - began)
                found.append(result.positions if result.converged and result.free else None)
            answers.append(_answer_row(name, 'ik_node', bench_chain, goals, found, times, truth))
            peer, peer_rng = TracIK(bench_chain), np.random.default_rng(7)

            class Exact:
                def collides(self, q):
                    return truth(q)
            found, times = [], []
            for index in range(count):
                began = time.perf_counter()
                found.append(_trac_ik_rejection(peer, config.chain, Exact(),
                                                goals.positions[index],
                                                goals.quaternions[index], seeds[index],
                                                peer_rng))
                times.append(time.perf_counter() - began)
            answers.append(_answer_row(name, 'TRAC-IK + coal, re-seeded until free (5 ms)',
                                       bench_chain, goals, found, times, truth))
            unchecked = build_config({'urdf_file': str(urdf), 'base_link': base,
                                      'tip_link': tip, 'prefer': 'first',
                                      'collision_check': False})
            # The goals ten times over (a batch of 200 takes milliseconds), collision on and
            # off in turn, the shortest of each (``alternating_best``).
            batch = [np.tile(array, (10, 1)) for array in (goals.positions, goals.quaternions,
                                                           seeds)]
            solvers = (config.solver, unchecked.solver)
            for solver in solvers:
                solver.solve_batch(*batch)  # untimed
            costs = [seconds / len(batch[0]) * 1e6 for seconds in alternating_best(
                [lambda solver=solver: solver.solve_batch(*batch) for solver in solvers])]
            batches.append(f'| {name} | {costs[0]:.0f} / {costs[1]:.0f} | '
                           f'{costs[1] / costs[0]:.2f} |')
    return '\n\n'.join([
        '### First start, empty cache', '\n'.join(starts),
        "### Link pairs without an SRDF: our rules against pinocchio + coal's", '\n'.join(rules),
        f'### {count} goals free by pinocchio + coal, random seeds', '\n'.join(answers),
        '### Batches', '\n'.join(batches)])


def _answer_row(robot, solver, bench_chain, goals, found, times, truth):
    met = np.array([check(bench_chain, goals, index, answer)
                    for index, answer in enumerate(found)])
    colliding = np.array([answer is not None and truth(np.asarray(answer)) for answer in found])
    times = np.array(times) * 1e6
    return (f'| {robot} | {solver} | {100 * np.mean(met & ~colliding):.1f} % | '
            f'{int(np.sum(met & colliding))} | {times.mean():.0f} | '
            f'{np.percentile(times, 95):.0f} |')
