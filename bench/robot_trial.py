"""
A robot the package does not ship, tried as a new user would: first start and answers.

    python -m bench.robot_trial URDF BASE TIP [SRDF|-] [OBJECTS]

With an empty cache (a fresh temporary one): the time from import to the first answer
with collision checking on, peak memory, the pairs the rules removed; then 200 goals
from configurations free by an exact check of every pair but the structural ones
(FCL on the meshes, no spheres), the share answered and the answers in collision by
that check. The table of bench/RESULTS.md ("Your robot") comes from this script on
example-robot-data's URDFs, their package:// paths rewritten to file://.
"""

import os
import resource
import sys
import tempfile
import time

os.environ['IK_NODE_CACHE'] = tempfile.mkdtemp()
START = time.perf_counter()

from ik_node.core import forward_kinematics, matrix_to_quaternion  # noqa: E402
from ik_node.params import build_config  # noqa: E402
import numpy as np  # noqa: E402


def main(urdf, base, tip, srdf='-', objects=''):
    """Print the first start and the answers of one robot."""
    values = {'urdf_file': urdf, 'base_link': base, 'tip_link': tip,
              'srdf_file': '' if srdf == '-' else srdf, 'collision_objects_file': objects}
    config = build_config(values)
    middle = config.chain.middle_configuration()
    first = config.solver.solve(forward_kinematics(config.chain, middle)[:3, 3])
    ready = time.perf_counter() - START
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6
    print(f'first answer {ready:.1f} s (converged {first.converged}), peak RSS {peak:.2f} GB')
    print(config.collision.describe_pairs())
    # Truth: an empty SRDF checks every pair but the structural ones, exactly.
    empty = os.path.join(tempfile.mkdtemp(), 'none.srdf')
    with open(empty, 'w') as stream:
        stream.write('<robot name="none"/>')
    truth = build_config({**values, 'srdf_file': empty}).solver
    rng = np.random.default_rng(5)
    goals = []
    while len(goals) < 200:
        q = config.chain.random_configurations(rng, 1)[0]
        if truth.exactly_free(q):
            goals.append(forward_kinematics(config.chain, q))
    start = time.perf_counter()
    answered = colliding = 0
    for pose in goals:
        result = config.solver.solve(pose[:3, 3], matrix_to_quaternion(pose[:3, :3]))
        if result.converged and result.free:
            answered += 1
            colliding += not truth.exactly_free(result.positions)
    print(f'answered {answered}/{len(goals)}, in collision (exact) {colliding}, '
          f'{1000 * (time.perf_counter() - start) / len(goals):.2f} ms a goal')


if __name__ == '__main__':
    main(*sys.argv[1:])
