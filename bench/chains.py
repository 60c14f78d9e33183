"""
The benchmark's chains, goals and seeds, and the one check every answer must pass.

Success is always judged here, by ik_node's own forward kinematics, never by a
library's own flag: position error below 1e-4 m, orientation error below 1e-3 rad for
pose goals, and every joint within its limits.
"""

from dataclasses import dataclass
from pathlib import Path
import time
import xml.etree.ElementTree as ElementTree

from ik_node.core import (chain_from_urdf, forward_kinematics, matrix_to_quaternion,
                          planar_chain, rotation_error)
import numpy as np

ROBOTS = Path(__file__).resolve().parent.parent / 'robots'

POSITION_LIMIT = 1e-4
ORIENTATION_LIMIT = 1e-3
LIMIT_SLACK = 1e-9


@dataclass
class BenchChain:
    """A named chain, with its URDF (cut to the base -> tip path) for the peers."""

    name: str
    chain: object
    urdf: str = None
    base: str = None
    tip: str = None

    @property
    def pose_goals(self):
        """Tell whether goals are full poses (spatial chains) or positions (planar)."""
        return not self.chain.planar


def path_only_urdf(text, base, tip):
    """
    Return URDF XML holding only the links and joints from ``base`` to ``tip``.

    ikpy follows the first child of every link to the end of the robot, and KDL warns
    about the root's inertia; a URDF of just the chain gives every solver the same arm.
    """
    root = ElementTree.fromstring(text)
    joints = {joint.find('child').get('link'): joint for joint in root.findall('joint')}
    keep_links, keep_joints = {tip}, []
    link = tip
    while link != base:
        joint = joints[link]
        keep_joints.append(joint)
        link = joint.find('parent').get('link')
        keep_links.add(link)
    robot = ElementTree.Element('robot', name=root.get('name', 'robot'))
    # A massless dummy root keeps KDL from refusing an inertial root link.
    ElementTree.SubElement(robot, 'link', name='bench_root')
    fixed = ElementTree.SubElement(robot, 'joint', name='bench_root_joint', type='fixed')
    ElementTree.SubElement(fixed, 'parent', link='bench_root')
    ElementTree.SubElement(fixed, 'child', link=base)
    for element in root.findall('link'):
        if element.get('name') in keep_links:
            for child in list(element):
                if child.tag in ('visual', 'collision'):
                    element.remove(child)
            robot.append(element)
    for joint in reversed(keep_joints):
        robot.append(joint)
    return ElementTree.tostring(robot, encoding='unicode')


def bench_chains():
    """Return the four chains of the benchmark: planar 3 and 10, UR5, Panda."""
    chains = [BenchChain('planar 3-link', planar_chain([1.0, 1.0, 1.0])),
              BenchChain('planar 10-link', planar_chain(
                  [0.3] * 10, lower=[-2.5] * 10, upper=[2.5] * 10))]
    for name, file, base, tip in (('UR5', 'ur5_robot.urdf', 'base_link', 'tool0'),
                                  ('Panda', 'panda.urdf', 'panda_link0', 'panda_hand')):
        urdf = path_only_urdf((ROBOTS / file).read_text(), base, tip)
        chains.append(BenchChain(name, chain_from_urdf(urdf, base, tip), urdf, base, tip))
    return chains


@dataclass
class Goals:
    """Goals made by FK of random in-limit configurations, and the two seedings."""

    positions: np.ndarray
    quaternions: np.ndarray
    rotations: np.ndarray
    seeds: dict


def make_goals(bench_chain, count, seed=2009):
    """
    Return ``count`` goals and their seeds: the middle of the ranges, and random.

    :param bench_chain: ``BenchChain``
    :param count: number of goals
    :param seed: seed of the random configurations
    """
    chain = bench_chain.chain
    rng = np.random.default_rng(seed)
    targets = chain.random_configurations(rng, count)
    tool = forward_kinematics(chain, targets)
    positions = tool[:, :chain.goal_size, 3]
    rotations = tool[:, :3, :3]
    seeds = {'middle': np.tile(chain.middle_configuration(), (count, 1)),
             'random': chain.random_configurations(rng, count)}
    return Goals(positions, matrix_to_quaternion(rotations), rotations, seeds)


def check(bench_chain, goals, index, answer):
    """Tell whether ``answer`` meets goal ``index``, by our own FK and limits."""
    chain = bench_chain.chain
    if answer is None:
        return False
    q = np.asarray(answer, dtype=float)
    if q.shape != (chain.dof,) or not np.all(np.isfinite(q)):
        return False
    if not chain.within_limits(q, slack=LIMIT_SLACK):
        return False
    tool = forward_kinematics(chain, q)
    if np.linalg.norm(tool[:chain.goal_size, 3] - goals.positions[index]) >= POSITION_LIMIT:
        return False
    if bench_chain.pose_goals:
        angle = np.linalg.norm(rotation_error(tool[:3, :3][None], goals.rotations[index][None]))
        return angle < ORIENTATION_LIMIT
    return True


def alternating_best(runs, rounds=5):
    """
    Return the shortest time of each of ``runs`` (callables), run in turn ``rounds`` times.

    For a ratio of two ways of doing one job (collision checking on and off): the
    machine is shared, and a single run of each can land in another tenant's burst
    (the same batch measured 34,000 and 42,000 solves/s in two runs a minute apart).
    Taken in turn, both meet the same load; the shortest of each is its own cost.
    """
    best = [float('inf')] * len(runs)
    for _ in range(rounds):
        for index, run in enumerate(runs):
            began = time.perf_counter()
            run()
            best[index] = min(best[index], time.perf_counter() - began)
    return best
